"""Train a residual co-leader policy with stable-baselines3 on the native SB3 VecEnv.

The loop lives in :mod:`fvsa_env.training.residual` (tested there); this script runs it with
the same options (``--help``)::

    python examples/train_residual.py --help
"""

from __future__ import annotations

from fvsa_env.training.residual import main

if __name__ == "__main__":
    raise SystemExit(main())
