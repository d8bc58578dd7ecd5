"""Examples shipped with the package: :mod:`.my_controller`, a user controller for
``fvsa-env evaluate --controllers fvsa_env.examples.my_controller:same_turn``."""
