"""fvsa-env: flexible virtual structure (FVSA) multi-robot formation control.

A Rust engine steps n planar robots chained by stiff virtual spring-dampers in X and Y
order; the border robots (co-leaders) follow the paper's Lyapunov law with the regulating
function ν that bends their path around obstacles. On top: Gymnasium (``FVSA-v0``),
PettingZoo and vector environments for learning a residual on ν.
"""

from __future__ import annotations

from ._core import __version__
from .scenario import Rollout, Scenario, simulate

__all__ = ["Rollout", "Scenario", "simulate", "__version__"]
