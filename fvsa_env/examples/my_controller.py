"""A user controller: ``fvsa-env evaluate --controllers fvsa_env.examples.my_controller:same_turn``.

Any callable ``f(obs) -> actions`` works: ``obs`` is the batch of observations
(num_envs, slots · per_slot) of ``FVSA-v0`` and the result is (num_envs, slots) residuals
in [-1, 1] (``action_mode="nu"``). ``module:callable`` names any importable module; the
current directory comes first on ``sys.path``, as with ``python -m``, so a copy of this file
in it, ``my_controller.py``, is ``my_controller:same_turn`` (in a clone of the repository,
``examples/my_controller.py`` links here: ``examples.my_controller:same_turn`` from its root).
"""

from __future__ import annotations

import numpy as np

#: observations per co-leader slot at the default k_obstacles = 4 (8 + 6 k)
PER_SLOT = 32
#: index of the "slot active" flag within a slot
ACTIVE = 7


def same_turn(obs: np.ndarray) -> np.ndarray:
    """Add Δν = 0.3 · residual_scale to every active co-leader: all turn the same way."""
    active = obs[:, ACTIVE::PER_SLOT]
    return (0.3 * active).astype(np.float32)
