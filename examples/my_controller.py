"""A user controller for ``fvsa-env evaluate --controllers examples.my_controller:same_turn``.

Any callable ``f(obs) -> actions`` works: ``obs`` is the batch of observations
(num_envs, slots · per_slot) of ``FVSA-v0`` and the result is (num_envs, slots) residuals
in [-1, 1] (``action_mode="nu"``). The module is imported with the current directory first
on ``sys.path``, as ``python -m`` does, so run the command from the repository root.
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
