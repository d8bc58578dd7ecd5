"""Scenarios and analytic rollouts: a thin layer over the Rust engine (``fvsa_env._core``).

A scenario is what a user writes in a TOML or JSON file (see the README for every key,
its units and its default). :class:`Scenario` validates it in Rust: bad input raises a
``ValueError`` (or ``TypeError`` for a wrong type) whose message names the key and the
value. :func:`simulate` integrates the closed loop of fvsa-model.md with the analytic law:

    m_i q̈_i = u_f,i + [co-leader] (−(b+α) q̇_i − bα e_i) + [avoids] ν_i R_i^⊥,
    ν_i = g Σ_k s_ik / max(d_ik, d_min),  R_i = q̇_i + α e_i,  e_i = q_i − C_i.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import _core
from ._io import atomic_write, printable, read_text, write_text

__all__ = ["Scenario", "Rollout", "simulate"]


#: Deepest nesting accepted in a scenario or an env argument (a scenario file needs 4
#: levels); deeper input, including a container that holds itself, is a ValueError.
MAX_DEPTH = 32


def _plain(obj: Any, name: str = "scenario") -> Any:
    """Turn numpy arrays and scalars (and tuples) into plain Python lists and numbers.

    Iterative, with a depth limit of :data:`MAX_DEPTH`: deep or self-referencing input is a
    ``ValueError`` naming the place, never a ``RecursionError``.
    """

    def leaf(x: Any) -> Any:
        if isinstance(x, np.bool_):
            return bool(x)
        if isinstance(x, np.integer):
            return int(x)
        if isinstance(x, np.floating):
            return float(x)
        return x

    def container(x: Any) -> tuple[Any, list[tuple[Any, Any]]] | None:
        if isinstance(x, Mapping):
            return {}, list(x.items())
        if isinstance(x, np.ndarray):
            if x.dtype != object:
                return x.tolist(), []
            x = list(x)
        if isinstance(x, (list, tuple)):
            return [None] * len(x), list(enumerate(x))
        return None

    def where(path: list[Any]) -> str:
        out = name
        for k in path:
            out += f"[{k}]" if isinstance(k, int) else f".{k}"
        return out

    top = container(obj)
    if top is None:
        return leaf(obj)
    root, items = top
    # stack of (output container, pending (key, value) items, path)
    stack: list[tuple[Any, list[tuple[Any, Any]], list[Any]]] = [(root, items[::-1], [])]
    while stack:
        out, pending, path = stack[-1]
        if not pending:
            stack.pop()
            continue
        k, v = pending.pop()
        rows = _number_rows(v)
        if rows is not None:  # a shape's rows: copied at once, not one container at a time
            out[k] = rows
            continue
        c = container(v)
        if c is None:
            out[k] = leaf(v)
            continue
        if len(stack) >= MAX_DEPTH:
            place = where(path + [k])
            if len(place) > 100:
                place = place[:48] + "..." + place[-48:]
            raise ValueError(
                f"{place}: nested deeper than {MAX_DEPTH} levels (or a container that holds itself)"
            )
        out[k] = c[0]
        stack.append((c[0], c[1][::-1], path + [k]))
    return root


def _number_rows(x: Any) -> list[list[Any]] | None:
    """A list of lists of plain numbers (a shape, positions) copied as they are; None for
    anything else (converted item by item)."""
    if type(x) is not list or not x:
        return None
    plain = (int, float)
    for r in x:
        if type(r) is not list or not all(type(v) in plain for v in r):
            return None
    return [r[:] for r in x]


def _check_rows(d: Mapping[str, Any]) -> None:
    """Refuse a shape of more than ``MAX_AGENTS`` rows before any row is converted (a
    300 000-row list took seconds to copy only to be refused)."""
    f = d.get("formation")
    shape = f.get("shape") if isinstance(f, Mapping) else None
    limit = _core.MAX_AGENTS
    if isinstance(shape, (list, tuple, np.ndarray)) and len(shape) > limit:
        raise ValueError(
            f"formation.shape: has {len(shape)} agents, more than the limit of {limit}"
        )


def _merge(base: dict, over: Mapping) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _scenario_path(path: str | Path) -> Path:
    """The file ``path`` names: a bare name without a suffix or a folder (``"fig3"``) is a
    shipped scenario (:func:`fvsa_env.scenarios.path`), anything else a file path."""
    if isinstance(path, str) and path and not Path(path).suffix and Path(path).name == path:
        from . import scenarios

        return scenarios.path(path)
    return Path(path)


def _format_of(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix == ".toml":
        return "toml"
    if suffix == ".json":
        return "json"
    raise ValueError(f"scenario file {str(path)!r}: unknown format {suffix!r} (use .toml or .json)")


class Scenario:
    """A validated scenario (immutable; ``replace`` returns a modified copy).

    Build one with :meth:`load`, :meth:`from_dict` or :meth:`random`. ``to_dict()`` returns
    every key with the defaults filled in; ``from_dict(s.to_dict()) == s`` and
    ``Scenario.load(p) == s`` after ``s.save(p)``, for TOML and JSON alike.
    """

    __slots__ = ("_core",)

    def __init__(self, core: _core.CoreScenario) -> None:
        if not isinstance(core, _core.CoreScenario):
            raise TypeError("use Scenario.from_dict, Scenario.load or Scenario.random")
        self._core = core

    # -- construction -------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Scenario:
        """Validate a dict with the keys of a scenario file."""
        if not isinstance(d, Mapping):
            raise TypeError(f"scenario: expected a dict, got {type(d).__name__}")
        _check_rows(d)
        return cls(_core.CoreScenario.from_dict(_plain(d)))

    @classmethod
    def load(cls, path: str | Path) -> Scenario:
        """Read a ``.toml`` or ``.json`` scenario file, or a shipped one by its name
        (``"fig3"``, ``"fig3_one_obstacle"``: :mod:`fvsa_env.scenarios`).

        A missing file is a ``FileNotFoundError`` naming it; a file that is not a valid
        scenario a ``ValueError`` (``TypeError`` for a wrong type) naming the file and the key.
        """
        p = _scenario_path(path)
        fmt = _format_of(p)
        text = read_text(p, "scenario file")
        try:
            return cls(_core.CoreScenario.from_text(text, fmt))
        except (ValueError, TypeError) as e:
            raise type(e)(f"{p}: {e}") from None

    @classmethod
    def from_text(cls, text: str, fmt: str = "toml") -> Scenario:
        """Parse TOML or JSON text."""
        return cls(_core.CoreScenario.from_text(text, fmt))

    @classmethod
    def random(
        cls,
        seed: int,
        formation: str | Any = "pentagon",
        field: str = "sparse",
        n_agents: int | None = None,
        **overrides: Any,
    ) -> Scenario:
        """A random episode: a formation preset and an obstacle field drawn from ``seed``.

        ``overrides`` are sections merged into the drawn scenario, e.g.
        ``controller={"nu_gain": 10.0}``. Same seed, same scenario, on every platform.
        """
        if (
            isinstance(seed, bool)
            or not isinstance(seed, (int, np.integer))
            or not 0 <= seed < 2**64
        ):
            raise ValueError(f"seed: must be an int in [0, 2**64), got {seed!r}")
        seed = int(seed)
        controller = overrides.pop("controller", None)
        core = _core.random_scenario(
            seed,
            _plain(formation, "formation"),
            _plain(field, "field"),
            n_agents,
            None if controller is None else _plain(controller, "controller"),
        )
        s = cls(core)
        if overrides:
            s = s.replace(**overrides)
        return s

    # -- export -------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Every key, defaults filled in (a fresh dict each call)."""
        return self._core.to_dict()

    def to_text(self, fmt: str = "toml") -> str:
        """TOML or JSON text."""
        return self._core.to_text(fmt)

    def save(self, path: str | Path, overwrite: bool = False) -> None:
        """Write a ``.toml`` or ``.json`` file (format from the suffix), atomically: a failed
        write leaves an existing file as it was. A symlink is written through, a
        hard-linked file in place; a read-only file is refused unless ``overwrite``
        (:func:`fvsa_env._io.atomic_write`)."""
        p = Path(path)
        write_text(p, self._core.to_text(_format_of(p)), overwrite=overwrite)

    def replace(self, **sections: Any) -> Scenario:
        """A copy with sections deep-merged, e.g. ``s.replace(controller={"nu_gain": 10})``."""
        return Scenario.from_dict(_merge(self.to_dict(), _plain(sections)))

    # -- derived ------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of agents."""
        return self._core.n

    @property
    def coleaders(self) -> np.ndarray:
        """Sorted co-leader indices."""
        return np.asarray(self._core.coleaders, dtype=np.int64)

    @property
    def goals(self) -> np.ndarray:
        """C_i = shape_i − mean(shape) + goal, (n, 2)."""
        return np.asarray(self._core.goals, dtype=np.float64)

    @property
    def start_positions(self) -> np.ndarray:
        """q_i(0), (n, 2)."""
        return np.asarray(self._core.start_positions, dtype=np.float64)

    @property
    def shape(self) -> np.ndarray:
        """Desired configuration, (n, 2)."""
        return np.asarray(self._core.shape, dtype=np.float64).reshape(-1, 2)

    @property
    def obstacles(self) -> np.ndarray:
        """(k, 3): centre x, centre y, radius."""
        obs = self._core.obstacles
        return np.asarray([[*c, r] for c, r in obs], dtype=np.float64).reshape(-1, 3)

    @property
    def chain_orders(self) -> tuple[np.ndarray, np.ndarray]:
        """(σ_X, σ_Y): agent indices in chain order on each axis."""
        x, y = self._core.chain_orders
        return np.asarray(x, dtype=np.int64), np.asarray(y, dtype=np.int64)

    @property
    def dt(self) -> float:
        """Control / sampling step (s)."""
        return self._core.dt

    @property
    def duration(self) -> float:
        """Episode duration (s)."""
        return self._core.duration

    # -- protocol -----------------------------------------------------------------------
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        return self._core == other._core

    def __hash__(self) -> int:
        return hash(self._core.to_text("json"))

    def __repr__(self) -> str:
        d = self.to_dict()
        name = d.get("name", "")
        name = printable(repr(name)[1:-1]) if name else ""
        return (
            f"Scenario({name + ', ' if name else ''}n={self.n}, "
            f"obstacles={len(d['obstacles'])}, duration={d['sim']['duration']})"
        )

    def __reduce__(self):
        return (Scenario.from_text, (self._core.to_text("json"), "json"))


@dataclass
class Rollout:
    """A sampled trajectory of the analytic closed loop.

    Attributes: ``t`` (T+1,), ``positions``, ``velocities``, ``controls`` (T+1, n, 2) at
    t = 0, dt, …, T·dt; ``goals`` (n, 2); ``coleaders`` (indices); ``metrics`` (dict, see
    the README's metrics table); ``scenario``; ``substeps`` (accepted integrator substeps in
    total) and ``substeps_per_step`` (T,: accepted substeps of each control step). With
    ``simulate(..., dense=True)``, ``dense_t`` (K,), ``dense_positions`` and
    ``dense_velocities`` (K, n, 2) hold the state after every accepted substep (and at t = 0);
    between two of them the trajectory is their cubic Hermite interpolant
    (:meth:`Rollout.interpolate`).
    """

    t: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    controls: np.ndarray
    goals: np.ndarray
    coleaders: np.ndarray
    metrics: dict[str, Any]
    scenario: Scenario
    substeps: int = 0
    substeps_per_step: np.ndarray | None = None
    dense_t: np.ndarray | None = None
    dense_positions: np.ndarray | None = None
    dense_velocities: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def interpolate(self, times: np.ndarray) -> np.ndarray:
        """Positions (len(times), n, 2) at arbitrary times from the dense output (cubic
        Hermite interpolation between accepted substeps). Needs ``simulate(..., dense=True)``.
        Every time must lie within the rollout, [0, T] (up to 16 ulps of T, the rounding of a
        time grid such as ``np.arange(k + 1) * step``): there is no extrapolation.
        """
        if self.dense_t is None or self.dense_positions is None or self.dense_velocities is None:
            raise ValueError("interpolate: the rollout has no dense output; simulate(dense=True)")
        tt = np.asarray(times, dtype=float)
        td = self.dense_t
        slack = 16 * np.finfo(float).eps * max(abs(float(td[-1])), 1.0)
        outside = ~((tt >= td[0] - slack) & (tt <= td[-1] + slack))  # NaN is outside too
        if np.any(outside):
            bad = float(tt[outside].flat[0])
            raise ValueError(
                f"times: must lie within the rollout, [{td[0]:g}, {td[-1]:g}] s, got {bad!r}"
            )
        tt = np.clip(tt, td[0], td[-1])
        k = np.clip(np.searchsorted(td, tt, side="right") - 1, 0, len(td) - 2)
        h = (td[k + 1] - td[k])[:, None, None]
        s = ((tt - td[k])[:, None, None]) / h
        p0, p1 = self.dense_positions[k], self.dense_positions[k + 1]
        v0, v1 = self.dense_velocities[k], self.dense_velocities[k + 1]
        s2, s3 = s * s, s * s * s
        return (
            (2 * s3 - 3 * s2 + 1) * p0
            + (s3 - 2 * s2 + s) * h * v0
            + (-2 * s3 + 3 * s2) * p1
            + (s3 - s2) * h * v1
        )

    def save(self, path: str | Path, overwrite: bool = False) -> None:
        """Write an ``.npz`` with the arrays, the metrics (strict JSON: non-finite values are
        ``null``) and the scenario (JSON), atomically (``overwrite``: as
        :meth:`Scenario.save`)."""
        from .report import json_safe

        metrics = json.dumps(json_safe(self.metrics), allow_nan=False)
        p = Path(path)
        if p.suffix != ".npz":  # np.savez appends .npz to a path; keep that behaviour
            p = p.with_name(p.name + ".npz")
        with atomic_write(p, "wb", overwrite=overwrite) as f:
            self._savez(f, metrics)

    def _savez(self, f: Any, metrics: str) -> None:
        np.savez_compressed(
            f,
            t=self.t,
            positions=self.positions,
            velocities=self.velocities,
            controls=self.controls,
            goals=self.goals,
            coleaders=self.coleaders,
            metrics=np.array(metrics),
            scenario=np.array(self.scenario.to_text("json")),
        )


def simulate(
    scenario: Scenario | Mapping[str, Any] | str | Path,
    duration: float | None = None,
    dt: float | None = None,
    dense: bool = False,
) -> Rollout:
    """Simulate a scenario with the analytic law (zero residual).

    ``scenario`` is a :class:`Scenario`, a dict, or a path to a scenario file.
    ``duration`` and ``dt`` override the scenario's ``[sim]`` values. ``dense=True`` also
    returns the state after every accepted integrator substep (see :class:`Rollout`).
    """
    if isinstance(scenario, (str, Path)):
        scenario = Scenario.load(scenario)
    elif isinstance(scenario, Mapping):
        scenario = Scenario.from_dict(scenario)
    elif not isinstance(scenario, Scenario):
        raise TypeError(
            f"scenario: expected a Scenario, dict or path, got {type(scenario).__name__}"
        )
    for key, val in (("duration", duration), ("dt", dt)):
        if val is not None and not isinstance(val, (int, float, np.floating, np.integer)):
            raise TypeError(f"{key}: expected a number, got {val!r}")
    r = _core.simulate(
        scenario._core,
        None if duration is None else float(duration),
        None if dt is None else float(dt),
        bool(dense),
    )
    return Rollout(
        t=r["t"],
        positions=r["positions"],
        velocities=r["velocities"],
        controls=r["controls"],
        goals=r["goals"],
        coleaders=r["coleaders"],
        metrics=r["metrics"],
        scenario=scenario,
        substeps=int(r["substeps"]),
        substeps_per_step=r["substeps_per_step"],
        dense_t=r.get("dense_t"),
        dense_positions=r.get("dense_positions"),
        dense_velocities=r.get("dense_velocities"),
    )
