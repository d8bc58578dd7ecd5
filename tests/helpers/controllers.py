"""User controllers for the evaluate tests (``module:callable``)."""

import numpy as np


def zero(obs: np.ndarray) -> np.ndarray:
    """The analytic law: zero residual for every slot."""
    return np.zeros((obs.shape[0], obs.shape[1] // 32), dtype=np.float32)


def push(obs: np.ndarray) -> np.ndarray:
    """A constant residual (changes the outcome)."""
    return np.full((obs.shape[0], obs.shape[1] // 32), 0.5, dtype=np.float32)
