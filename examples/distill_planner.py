"""Distil the privileged planner into a generalist co-leader policy (DAgger).

The loop lives in :mod:`fvsa_env.training.dagger` (tested there); this script runs it with
the same options (``--help``)::

    python examples/distill_planner.py --help
"""

from __future__ import annotations

from fvsa_env.training.dagger import main

if __name__ == "__main__":
    raise SystemExit(main())
