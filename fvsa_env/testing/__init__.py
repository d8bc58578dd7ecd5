"""Testing aids: an independent model of the same equations to check the engine against.

:mod:`fvsa_env.testing.reference` integrates the spec (fvsa-model.md) with numpy and scipy's
Radau, sharing no code with the Rust engine.
"""
