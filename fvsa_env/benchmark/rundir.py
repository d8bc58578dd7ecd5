"""``evaluate --out DIR``: a run directory, never overwritten by accident, kept when a run
is interrupted, and continued with ``--resume``.

A run writes into its directory:

* ``episodes.csv``, *streamed*: a row per episode, flushed as the episode ends (in the
  order the episodes end); at the end it is rewritten, atomically, in the order of the
  report (the controllers in order, each by seed);
* ``results.json`` and the plots, atomically, at the end;
* ``resume.json`` while it runs: the arguments that decide the results, so that
  ``--resume`` can tell the same run from another (removed at the end).

A directory that is not empty is refused unless ``--resume`` (continue the run it holds:
the episodes in its ``episodes.csv`` are kept, the others played, and the final files are
the bytes an uninterrupted run writes) or ``--overwrite`` (start again: the files a run
writes there are removed first; other files are left alone). An interrupted run that kept
no episode leaves nothing behind: its files are removed, and the directory too if the run
created it.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .._io import atomic_write, check_output, printable, read_text, write_text
from .episodes import RECORD_TYPES, parse_record
from .report import csv_row

__all__ = ["EPISODES", "MANIFEST", "RESULTS", "RESULT_ARGUMENTS", "RunDir", "scenario_digest"]

RESULTS = "results.json"
EPISODES = "episodes.csv"
MANIFEST = "resume.json"
#: The manifest's format tag.
FORMAT = "fvsa-env evaluate run 1"

#: The options of ``evaluate`` that decide its results, by the flag that sets each: a
#: resumed run must give the same (``--threads``, ``--ray``, ``--no-progress`` and the
#: output paths may differ: the episodes are the same).
RESULT_ARGUMENTS = {
    "controllers": "--controllers",
    "scenario": "--scenario",
    "scenario_digests": "--scenario",
    "episodes": "--episodes",
    "seed": "--seed",
    "field": "--field",
    "formation": "--formation",
    "n_agents": "--n-agents",
    "num_envs": "--num-envs",
    "max_episode_steps": "--max-episode-steps",
    "condition": "--condition",
}


def scenario_digest(text: str) -> str:
    """The SHA-256 of a scenario's canonical text: a file changed between the run and its
    resumption is another run."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _show(value: Any) -> str:
    return printable(value if isinstance(value, str) else json.dumps(value))


class RunDir:
    """The run directory ``path`` of one ``evaluate`` run (see the module docstring).

    ``arguments``: the values of :data:`RESULT_ARGUMENTS`. ``outputs``: the names the run
    writes in the directory (results, CSV, plots), removed first with ``overwrite``.
    Refusals are ``ValueError`` naming the directory and what to do.
    """

    def __init__(
        self,
        path: str | Path,
        arguments: dict[str, Any],
        outputs: Sequence[str],
        resume: bool = False,
        overwrite: bool = False,
    ) -> None:
        if resume and overwrite:
            raise ValueError("--resume and --overwrite: give one (continue the run, or replace it)")
        self.path = Path(path)
        self.arguments = {k: arguments.get(k) for k in RESULT_ARGUMENTS}
        self.outputs = [*dict.fromkeys([*outputs, EPISODES, RESULTS])]
        self.scenario_column = bool(self.arguments["scenario"])
        # the columns a run has only with its option: the scenario file, the condition
        optional = {
            "scenario": self.scenario_column,
            "condition": bool(self.arguments["condition"]),
        }
        self.fields = [k for k in RECORD_TYPES if optional.get(k, True)]
        self.created = not self.path.exists()
        # the folders this run makes: the directory and any missing parents
        self._made = [q for q in (self.path, *self.path.parents) if not q.exists()]
        self.kept: list[dict] = []
        self.resumed = False
        self.written = 0
        self._overwrite = overwrite
        self._started = False
        self._stream: Any = None
        self._writer: Any = None
        if self.path.exists() and not self.path.is_dir():
            raise ValueError(f"--out {str(self.path)!r}: not a directory")
        entries = sorted(os.listdir(self.path)) if self.path.is_dir() else []
        if not entries:
            return
        if resume:
            self._load()
        elif not overwrite:
            shown = ", ".join(entries[:4]) + (", ..." if len(entries) > 4 else "")
            raise ValueError(
                f"--out {str(self.path)!r}: not empty ({printable(shown)}): it holds an earlier "
                "run, which is never written over; --resume continues an interrupted run "
                "there, --overwrite replaces it, or give another directory"
            )

    # -- before the run ------------------------------------------------------------------
    def _load(self) -> None:
        """Check that the directory holds an interrupted run of these arguments; keep its
        episodes."""
        d = str(self.path)
        manifest = self.path / MANIFEST
        if not manifest.exists():
            if (self.path / RESULTS).exists():
                raise ValueError(
                    f"--resume: {d!r} holds a finished run ({RESULTS}, and no {MANIFEST}): "
                    "nothing to continue; --overwrite runs it again"
                )
            raise ValueError(
                f"--resume: {d!r} holds no run of evaluate (no {MANIFEST}); give the "
                "directory of an interrupted run"
            )
        try:
            doc = json.loads(read_text(manifest, "run manifest"))
        except json.JSONDecodeError as e:
            raise ValueError(f"--resume: {str(manifest)!r}: not valid JSON ({e})") from None
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise ValueError(f"--resume: {str(manifest)!r}: not a manifest of this version")
        was = doc.get("arguments", {})
        for key, flag in RESULT_ARGUMENTS.items():
            if was.get(key) != self.arguments[key]:
                raise ValueError(
                    f"--resume: {d!r} holds a run with {flag} {_show(was.get(key))}, and this "
                    f"command gives {_show(self.arguments[key])}: run the same command to "
                    "continue it, or --overwrite to start a new run there"
                )
        self.resumed = True
        csv_path = self.path / EPISODES
        if csv_path.exists():
            self.kept = self._read_episodes(csv_path)

    def _read_episodes(self, path: Path) -> list[dict]:
        """The complete rows of a streamed CSV (a last line cut short by a kill is left
        out: it is played again)."""
        if not path.is_file():
            raise ValueError(f"--resume: {str(path)!r}: not a regular file")
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise ValueError(f"--resume: {str(path)!r}: cannot read it ({e})") from None
        text = text[: text.rfind("\n") + 1]
        if not text:
            return []
        rows = csv.DictReader(io.StringIO(text, newline=""))
        if rows.fieldnames != self.fields:
            raise ValueError(
                f"--resume: {str(path)!r}: its columns are not those of this run's episodes"
            )
        try:
            return [parse_record(r) for r in rows]
        except ValueError as e:
            raise ValueError(f"--resume: {str(path)!r}: {e}") from None

    def _clear(self) -> None:
        """``--overwrite``: remove the files this run writes (and its manifest), when its
        first episode has ended (a run refused before, for a bad controller name say, leaves
        the earlier run as it was)."""
        for name in [*self.outputs, MANIFEST]:
            p = self.path / name
            if p.is_symlink() or p.is_file():
                p.unlink()

    def check(self) -> None:
        """The run's own files in the directory (the streamed CSV, the manifest) can be
        written: checked before the run, as the CLI checks every output."""
        for name in (EPISODES, MANIFEST):
            check_output(self.path / name, f"--out {name}", self._overwrite)

    # -- the run -------------------------------------------------------------------------
    def start(self) -> None:
        """Write the manifest and open the streamed CSV (its kept rows first): done on the
        first episode's end."""
        if self._overwrite:
            self._clear()
        self._started = True
        self.path.mkdir(parents=True, exist_ok=True)
        doc = {"format": FORMAT, "arguments": self.arguments}
        write_text(self.path / MANIFEST, json.dumps(doc, indent=2) + "\n")
        csv_path = self.path / EPISODES
        with atomic_write(csv_path, "w", newline="") as f:  # the kept rows, whole lines only
            w = csv.DictWriter(f, fieldnames=self.fields)
            w.writeheader()
            for r in self.kept:
                w.writerow(csv_row(r))
        self._stream = open(csv_path, "a", encoding="utf-8", newline="")  # noqa: SIM115
        self._writer = csv.DictWriter(self._stream, fieldnames=self.fields)

    def write(self, record: dict) -> None:
        """Stream one episode's row (flushed: a killed run keeps it)."""
        if not self._started:
            self.start()
        self._writer.writerow(csv_row(record))
        self._stream.flush()
        self.written += 1

    def close(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = None

    @property
    def episodes(self) -> int:
        """The episodes this run has: kept ones and new ones."""
        return len(self.kept) + self.written

    def finish(self) -> None:
        """The run is complete (its final files written): remove the manifest."""
        self.close()
        (self.path / MANIFEST).unlink(missing_ok=True)

    def abandon(self) -> int:
        """The run was interrupted or failed: close the CSV, and if it holds no episode
        remove what the run wrote (and the directory, if the run made it). Returns the
        episodes kept."""
        self.close()
        if self.episodes:
            return self.episodes
        if self._started:
            for name in (EPISODES, MANIFEST):
                (self.path / name).unlink(missing_ok=True)
        for q in self._made:  # innermost first
            try:
                q.rmdir()
            except OSError:  # something else was put there meanwhile: leave it
                break
        return 0
