"""Shared keyword handling of the FVSA environments (single, vector, PettingZoo)."""

from __future__ import annotations

from collections.abc import Container, Mapping
from typing import Any

import numpy as np

from .. import _core
from ..scenario import Scenario, _plain

#: Keyword arguments accepted by every FVSA environment, with their defaults: the engine's
#: (None: the engine decides, e.g. the preset's tuned gains), then the Python layer's own.
ENV_DEFAULTS: dict[str, Any] = {**_core.env_defaults(), "info_dicts": False}

#: Keywords the Python layer handles itself (never sent to the engine).
PYTHON_ONLY = ("info_dicts",)

_GAINS = ("nu_gain", "alpha", "b", "avoid")


def check_keywords(owner: str, kwargs: dict[str, Any], extra: tuple[str, ...] = ()) -> None:
    """A TypeError in Python's own wording for the first unknown keyword argument.

    The wording matters: wrappers such as TorchRL's ``GymEnv`` retry without a keyword
    (``frameskip``) when the error says "got an unexpected keyword argument".
    """
    unknown = [k for k in kwargs if k not in ENV_DEFAULTS and k not in extra]
    if unknown:
        raise TypeError(
            f"{owner}() got an unexpected keyword argument {unknown[0]!r} "
            f"(allowed: {', '.join([*ENV_DEFAULTS, *extra])})"
        )


def build_config(
    kwargs: dict[str, Any], owner: str = "FVSAEnv"
) -> tuple[dict[str, Any], _core.CoreScenario | None]:
    """Validate the keyword arguments; return the engine config dict and the fixed scenario."""
    check_keywords(owner, kwargs)
    kw = {**ENV_DEFAULTS, **kwargs}
    for k in PYTHON_ONLY:
        v = kw.pop(k)
        if not isinstance(v, (bool, np.bool_)):
            raise TypeError(f"{k}: expected a bool, got {v!r}")
    scenario = kw.pop("scenario")
    core = None
    if scenario is not None:
        if isinstance(scenario, Scenario):
            core = scenario._core
        elif isinstance(scenario, dict):
            core = Scenario.from_dict(scenario)._core
        else:
            core = Scenario.load(scenario)._core
    # the engine merges the given gains onto the preset's tuned ones (or the scenario's),
    # and checks every value's type and range
    controller = {k: kw.pop(k) for k in _GAINS}
    controller = {k: v for k, v in controller.items() if v is not None}
    cfg = {k: _plain(v, k) for k, v in kw.items() if v is not None}
    if controller:
        cfg["controller"] = _plain(controller, "controller")
    if core is not None:
        for k in ("formation", "field", "n_agents", "formation_size"):
            if k in kwargs and kwargs[k] is not None:
                raise ValueError(f"{k}: cannot be combined with a fixed scenario")
            cfg.pop(k, None)
    return cfg, core


def make_batch(
    num_envs: Any,
    threads: Any,
    max_episode_steps: Any,
    kwargs: dict[str, Any],
    owner: str = "FVSAVectorEnv",
) -> _core.CoreBatch:
    """The native batch of ``num_envs`` environments with these env keyword arguments."""
    cfg, core_scn = build_config(kwargs, owner)
    return _core.CoreBatch(
        cfg,
        check_count("num_envs", num_envs),
        core_scn,
        threads,
        max_episode_steps,
    )


def fit_scenario_view(renderer: Any, scn: Scenario) -> Any:
    """A view that holds the scenario's start, goals and obstacles (fixed for an episode)."""
    return renderer.fit_view(np.vstack([scn.start_positions, scn.goals]), scn.goals, scn.obstacles)


def draw_scenario(
    renderer: Any,
    scn: Scenario,
    positions: np.ndarray,
    view: Any,
    trails: Any = None,
    time: float | None = None,
) -> np.ndarray:
    """One rgb_array frame: the scenario's obstacles, goals, chains and co-leaders, with a
    legend, a scale bar and (given ``time``, seconds into the episode) the time."""
    xo, yo = scn.chain_orders
    return renderer.draw(
        positions,
        scn.goals,
        scn.obstacles,
        scn.coleaders,
        x_order=xo,
        y_order=yo,
        trails=trails,
        view=view,
        time=time,
        legend=True,
        scale_bar=True,
    )


def check_count(name: str, value: Any) -> int:
    """``value`` as an int >= 1, or a ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name}: must be an int >= 1, got {value!r}")
    return int(value)


def check_seed(seed: Any) -> int | None:
    """``seed`` as an int in [0, 2**64) or None; a ValueError naming ``seed`` otherwise."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**64:
        raise ValueError(f"seed: must be an int in [0, 2**64), got {seed!r}")
    return int(seed)


def engine_seed(seed: Any, started: bool, np_random: np.random.Generator) -> int | None:
    """The seed to hand the engine's ``reset``: the user's seed (checked), a draw from the
    env's seeded ``np_random`` on the very first reset without one, else None (the engine's
    episode-seed stream continues)."""
    if seed is not None:
        return check_seed(seed)
    if not started:
        return int(np_random.integers(0, 2**62))
    return None


def engine_action(action: Any, shape: tuple[int, ...], name: str = "action") -> np.ndarray:
    """``action`` for an engine call that checks and clips it itself.

    A C-contiguous float32 array of exactly ``shape`` goes to the engine as it is: the
    engine raises the same ``ValueError`` naming the index for a NaN or infinite value and
    clips to [-1, 1] (clipping a float32 before or after the cast is the same). Anything
    else goes through :func:`as_action`.
    """
    if (
        type(action) is np.ndarray
        and action.dtype == np.float32
        and action.shape == shape
        and action.flags.c_contiguous
    ):
        return action
    return as_action(action, shape, name)


def check_each_action(
    actions: Mapping[Any, Any], shape: tuple[int, ...], agents: Container[Any] | None = None
) -> None:
    """Check every action of a multi-agent step (those of ``agents`` only, when given) as
    :func:`as_action` does: its error names the agent, and the index of the first bad value.
    The multi-agent envs call it after the engine refused the whole action, to say whose."""
    for agent, act in actions.items():
        if agents is None or agent in agents:
            as_action(act, shape, f"actions[{agent!r}]")


def as_action(action: Any, shape: tuple[int, ...], name: str = "action") -> np.ndarray:
    """``action`` as a C-contiguous float32 array of ``shape``, ready for the engine.

    Any stride and any real dtype (float16/32/64, longdouble, ints) is accepted; an array of
    the right size in fewer dimensions is reshaped when ``shape`` has one axis. Finite
    values outside [-1, 1] are clipped (before the cast, so 1e300 is 1, not inf); a NaN or
    infinite value is a ``ValueError`` naming its index; a non-numeric action (None, a
    string, an object array) is a ``TypeError``.
    """
    if action is None or isinstance(action, (str, bytes, dict)):
        raise TypeError(f"{name}: expected an array of numbers, got {type(action).__name__}")
    try:
        a = np.asarray(action)
    except (ValueError, TypeError) as e:  # ragged nested lists
        raise ValueError(f"{name}: expected shape {shape}, got an irregular array ({e})") from None
    if a.dtype.kind not in "fiu":
        raise TypeError(f"{name}: expected real numbers, got an array of dtype {a.dtype}")
    if a.shape != shape:
        if len(shape) == 1 and a.ndim <= 1 and a.size == shape[0]:
            a = a.reshape(shape)
        else:
            raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    if a.dtype.kind == "f":
        bad = ~np.isfinite(a)
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            where = ", ".join(map(str, idx))
            raise ValueError(f"{name}[{where}]: must be finite, got {a[idx]}")
    return np.ascontiguousarray(np.clip(a, -1.0, 1.0), dtype=np.float32)
