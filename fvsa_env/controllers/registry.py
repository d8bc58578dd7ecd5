"""Controller names and their resolution: :func:`resolve`, :data:`CONTROLLERS`, the checks.

The names are listed in :mod:`fvsa_env.controllers` (and by ``fvsa-env evaluate --help``).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

from ..gains import gains_source, law_gains, tuned_gains
from .base import Controller

__all__ = [
    "CONTROLLERS",
    "DEFAULT_CONTROLLERS",
    "DEPRECATED",
    "SHIPPED_PPO_DNU_PENTAGON",
    "SHIPPED_STUDENT_WAYPOINT",
    "check_controller",
    "resolve",
    "split_controllers",
]

MODELS = Path(__file__).parent.parent / "models"
#: the shipped planner student (``student-waypoint``, the benchmark's ``learned``)
SHIPPED_STUDENT_WAYPOINT = MODELS / "student_waypoint.pt"
#: the shipped pentagon specialist (``ppo-dnu-pentagon``)
SHIPPED_PPO_DNU_PENTAGON = MODELS / "ppo_dnu_pentagon.zip"

#: the benchmark's default controllers
DEFAULT_CONTROLLERS = ("analytic", "learned", "no-avoid")

#: Every name, with one line on what it is (``evaluate --help`` lists these).
CONTROLLERS: dict[str, str] = {
    "analytic": "the analytic law (zero residual) at the preset's tuned gains "
    "(models/tuned_gains.json)",
    "analytic-paper": "the analytic law at the paper's g = 1",
    "no-avoid": "nu = 0: the attract law and the formation springs only (ablation)",
    "all-avoid": "nu on every agent, tuned gain",
    "planner": "the privileged planner: a global path through the whole field (read from "
    "the scenario), tracked by the attract law through moving waypoints",
    "replanner": "the planner on the obstacles observed so far (the env observation only), "
    "planned again when a new one is seen and every 40 steps (2 s)",
    "dnu-ceiling": "the delta-nu label played as a controller: at every step the delta-nu "
    "that best realizes the privileged planner's acceleration on the tuned law (the ceiling "
    "of the delta-nu action space)",
    "student-waypoint": "the planner's student (models/student_waypoint.pt): one "
    "co-leader policy for every formation and n, distilled by DAgger, acting on the attract "
    "law (nu off) from each co-leader's local view",
    "learned": "the benchmark's name for the shipped best policy: student-waypoint",
    "ppo-dnu-pentagon": "the pentagon specialist (models/ppo_dnu_pentagon.zip): central "
    "PPO on pentagon/medium, a delta-nu residual on the tuned analytic law",
    "student-waypoint=PATH": "a planner-student checkpoint (fvsa_env.training.dagger)",
    "ppo-dnu=PATH": "a delta-nu set-network checkpoint (fvsa_env.training.ppo), any formation",
    "sb3=PATH": "any SB3 checkpoint (sidecar PATH.json of fvsa_env.sb3.save_checkpoint, or "
    "a bare zip)",
    "learned=PATH": "a checkpoint of any of the three kinds above, told by its sidecar",
    "module:callable": "a user's controller: observations (num_envs, obs_dim) -> actions "
    "(num_envs, act_dim), imported with the current directory first on sys.path",
    "LABEL=NAME": "any of the above, shown as LABEL (e.g. seed1=learned=runs/s1/best.pt)",
    "NAME[key=value;...]": "any of the above with env keyword overrides, e.g. analytic[nu_gain=40]",
}

#: Old names and the names that replace them.
DEPRECATED: dict[str, str] = {"learned-pentagon": "ppo-dnu-pentagon"}

#: Checkpoint kinds of ``KIND=PATH``.
CHECKPOINT_KINDS = ("learned", "student-waypoint", "ppo-dnu", "sb3")


def split_controllers(text: str) -> list[str]:
    """Split ``a,b[k=1,j=2],c`` at the commas outside brackets."""
    out, depth, cur = [], 0, ""
    for ch in text:
        if ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        if ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
        else:
            cur += ch
    if cur.strip():
        out.append(cur.strip())
    return out


def _parse_overrides(text: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in filter(None, (s.strip() for s in text.split(";"))):
        if "=" not in item:
            raise ValueError(f"controller override {item!r}: expected key=value")
        k, v = (s.strip() for s in item.split("=", 1))
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


def _checkpoint_kind(path: Path) -> str:
    """Which loader checkpoint ``path`` needs, from its sidecar: ``student-waypoint``,
    ``ppo-dnu`` or ``sb3`` (anything else, a bare zip included)."""
    from .._io import sidecar_format
    from . import ppo_dnu, student

    fmt = sidecar_format(path)
    if fmt == student.CHECKPOINT_FORMAT:
        return "student-waypoint"
    if fmt == ppo_dnu.CHECKPOINT_FORMAT:
        return "ppo-dnu"
    return "sb3"


def _checkpoint(
    name: str, kind: str, path: Path, gains: dict[str, Any], source: str, trust: bool = False
):
    """A checkpoint controller and where its law comes from (``trust``: SB3 zips may be
    unpickled, see :mod:`fvsa_env.controllers.checkpoint`; the other kinds hold tensors
    only)."""
    if not path.exists():
        raise FileNotFoundError(f"{name}: no policy at {path}: no such file")
    if kind == "learned":
        kind = _checkpoint_kind(path)
    if kind == "student-waypoint":
        from . import student

        return student.load(name, path, gains), "the planner's attract law"
    if kind == "ppo-dnu":
        from . import ppo_dnu

        return ppo_dnu.load(name, path, gains), source
    from . import checkpoint

    c = checkpoint.load(name, path, gains, trust)
    return c, "the checkpoint's" if "nu_gain" in c.meta.get("env_kwargs", {}) else source


def resolve(
    name: str,
    formation: Any = "pentagon",
    field: Any = "medium",
    scenario: Any = None,
    trust: bool = False,
    condition: str | None = None,
) -> Controller:
    """Turn a controller name (see the module table) into a :class:`Controller` for the
    preset ``formation/field`` (its tuned gains), or for a fixed ``scenario`` (its own
    gains: nothing is added to them). A checkpoint is loaded without unpickling anything;
    ``trust=True`` lets an SB3 zip that needs its pickles (a custom policy class) load them,
    which runs any code in the file (the CLI's ``--trust-checkpoint``). ``condition``: the
    benchmark condition of the run; the analytic variants then take the gains tuned under
    it, where there are (:func:`fvsa_env.gains.law_gains`; the other controllers keep the
    law they were built on)."""
    overrides: dict[str, Any] = {}
    base = name
    if name.endswith("]") and "[" in name:
        base, rest = name.split("[", 1)
        overrides = _parse_overrides(rest[:-1])
    head, eq, rest = base.partition("=")
    if eq and head not in CHECKPOINT_KINDS:
        if not head or not rest:
            raise ValueError(f"controller {name!r}: expected LABEL=NAME")
        c = resolve(rest, formation, field, scenario, trust, condition)
        c.name, c.spec = head, name
        c.env_kwargs.update(overrides)
        if condition is not None:
            _apply_condition(c, condition, overrides)
        return c
    if base in DEPRECATED:
        warnings.warn(
            f"controller {base!r} is now called {DEPRECATED[base]!r}",
            DeprecationWarning,
            stacklevel=2,
        )
        base = DEPRECATED[base]
    if scenario is not None:
        gains: dict[str, Any] = {}
        source = "the scenario's own"
    else:
        gains = tuned_gains(formation, field)
        source = gains_source(formation, field)
    if base in ("analytic", "analytic-paper", "no-avoid", "all-avoid"):
        from .analytic import analytic

        if scenario is None:
            gains, source = law_gains(condition, formation, field)
        c = analytic(name, base, gains)
    elif base in ("planner", "replanner"):
        from .planner import Planner
        from .replanner import Replanner

        kind, what = {
            "planner": (Planner, "privileged planner (global path for the formation, attract "
                        "law tracking it through moving waypoints)"),
            "replanner": (Replanner, "replanner (the planner on the obstacles the co-leaders "
                          "have observed, planned again as the map grows)"),
        }[base]  # fmt: skip
        c = kind(
            name,
            dt=None if scenario is None else scenario.dt,
            env_kwargs=gains,
            description=what,
        )
        source = "the planner's own"
    elif base == "dnu-ceiling":
        from .dnu_label import DnuCeiling

        c = DnuCeiling(
            name,
            dt=None if scenario is None else scenario.dt,
            env_kwargs=gains,
            description="delta-nu ceiling (the best delta-nu toward the privileged planner's "
            "acceleration, on the tuned law)",
        )
    elif base in ("learned", "student-waypoint"):
        c, source = _checkpoint(name, "student-waypoint", SHIPPED_STUDENT_WAYPOINT, gains, source)
    elif base == "ppo-dnu-pentagon":
        c, source = _checkpoint(name, "sb3", SHIPPED_PPO_DNU_PENTAGON, gains, source)
    elif eq:
        c, source = _checkpoint(name, head, Path(rest), gains, source, trust)
    elif ":" in base:
        from .user import load

        c = load(name, base, gains)
    else:
        raise ValueError(
            f"unknown controller {name!r} (use one of: "
            + ", ".join(k for k in CONTROLLERS if k.isidentifier() or "-" in k)
            + ", KIND=PATH, module:callable)"
        )
    c.env_kwargs.update(overrides)
    if condition is not None:
        _apply_condition(c, condition, overrides)
    c.spec = name
    law: dict[str, Any] = {
        k: c.env_kwargs[k] for k in ("nu_gain", "alpha", "b", "avoid") if k in c.env_kwargs
    }
    given = [k for k in ("nu_gain", "alpha", "b") if k in overrides]
    if base == "analytic-paper":
        given.append("nu_gain")
    note = source if not given else f"{source}; {', '.join(sorted(set(given)))} set here"
    c.description = (
        f"{c.description}: {_fmt_law(law)} ({note})" if law else (f"{c.description} ({note})")
    )
    return c


def _apply_condition(c: Controller, name: str, overrides: dict[str, Any]) -> None:
    """Give ``c`` the env keywords of benchmark condition ``name``, over its own (a
    checkpoint's sidecar may hold some: the condition applies to every controller alike); a
    ``[key=value]`` override of one of them is a ``ValueError``."""
    from ..conditions import condition

    kw = condition(name).env_kwargs
    clash = sorted(k for k in overrides if k in kw)
    if clash:
        raise ValueError(
            f"controller {c.name}: sets {', '.join(clash)}, which condition {name} sets for "
            "every controller alike; drop the override, or run without --condition"
        )
    c.env_kwargs.update(kw)


def _fmt_law(law: dict[str, Any]) -> str:
    names = {"nu_gain": "g", "alpha": "alpha", "b": "b", "avoid": "avoid"}
    return ", ".join(
        f"{names[k]} = {v:g}" if not isinstance(v, str) else f"{names[k]} = {v}"
        for k, v in law.items()
    )


def _trained(c: Controller, key: str) -> Any:
    """What a checkpoint was trained with under env keyword ``key``, from its sidecar (its
    policy keywords, then its training keywords; None if it does not say)."""
    for section in ("env_kwargs", "train_kwargs"):
        kw = c.meta.get(section, {})
        if key in kw:
            return kw[key]
    return None


def _plain_value(x: Any) -> Any:
    import numpy as np

    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (tuple, list)):
        return [_plain_value(v) for v in x]
    return x


def _cli_value(x: Any) -> str:
    """A formation or field as the CLI takes it: a preset name, or a JSON object."""
    return x if isinstance(x, str) else "'" + json.dumps(_plain_value(x)) + "'"


def _layout(formation: Any, n_agents: Any) -> tuple[int, int] | None:
    """(agents, co-leader slots) of a formation preset at ``n_agents`` (None: its default);
    None if it cannot be built."""
    from ..scenario import Scenario

    try:
        s = Scenario.random(0, formation=formation, field="empty", n_agents=n_agents)
    except (ValueError, TypeError):
        return None
    return s.n, len(s.coleaders)


def _run_with(formation: Any, trained_n: Any, run_n: Any, layout: tuple[int, int] | None) -> str:
    """The options that give a checkpoint its training formation: ``--formation`` (when
    ``formation`` is not None: it differs) and ``--n-agents`` as it was trained."""
    opts = [] if formation is None else [f"--formation {_cli_value(formation)}"]
    if trained_n is not None:
        opts.append(f"--n-agents {trained_n}")
    elif run_n is not None:
        agents = f", {layout[0]} agents" if layout is not None else ""
        opts.append(f"no --n-agents (the preset's default{agents})")
    return " ".join(opts) if opts else "the formation it was trained on"


def _width_fix(c: Controller, per_slot: list[float], base_kwargs: dict[str, Any]) -> str:
    """The fix of an observation width per co-leader slot (the first of ``per_slot`` that
    fits) that differs from the run's: the ``k_obstacles`` that gives it (a slot holds a
    fixed part and one block per observed obstacle), else a checkpoint trained with this
    run's observations."""
    from ..envs.single import FVSAEnv

    kw = {**base_kwargs, **c.env_kwargs}
    k = int(kw.get("k_obstacles") or 4)
    widths = []
    for kk in (k, k + 1):
        env = FVSAEnv(**{**kw, "k_obstacles": kk})
        widths.append(env.obs_per_slot)
        env.close()
    step = widths[1] - widths[0]
    fixed = widths[0] - step * k
    fits = [(w - fixed) / step for w in per_slot if step and w >= fixed]
    want = next((x for x in fits if x == int(x)), -1.0)
    if want >= 0:
        spec = c.spec or c.name
        spec = spec[:-1] + ";" if spec.endswith("]") else spec + "["
        return (
            f"it was trained with k_obstacles {int(want)} (this run has {k}): run it as "
            f"{spec}k_obstacles={int(want)}], or use a checkpoint trained with "
            f"k_obstacles {k}"
        )
    return "use a checkpoint trained with this run's observations"


def _presets_with(slots: int, form: Any) -> str:
    """The options of formation presets with ``slots`` co-leaders (this run's formation at
    another n first), as a fix: ``run it with --n-agents 7 (or --formation ring)``."""
    from ..presets import FORMATIONS

    found: list[str] = []
    names = [form] if isinstance(form, str) and form in FORMATIONS else []
    names += [f for f in FORMATIONS if f not in names]
    todo = list(names)
    for n in (None, *range(3, 33)):  # the presets' own n first, then n = 3, 4, ...
        for f in list(todo):
            layout = _layout(f, n)
            if layout is not None and layout[1] == slots:
                opts = [] if f == form else [f"--formation {f}"]
                opts += [] if n is None else [f"--n-agents {n}"]
                found.append(" ".join(opts) or "no --n-agents")
                todo.remove(f)
    if not found:
        return f"run it on a formation with {slots} co-leaders"
    more = f" (or {', '.join(found[1:4])})" if len(found) > 1 else ""
    return f"run it with {found[0]}{more}"


def check_controller(c: Controller, base_kwargs: dict[str, Any], rows: int = 2) -> None:
    """Check that ``c`` fits the run before anything runs: a checkpoint's formation, agent
    count and co-leader slots (from its sidecar, else its observation shape), and a
    policy's output shape on a probe batch of ``rows`` real observations. An error names the
    controller, the property that differs with both values, and the options that fix it; a
    checkpoint trained on another field than the run's gets a ``UserWarning`` (it runs).
    Binds ``c`` to the env's slot layout."""
    import numpy as np

    from ..envs.single import FVSAEnv

    env = FVSAEnv(**{**base_kwargs, **c.env_kwargs})
    obs, _ = env.reset(seed=0)
    n_slots, act_dim = env.n_slots, env.action_space.shape[0]
    per = env.obs_per_slot
    scenario = env.scenario
    form = base_kwargs.get("formation", "pentagon")
    fixed = base_kwargs.get("scenario") is not None
    where = f"scenario {base_kwargs['scenario']}" if fixed else f"formation {form!r}"
    where += f" ({scenario.n} agents, {n_slots} co-leader slots of {per} observations)"
    env.close()
    c.bind(n_slots, act_dim, env.dt)
    if c.policy is None:
        return
    head = f"controller {c.name}: "
    trained, trained_n = _trained(c, "formation"), _trained(c, "n_agents")
    run_n = base_kwargs.get("n_agents")
    run_shape = (per,) if c.shared else obs.shape
    run_obs = f"observations {run_shape}" + (" per co-leader" if c.shared else " per environment")
    layout_t = _layout(trained, trained_n) if trained is not None else None
    if trained is not None and not fixed:
        same_form = _plain_value(trained) == _plain_value(form)
        # a parameter-sharing policy takes any n, unless one is given that is not its own
        other_n = layout_t is not None and layout_t[0] != scenario.n
        if not same_form or (other_n and not (c.shared and run_n is None)):
            t_agents = f"{layout_t[0]} agents" if layout_t else "its agents"
            t_slots = f"{layout_t[1]} co-leader slots, " if layout_t else ""
            t_obs = f"observations {c.obs_shape}" if c.obs_shape else "its observations"
            if not same_form:
                differs = f"the formation differs ({trained!r} against {form!r})"
                if c.obs_shape == run_shape:
                    differs += " (the same observation shape, but other agents in its slots)"
            else:
                differs = f"the agent count differs ({t_agents} against {scenario.n})"
            fix = _run_with(None if same_form else trained, trained_n, run_n, layout_t)
            raise ValueError(
                head
                + f"{differs}: trained on formation {trained!r} with {t_agents} ({t_slots}"
                + f"{t_obs}), this run has formation {form!r} with {scenario.n} agents "
                + f"({n_slots} co-leader slots, {run_obs}); run it with {fix}, or use a "
                + f"checkpoint trained on formation {form!r} with {scenario.n} agents"
            )
    if c.obs_shape is not None:
        if c.obs_shape == (per,) and (per,) != obs.shape and not c.shared:
            c.shared = True  # a parameter-sharing policy without a sidecar that says so
            run_shape = (per,)
            run_obs = f"observations {run_shape} per co-leader"
        if c.obs_shape != run_shape:
            width = c.obs_shape[-1]
            if c.shared or len(c.obs_shape) != 1 or width % per:
                raise ValueError(
                    head
                    + f"the observation width differs: the policy takes {c.obs_shape}"
                    + (" per co-leader" if c.shared else "")
                    + f", {where} gives {run_shape}"
                    + (" per co-leader" if c.shared else f" ({per} per co-leader slot)")
                    + "; "
                    + _width_fix(c, [width] if c.shared else [width / n_slots, width], base_kwargs)
                )
            slots = width // per
            if fixed:
                fix = f"use a scenario with {slots} co-leaders"
            elif layout_t is not None and layout_t[1] == slots:
                fix = "run it with " + _run_with(
                    None if _plain_value(trained) == _plain_value(form) else trained,
                    trained_n,
                    run_n,
                    layout_t,
                )
            else:
                fix = _presets_with(slots, form)
            trained_on = (
                f" (trained on formation {trained!r} with {layout_t[0]} agents)"
                if layout_t is not None
                else ""
            )
            raise ValueError(
                head
                + f"the co-leader slots differ ({slots} against {n_slots}): the policy takes "
                + f"observations {c.obs_shape}{trained_on}, {where} gives {run_shape}; "
                + f"{fix}, or a checkpoint trained with {n_slots} co-leaders"
            )
    field = _trained(c, "field")
    run_field = base_kwargs.get("field", "medium")
    if field is not None and not fixed and _plain_value(field) != _plain_value(run_field):
        warnings.warn(
            head + f"trained on field {field!r}, run on field {run_field!r} (it may do worse "
            "off the field it was trained on)",
            UserWarning,
            stacklevel=2,
        )
    batch = np.repeat(obs[None], rows, axis=0)
    c.reset(None, [scenario] * rows if c.needs_scenarios else None)
    c.act(batch)
