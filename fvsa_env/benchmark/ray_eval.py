"""``evaluate --ray ADDRESS``: the benchmark's fields sharded over Ray tasks.

Every controller of :func:`fvsa_env.controllers.resolve` runs here (each task resolves it by
name: a ``module:callable`` must be importable on the workers, a checkpoint path readable
there).

Each task plays one wave of ``num_envs`` consecutive field seeds for one controller, in its
own native vector env (one engine thread, one CPU), exactly as the local run plays that
wave: the same seeds, the same vector size (the last wave is padded with the following
seeds, as the local run's vector env is), so the policy sees the same batches and every
episode record is bit-identical to the local run's. The driver resolves every controller
first (bad names fail before anything runs), submits all tasks, and keeps one progress bar
over the whole cluster: tasks report each finished episode to a progress actor that the
driver polls.

``ADDRESS``: ``local`` starts a Ray instance on this machine (``ray_cpus`` CPUs, default
all; on 127.0.0.1, see :func:`use_loopback`) and stops it at the end; ``auto`` joins the
cluster this machine belongs to (``ray start``); ``host:port`` (or ``ray://host:10001``)
joins that cluster's head. The package must be importable on every worker (see the README's
cluster section: the wheel through a runtime env, or an image with it installed).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Sequence
from typing import Any

__all__ = ["connect", "run_controllers", "use_loopback"]

#: Ray's switch for single-machine clusters: unset, Ray advertises this machine's network
#: address as the node's address (and its processes talk over it); "0" makes it 127.0.0.1.
LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


def use_loopback() -> None:
    """Keep a Ray instance started from this process on 127.0.0.1. Ray reads the switch when
    it is imported (and its processes inherit it), so call this before ``import ray``."""
    if "ray" not in sys.modules:
        os.environ.setdefault(LOOPBACK_ENV, "0")


#: Controllers resolved in this worker process, by (name, formation, field): a worker that
#: plays several waves of the learned policy loads the checkpoint once.
_RESOLVED: dict[tuple[str, str, str, bool, str | None], Any] = {}


def _ray():
    try:
        import ray
    except ImportError:
        raise ValueError("--ray: Ray is not installed (pip install 'fvsa-env[ray]')") from None
    return ray


def connect(address: str, num_cpus: int | None = None) -> bool:
    """Connect this process to Ray; returns True if it started a local instance.

    ``local`` starts one with ``num_cpus`` CPUs (None: all); ``auto`` or ``host:port`` joins
    a running cluster (``num_cpus`` must then be None: a cluster's size is its own).
    """
    if address == "local":
        use_loopback()
    ray = _ray()
    if not isinstance(address, str) or not address.strip():
        raise ValueError(f"--ray: expected local, auto or host:port, got {address!r}")
    address = address.strip()
    if num_cpus is not None and (isinstance(num_cpus, bool) or int(num_cpus) < 1):
        raise ValueError(f"--ray-cpus: must be an int >= 1, got {num_cpus!r}")
    if address != "local" and num_cpus is not None:
        raise ValueError(
            f"--ray-cpus: only for --ray local (the cluster at {address} has its own size)"
        )
    if ray.is_initialized():
        return False
    if address == "local":
        ray.init(
            address="local",
            num_cpus=num_cpus,
            include_dashboard=False,
            log_to_driver=False,
            configure_logging=False,
        )
        return True
    if address != "auto" and not address.startswith("ray://") and ":" not in address:
        raise ValueError(f"--ray: expected local, auto or host:port, got {address!r}")
    try:
        ray.init(address=address, log_to_driver=False, configure_logging=False)
    except ConnectionError as e:
        raise ValueError(f"--ray {address}: cannot connect to a Ray cluster ({e})") from None
    return False


def _shard(
    name: str,
    formation: Any,
    field: Any,
    seeds: Sequence[int],
    n_real: int,
    base: dict[str, Any],
    max_episode_steps: int,
    progress: Any,
    trust: bool = False,
    condition: str | None = None,
) -> tuple[list[dict], float]:
    """One wave: the first ``n_real`` of ``seeds`` are the shard's fields, the rest pad the
    vector env to the local run's size (their records are dropped)."""
    from ..controllers import resolve
    from .episodes import run_episodes

    key = (name, repr(formation), repr(field), trust, condition)
    if key not in _RESOLVED:
        _RESOLVED[key] = resolve(name, formation, field, trust=trust, condition=condition)
    c = _RESOLVED[key]
    real = set(seeds[:n_real])
    t0 = time.perf_counter()
    bar = None if progress is None else _CountReal(progress, real)
    recs = run_episodes(c, seeds, base, len(seeds), 1, max_episode_steps, bar)
    recs = [r for r in recs if r["seed"] in real]
    return recs, time.perf_counter() - t0


class _CountReal:
    """``run_episodes``' progress hook inside a task: reports finished episodes to the
    progress actor, at most as many as the shard has fields (padding episodes end too, and
    the hook is not told which episode ended, so the bar may lead by the padding until the
    shard is done, never past its total)."""

    def __init__(self, actor: Any, real: set[int]) -> None:
        self.actor = actor
        self.left = len(real)

    def update(self, n: int) -> None:
        k = min(n, self.left)
        if k > 0:
            self.left -= k
            self.actor.add.remote(k)


def run_controllers(
    address: str,
    resolved: Sequence[Any],
    seeds: Sequence[int],
    base: dict[str, Any],
    formation: Any,
    field: Any,
    num_envs: int,
    max_episode_steps: int,
    bar: Any = None,
    num_cpus: int | None = None,
    done: dict[str, set[int]] | None = None,
    on_record: Any = None,
    trust: bool = False,
    condition: str | None = None,
) -> tuple[dict[str, list[dict]], dict[str, float]]:
    """Play every (controller, wave) as a Ray task; returns the records by controller (sorted
    by seed, as the local run) and each controller's summed task seconds. ``done``: the
    seeds already played, by controller name (their waves are skipped when whole, and
    their records left out); ``on_record`` is called with each record as its task returns.
    ``condition``: the benchmark condition every task resolves its controller under."""
    if address == "local":
        use_loopback()
    ray = _ray()
    already = ray.is_initialized()
    connect(address, num_cpus)
    try:
        return _run(
            ray,
            resolved,
            seeds,
            base,
            formation,
            field,
            num_envs,
            max_episode_steps,
            bar,
            done or {},
            on_record,
            trust,
            condition,
        )
    finally:
        if not already:
            ray.shutdown()


def _run(
    ray,
    resolved,
    seeds,
    base,
    formation,
    field,
    num_envs,
    max_episode_steps,
    bar,
    done,
    on_record,
    trust,
    condition,
):
    seeds = list(seeds)
    k = max(1, min(num_envs, len(seeds)))

    class Progress:
        def __init__(self) -> None:
            self.n = 0

        def add(self, k: int) -> None:
            self.n += k

        def count(self) -> int:
            return self.n

    progress = ray.remote(num_cpus=0)(Progress).remote() if bar is not None else None
    task = ray.remote(num_cpus=1)(_shard)
    refs = {}
    for c in resolved:
        for start in range(0, len(seeds), k):
            wave = seeds[start : start + k]
            if done.get(c.name, set()).issuperset(wave):
                continue
            padded = list(range(wave[0], wave[0] + k))
            ref = task.remote(
                c.spec,
                formation,
                field,
                padded,
                len(wave),
                base,
                max_episode_steps,
                progress,
                trust,
                condition,
            )
            refs[ref] = c.name
    by: dict[str, list[dict]] = {c.name: [] for c in resolved}
    timing = dict.fromkeys(by, 0.0)
    pending = list(refs)
    while pending:
        ready, pending = ray.wait(pending, num_returns=len(pending), timeout=0.2)
        for ref in ready:
            try:
                recs, seconds = ray.get(ref)
            except ray.exceptions.RayTaskError as e:
                cause = getattr(e, "cause", None)
                if isinstance(cause, (ValueError, TypeError)):
                    raise cause from None
                raise
            name = refs[ref]
            recs = [r for r in recs if r["seed"] not in done.get(name, ())]
            by[name].extend(recs)
            timing[name] += seconds
            if on_record is not None:
                for r in recs:
                    on_record(r)
        if progress is not None:
            n = ray.get(progress.count.remote())
            if n > bar.n:
                bar.update(n - bar.n)
    for recs in by.values():
        recs.sort(key=lambda r: r["seed"])
    return by, timing
