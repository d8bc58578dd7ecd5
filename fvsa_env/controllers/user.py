"""A user's controller, ``module:callable``: any function of observation batches.

The callable takes observations (num_envs, obs_dim) and returns actions (num_envs,
act_dim); it is imported the way ``python -m`` imports, with the current directory first on
``sys.path``, so the console script and ``python -m fvsa_env`` agree. A callable that is a
:class:`~fvsa_env.controllers.base.Controller` (or has ``reset`` and ``act``) is used as it
is.
"""

from __future__ import annotations

import importlib
import os
import sys
from typing import Any

from .base import Controller, Policy

__all__ = ["import_callable", "load"]


def import_callable(spec: str) -> Any:
    """The object ``module:attr.path`` names (a ``ValueError`` if it cannot be imported or
    is not callable)."""
    mod, _, attr = spec.partition(":")
    cwd = os.getcwd()
    added = cwd not in sys.path and "" not in sys.path
    if added:
        sys.path.insert(0, cwd)
    try:
        obj: Any = importlib.import_module(mod)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as e:
        raise ValueError(f"controller {spec!r}: cannot import ({e})") from None
    finally:
        if added:
            sys.path.remove(cwd)
    if not callable(obj) and not isinstance(obj, Controller):
        raise ValueError(f"controller {spec!r}: {attr} is not callable")
    return obj


def load(name: str, spec: str, tuned_gains: dict[str, Any]) -> Controller:
    """The user's controller ``spec`` (``module:callable``) under the name ``name``, on the
    preset's tuned law."""
    obj = import_callable(spec)
    if isinstance(obj, Controller):
        obj.env_kwargs = {**tuned_gains, **obj.env_kwargs}
        obj.name = name
        return obj
    fn: Policy = obj
    return Controller(name, {**tuned_gains}, fn, description=f"user controller {spec}")
