"""The example scenario files, shipped with the package (the paper's figures and the
annotated key reference).

Each is a TOML file of this folder, named by its stem (``fig3_one_obstacle``) or by the
stem's first word when no other file shares it (``fig3``)::

    >>> import fvsa_env
    >>> fvsa_env.scenarios.names()
    ['example', 'fig2_recovery', 'fig3_one_obstacle', 'fig4_two_distant_obstacles', 'fig5_two_close_obstacles']
    >>> fvsa_env.scenarios.path("fig3").name
    'fig3_one_obstacle.toml'
    >>> s = fvsa_env.Scenario.load("fig3")   # a bare name is one of these files

``python -m fvsa_env simulate fig3`` takes the names too. In a clone of the repository the
same files are reachable as ``examples/scenarios/*.toml`` (links to these).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["DIR", "aliases", "names", "path"]

#: The folder of the shipped scenario files.
DIR = Path(__file__).resolve().parent


def names() -> list[str]:
    """The shipped scenarios' full names (file stems), sorted."""
    return sorted(p.stem for p in DIR.glob("*.toml"))


def aliases() -> dict[str, str]:
    """Short name → full name: a stem's first word, where no other stem starts with it."""
    firsts: dict[str, list[str]] = {}
    for stem in names():
        firsts.setdefault(stem.split("_", 1)[0], []).append(stem)
    return {k: v[0] for k, v in firsts.items() if len(v) == 1 and k != v[0]}


def path(name: str) -> Path:
    """The file of the shipped scenario ``name`` (a full name or a short one, with or
    without ``.toml``). An unknown name is a ``FileNotFoundError`` listing the names."""
    if not isinstance(name, str):
        raise TypeError(f"scenario name: expected a str, got {type(name).__name__}")
    stem = name.removesuffix(".toml")
    stem = aliases().get(stem, stem)
    if stem in names():
        return DIR / f"{stem}.toml"
    short = {v: k for k, v in aliases().items()}
    known = ", ".join(f"{s} ({short[s]})" if s in short else s for s in names())
    raise FileNotFoundError(
        f"scenario {name!r}: no such file, and no shipped scenario of that name (shipped: {known})"
    )
