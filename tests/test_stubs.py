"""The shipped type stubs match the compiled extension (mypy's stubtest)."""

import importlib.util
import subprocess
import sys

import pytest

from tests.helpers.common import ROOT


@pytest.mark.skipif(importlib.util.find_spec("mypy") is None, reason="mypy not installed")
def test_core_stub_matches_runtime():
    r = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "fvsa_env._core"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout + r.stderr


def test_package_ships_py_typed_and_stub():
    assert (ROOT / "fvsa_env" / "py.typed").exists()
    assert (ROOT / "fvsa_env" / "_core.pyi").exists()
