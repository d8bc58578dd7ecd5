"""Controllers with the wrong output for the evaluate tests (``module:callable``)."""

import numpy as np


def wrong_width(obs: np.ndarray) -> np.ndarray:
    """Three actions per environment where the pentagon needs five."""
    return np.zeros((obs.shape[0], 3), dtype=np.float32)
