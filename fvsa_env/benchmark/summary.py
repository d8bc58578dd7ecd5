"""Aggregates and paired tests of the benchmark, on scipy.stats.

Every controller runs on the *same* fields, so comparisons are paired: per-field success
flags are compared with McNemar's exact test (a two-sided binomial test on the discordant
pairs), per-field metrics with a paired percentile bootstrap of the mean difference. Rates
carry Wilson intervals, means percentile-bootstrap intervals.

Conventions: ``confidence`` is the two-sided coverage (0.95). NaN means "no value" and is
ignored (a pair is dropped if either member is NaN). Infinite values are dropped by default
(``inf="drop"``); with ``inf="propagate"`` they are kept, the mean is then infinite and the
interval degenerate ``(mean, mean)``. Empty input gives ``(nan, nan)``. Randomness comes
only from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import combinations
from typing import Any

import numpy as np

RATE_KEYS = (
    "success",
    "safe",
    "reached",
    "converged",
    "obstacle_collision",
    "coleader_collision",
    "interior_collision",
    "agent_collision",
)

MEAN_KEYS = ("control_effort", "formation_error", "path_length", "final_goal_error")

MEDIAN_KEYS = ("min_obstacle_clearance", "min_pair_distance", "time_to_converge")


def _scipy_stats():
    # imported on use, so that `fvsa-env simulate` and `--help` need numpy only
    from scipy import stats

    return stats


def _check_confidence(confidence: float) -> None:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n (``scipy.stats.binomtest``).

    ``n == 0`` gives the uninformative ``(0.0, 1.0)``; the bounds are exactly 0 for k = 0
    and 1 for k = n. 95 %: 8/10 → (0.4902, 0.9433); 0/10 → (0, 0.2775).
    """
    k, n = int(successes), int(n)
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"need 0 <= successes <= n, got successes={k}, n={n}")
    _check_confidence(confidence)
    if n == 0:
        return (0.0, 1.0)
    ci = _scipy_stats().binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    lo = 0.0 if k == 0 else max(0.0, float(ci.low))
    hi = 1.0 if k == n else min(1.0, float(ci.high))
    return (lo, hi)


def _as_bool_1d(a: Any, name: str) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    return arr.astype(bool)


def mcnemar_test(a: Any, b: Any) -> dict[str, float | int]:
    """Exact two-sided McNemar test on paired success flags ``a[i]``, ``b[i]``.

    Only discordant pairs count: b01 = #{A fails, B succeeds}, b10 = #{A succeeds, B fails};
    under H0, b01 ~ Binomial(b01 + b10, 1/2), and the p-value is scipy's two-sided
    ``binomtest`` (= min(1, 2 · BinomCDF(min(b01, b10)))). ``mid_p_value`` is the mid-p
    variant. Returns b01, b10, n_discordant, n, statistic = min(b01, b10), p_value,
    mid_p_value; both p-values are 1 with no discordant pair.
    """
    x = _as_bool_1d(a, "a")
    y = _as_bool_1d(b, "b")
    if x.shape != y.shape:
        raise ValueError(f"a and b must have the same length, got {x.size} and {y.size}")
    b01 = int(np.count_nonzero(~x & y))
    b10 = int(np.count_nonzero(x & ~y))
    nd = b01 + b10
    m = min(b01, b10)
    p = mid_p = 1.0
    if nd:
        st = _scipy_stats()
        p = float(st.binomtest(b01, nd, 0.5).pvalue)
        mid_p = min(
            1.0, 2.0 * (float(st.binom.cdf(m, nd, 0.5)) - 0.5 * float(st.binom.pmf(m, nd, 0.5)))
        )
    return {
        "b01": b01,
        "b10": b10,
        "n_discordant": nd,
        "n": int(x.size),
        "statistic": float(m),
        "p_value": p,
        "mid_p_value": float(mid_p),
    }


def _percentile_ci(d: np.ndarray, confidence: float, n_boot: int, seed: int | None):
    """Percentile bootstrap interval of the mean of ``d`` (``scipy.stats.bootstrap``)."""
    _check_confidence(confidence)
    if n_boot < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot}")
    if d.size == 0:
        return (math.nan, math.nan)
    if not np.all(np.isfinite(d)):  # only reachable with inf="propagate"
        m = float(np.mean(d))
        return (m, m)
    if d.size == 1 or np.all(d == d[0]):
        return (float(d[0]), float(d[0]))
    res = _scipy_stats().bootstrap(
        (d,),
        np.mean,
        n_resamples=n_boot,
        confidence_level=confidence,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    return (float(res.confidence_interval.low), float(res.confidence_interval.high))


def _drop(x: np.ndarray, inf: str) -> np.ndarray:
    if inf not in ("drop", "propagate"):
        raise ValueError(f'inf must be "drop" or "propagate", got {inf!r}')
    return x[np.isfinite(x)] if inf == "drop" else x[~np.isnan(x)]


def bootstrap_mean_ci(
    x: Any, confidence: float = 0.95, n_boot: int = 2000, seed: int | None = 0, inf: str = "drop"
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``x`` (NaN ignored; ±inf dropped or
    propagated, see the module docstring). A constant sample gives ``(value, value)``."""
    return _percentile_ci(
        _drop(np.asarray(x, dtype=np.float64).ravel(), inf), confidence, n_boot, seed
    )


def paired_bootstrap_diff(
    x: Any,
    y: Any,
    confidence: float = 0.95,
    n_boot: int = 2000,
    seed: int | None = 0,
    inf: str = "drop",
) -> tuple[float, float]:
    """Percentile bootstrap interval of mean(x − y) over pairs (the per-pair differences are
    resampled). A pair is dropped if either member is NaN (or, with ``inf="drop"``, infinite).
    An interval above 0 means x is larger on average."""
    xa = np.asarray(x, dtype=np.float64).ravel()
    ya = np.asarray(y, dtype=np.float64).ravel()
    if xa.shape != ya.shape:
        raise ValueError(f"x and y must have the same length, got {xa.size} and {ya.size}")
    if inf not in ("drop", "propagate"):
        raise ValueError(f'inf must be "drop" or "propagate", got {inf!r}')
    keep = np.isfinite(xa) & np.isfinite(ya) if inf == "drop" else ~(np.isnan(xa) | np.isnan(ya))
    with np.errstate(invalid="ignore"):
        d = xa[keep] - ya[keep]
    return _percentile_ci(d[~np.isnan(d)], confidence, n_boot, seed)


def median_ignoring_nan(x: Any) -> float:
    """Median of the non-NaN entries (±inf kept); NaN, without a warning, if none is left."""
    arr = np.asarray(x, dtype=np.float64).ravel()
    arr = arr[~np.isnan(arr)]
    return float(np.median(arr)) if arr.size else math.nan


def summarize_rate(bools: Sequence[bool] | np.ndarray, confidence: float = 0.95) -> dict[str, Any]:
    """``{"rate": k/n, "ci": [lo, hi] (Wilson), "n": n, "successes": k}`` (rate NaN for n = 0)."""
    arr = np.asarray(bools).ravel().astype(bool)
    n = int(arr.size)
    k = int(np.count_nonzero(arr))
    lo, hi = wilson_interval(k, n, confidence)
    return {"rate": (k / n) if n else math.nan, "ci": [lo, hi], "n": n, "successes": k}


def summarize(records: Sequence[dict], n_boot: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Aggregate one controller's episodes (rates with Wilson CIs, means with bootstrap CIs)."""
    out: dict[str, Any] = {"episodes": len(records)}
    for k in RATE_KEYS:
        r = summarize_rate([bool(x[k]) for x in records])
        out[f"{k}_rate"] = r["rate"]
        out[f"{k}_ci"] = r["ci"]
    for k in MEAN_KEYS:
        x = np.array([r[k] for r in records], dtype=float)
        out[f"{k}_mean"] = float(np.mean(x)) if len(x) else math.nan
        out[f"{k}_ci"] = list(bootstrap_mean_ci(x, n_boot=n_boot, seed=seed))
    for k in MEDIAN_KEYS:
        x = np.array([math.nan if r[k] is None else r[k] for r in records], dtype=float)
        if k == "time_to_converge":
            out["settled_rate"] = float(np.mean(~np.isnan(x))) if len(x) else math.nan
        out[f"{k}_median"] = median_ignoring_nan(x[np.isfinite(x)]) if len(x) else math.nan
    return out


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjustment of a family of p-values (Holm 1979), in the input order.

    With the m p-values sorted, p(1) ≤ … ≤ p(m), the adjusted p(i) is
    max over j ≤ i of min(1, (m − j + 1)·p(j)); rejecting where the adjusted p < α keeps the
    family-wise error rate at α. NaN stays NaN and is not counted in m.
    [0.01, 0.04, 0.03] → [0.03, 0.06, 0.06].
    """
    p = np.asarray(p_values, dtype=float)
    out = np.full(p.shape, math.nan)
    ok = np.flatnonzero(~np.isnan(p))
    if ok.size == 0:
        return out.tolist()
    if np.any((p[ok] < 0) | (p[ok] > 1)):
        raise ValueError(f"p-values must be in [0, 1], got {p_values!r}")
    order = ok[np.argsort(p[ok], kind="stable")]
    m = order.size
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out.tolist()


def paired_tests(by_controller: dict[str, list[dict]]) -> list[dict[str, Any]]:
    """McNemar's exact test on success for every pair of controllers, paired by seed."""
    out = []
    for a, b in combinations(by_controller, 2):
        sa = {r["seed"]: r["success"] for r in by_controller[a]}
        sb = {r["seed"]: r["success"] for r in by_controller[b]}
        common = sorted(set(sa) & set(sb))
        xa = np.array([sa[s] for s in common], dtype=bool)
        xb = np.array([sb[s] for s in common], dtype=bool)
        t = mcnemar_test(xa, xb)
        ca = {r["seed"]: r["obstacle_collision"] for r in by_controller[a]}
        cb = {r["seed"]: r["obstacle_collision"] for r in by_controller[b]}
        tc = mcnemar_test(
            np.array([ca[s] for s in common], dtype=bool),
            np.array([cb[s] for s in common], dtype=bool),
        )
        out.append(
            {
                "a": a,
                "b": b,
                "episodes": len(common),
                "success_a": int(xa.sum()),
                "success_b": int(xb.sum()),
                "only_a_succeeds": int(t["b10"]),
                "only_b_succeeds": int(t["b01"]),
                "p_value": float(t["p_value"]),
                "obstacle_collision_p_value": float(tc["p_value"]),
                "test": "McNemar exact (two-sided binomial on discordant pairs), on success",
            }
        )
    return out
