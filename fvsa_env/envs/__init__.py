"""Gymnasium, vector and PettingZoo environments."""

from .single import FVSAEnv
from .vector import FVSAVectorEnv

__all__ = ["FVSAEnv", "FVSAVectorEnv"]
