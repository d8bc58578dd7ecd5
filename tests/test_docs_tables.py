"""The README's and the docs' tables agree with the JSON they are rendered from, and the
regeneration script (examples/regenerate_tables.py, ``make tables``) covers every published
file with a command the docs give.

No simulation: each table is rendered again from the committed JSON (the main grid by
``evaluate_grid.py --markdown``, the default preset's table by ``evaluate``'s terminal
table, the tuned gains from ``fvsa_env/models/tuned_gains.json``, the PPO generalist's
means per field from docs/generalist_eval.json) and compared with the
doc's text, so a JSON regenerated without its table (or a table edited by hand) fails here.
"""

from __future__ import annotations

import importlib.util
import json
import re
import shutil
import sys
from pathlib import Path

import pytest

from tests.helpers.common import ROOT

_spec = importlib.util.spec_from_file_location(
    "regenerate_tables", ROOT / "examples" / "regenerate_tables.py"
)
assert _spec is not None and _spec.loader is not None
regen = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = regen  # (its dataclasses look their module up there)
_spec.loader.exec_module(regen)

TABLES = {f"{t.doc}:{t.source}": t for t in regen.DOC_TABLES}


def _mismatches(root: Path) -> list[str]:
    out = []
    for name, t in TABLES.items():
        doc, rendered = regen.doc_table_text(root, t)
        if doc != rendered:
            out.append(name)
    return out


@pytest.mark.parametrize("name", list(TABLES))
def test_the_doc_table_is_its_json_rendered(name):
    doc, rendered = regen.doc_table_text(ROOT, TABLES[name])
    assert doc == rendered, (
        f"{name}: the table differs from its JSON rendered; after regenerating the JSON, "
        "`make tables ONLY=<artifact>` (or regenerate_tables.rewrite_doc_table) renders it"
    )


def _bump_first(obj, key: str) -> bool:
    """Add 0.1 to the first number under ``key`` (depth first); True if one was found."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k == key and isinstance(v, float):
                obj[k] = v + 0.1
                return True
            if _bump_first(v, key):
                return True
    elif isinstance(obj, list):
        return any(_bump_first(v, key) for v in obj)
    return False


def _copy(tmp_path: Path) -> Path:
    for t in regen.DOC_TABLES:
        for rel in (t.doc, t.source):
            (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(ROOT / rel, tmp_path / rel)
    return tmp_path


@pytest.mark.parametrize("name", list(TABLES))
def test_a_changed_number_is_caught_and_rendered_back(name, tmp_path):
    """One number changed in a copy of the JSON fails the check for that table alone, and
    rendering the table into the doc makes it pass again."""
    root = _copy(tmp_path)
    t = TABLES[name]
    data = json.loads((root / t.source).read_text(encoding="utf-8"))
    key = "validation_success_rate" if t.source == regen.GAINS else "success_rate"
    if t.render is regen.render_conditions_rates:
        key = "safe_rate"
    assert _bump_first(data, key)
    (root / t.source).write_text(json.dumps(data), encoding="utf-8")
    # the tables of one JSON (the conditions grid has three) may all show that number
    wrong = _mismatches(root)
    assert name in wrong and {TABLES[w].source for w in wrong} == {t.source}
    for w in wrong:
        assert regen.rewrite_doc_table(root, TABLES[w])
    assert _mismatches(root) == []
    assert not regen.rewrite_doc_table(root, t)  # nothing left to change


def test_a_changed_cell_in_the_doc_is_caught(tmp_path):
    root = _copy(tmp_path)
    readme = root / "README.md"
    text = readme.read_text(encoding="utf-8")
    row = "| pentagon/medium | 35.7 | 99.7 |"
    assert row in text
    readme.write_text(text.replace(row, "| pentagon/medium | 35.7 | 99.8 |"), encoding="utf-8")
    assert _mismatches(root) == ["README.md:docs/eval_grid.json"]


def _flat(text: str) -> str:
    return " ".join(text.split())


def test_every_command_is_the_docs_text():
    """The script runs the docs' commands, not its own versions of them."""
    docs = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "Makefile"]
    text = _flat("\n".join(p.read_text(encoding="utf-8") for p in docs))
    for a in regen.ARTIFACTS:
        for c in a.commands:
            assert _flat(c) in text, f"{a.name}: {c!r} is not in the README, docs or Makefile"


def test_every_published_file_is_regenerated_or_said_not_to_be():
    published = {
        p.relative_to(ROOT).as_posix()
        for p in [*(ROOT / "docs").glob("*.json"), *(ROOT / "docs" / "figures").rglob("*")]
        if p.is_file()
    } | {
        p.relative_to(ROOT).as_posix()
        for p in (ROOT / "fvsa_env" / "models").glob("tuned_gains*.json")
    }
    covered = {o for a in regen.ARTIFACTS for o in a.outputs} | set(regen.NOT_REGENERATED)
    assert published - covered == set()
    assert {o for o in covered if not o.startswith("out/")} - published == set()
    for t in regen.DOC_TABLES:  # every rendered table's JSON is some artifact's output
        assert any(t.source in a.outputs for a in regen.ARTIFACTS), t.source


def test_the_gains_come_first_and_the_docs_list_every_artifact():
    stages = [regen.STAGES.index(a.stage) for a in regen.ARTIFACTS]
    assert stages == sorted(stages)
    section = (ROOT / "docs" / "results.md").read_text(encoding="utf-8")
    section = section.split("## Regenerating every number", 1)[1]
    listed = re.findall(r"^\| `(\w+)` \|", section, re.M)
    assert listed == [a.name for a in regen.ARTIFACTS]


def test_dry_run_lists_the_chosen_artifacts_in_order(capsys):
    assert regen.main(["--dry-run", "--only", "eval_grid,gains,demo"]) == 0
    out = capsys.readouterr().out
    heads = re.findall(r"^(\w+): ~", out, re.M)
    assert heads == ["gains", "demo", "eval_grid", "total"]
    assert "make build" in out and "README.md: the table from docs/eval_grid.json" in out
    with pytest.raises(SystemExit, match="unknown artifact nope"):
        regen.main(["--dry-run", "--only", "eval_grid,nope"])


def test_smoke_flags_replace_or_append():
    argv = ["python", "x.py", "--episodes", "300", "--json", "a.json"]
    flags = (("--episodes", "2"), ("--no-progress", None), ("--threads", "1"))
    assert regen._with(argv, flags) == [
        *["python", "x.py", "--episodes", "2", "--json", "a.json"],
        *["--no-progress", "--threads", "1"],
    ]
