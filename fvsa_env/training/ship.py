"""``--ship``: a run's best checkpoint into the package's models, its curve into the docs."""

from __future__ import annotations

import shutil
from pathlib import Path

#: the checkout the training modules run from (``--ship`` writes there)
ROOT = Path(__file__).resolve().parents[2]


def ship(out: Path, best: str, model: str, curve: str) -> Path:
    """Copy ``out/best`` (and its sidecar ``.json``) to ``fvsa_env/models/model`` (and its
    ``.json``), and ``out/curve.png`` to ``docs/figures/curve``; returns the model's path."""
    models = ROOT / "fvsa_env" / "models"
    target = models / model
    shutil.copy(out / best, target)
    shutil.copy((out / best).with_suffix(".json"), target.with_suffix(".json"))
    figs = ROOT / "docs" / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    shutil.copy(out / "curve.png", figs / curve)
    print(f"shipped to {target}")
    return target
