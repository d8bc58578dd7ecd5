"""User controllers for the evaluate tests (``module:callable``)."""

import numpy as np

from tests.helpers.common import OBS_PER_SLOT


def zero(obs: np.ndarray) -> np.ndarray:
    """The analytic law: zero residual for every slot."""
    return np.zeros((obs.shape[0], obs.shape[1] // OBS_PER_SLOT), dtype=np.float32)


def push(obs: np.ndarray) -> np.ndarray:
    """A constant residual (changes the outcome)."""
    return np.full((obs.shape[0], obs.shape[1] // OBS_PER_SLOT), 0.5, dtype=np.float32)


def paced(obs: np.ndarray) -> np.ndarray:
    """The analytic law, 2 ms a step: an episode lasts long enough to be interrupted."""
    import time

    time.sleep(0.002)
    return zero(obs)
