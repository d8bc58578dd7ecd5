"""Train the generalist residual: one order-invariant co-leader policy for every formation.

The loop lives in :mod:`fvsa_env.training.ppo_dnu` (tested there); this script runs it with
the same options (``--help``)::

    python examples/train_generalist.py --help
"""

from __future__ import annotations

from fvsa_env.training.ppo_dnu import main

if __name__ == "__main__":
    raise SystemExit(main())
