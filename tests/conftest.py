"""Fixtures shared by the test files (plain helpers are in tests/helpers/common.py)."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from types import ModuleType

import pytest

from tests.helpers.common import ROOT


@pytest.fixture
def import_script(monkeypatch) -> Callable[[str], ModuleType]:
    """Import a script of the repository (``"examples/reproduce_paper.py"``) as a module, by
    its name with its folder on ``sys.path`` (as running the script would have it), so that
    what the script pickles by name can be loaded again."""

    def load(path: str) -> ModuleType:
        script = ROOT / path
        monkeypatch.syspath_prepend(str(script.parent))
        return importlib.import_module(script.stem)

    return load
