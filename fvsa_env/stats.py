"""Statistics for paired controller benchmarks.

Every controller in the benchmark is run on the *same* random episodes (same seeds),
so comparisons are paired: per-episode success flags are compared with McNemar's
test and per-episode metrics with a paired bootstrap of the mean difference.

Conventions used throughout
---------------------------
* ``confidence`` is the two-sided coverage level, e.g. ``0.95``.
* NaN entries mean "no value" (e.g. a metric that is undefined for an episode) and
  are ignored. For paired functions a pair is dropped if either member is NaN.
* Infinite entries (e.g. "time to goal" of an episode that never reached it) are
  *dropped by default* (``inf="drop"``) so that a CI describes the finite values;
  report the fraction of infinite episodes separately, e.g. with
  :func:`summarize_rate`. With ``inf="propagate"`` an infinite value is kept, the
  sample mean is then infinite (or NaN if both signs occur) and the interval is
  returned degenerate as ``(mean, mean)`` -- the percentile bootstrap of such a
  sample is meaningless because almost every resample contains the infinity.
* Empty input (after dropping) gives ``(nan, nan)`` for intervals.
* Randomness only ever comes from ``numpy.random.default_rng(seed)``; the global
  NumPy RNG is never touched, so results are reproducible given ``seed``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np


def _scipy_stats():
    # imported on use, so that `fvsa-env simulate` and `--help` need numpy only
    from scipy import stats

    return stats


__all__ = [
    "wilson_interval",
    "mcnemar_test",
    "bootstrap_mean_ci",
    "paired_bootstrap_diff",
    "median_ignoring_nan",
    "summarize_rate",
]

# Upper bound on the number of elements of one (n_boot_chunk, n) index block, to
# keep bootstrap memory bounded for long samples.
_MAX_BLOCK = 4_000_000


def _z(confidence: float) -> float:
    """Two-sided standard-normal quantile z = Phi^-1(1 - (1 - confidence) / 2)."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    return float(_scipy_stats().norm.ppf(0.5 + confidence / 2.0))


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion.

    With p̂ = k/n and z the two-sided normal quantile::

        centre     = (p̂ + z²/(2n)) / (1 + z²/n)
        half-width = z / (1 + z²/n) · sqrt(p̂(1 − p̂)/n + z²/(4n²))
        CI         = [centre − half-width, centre + half-width]

    The bounds are clipped to [0, 1] and are exactly 0 (resp. 1) when k = 0
    (resp. k = n). ``n == 0`` returns the uninformative ``(0.0, 1.0)``.

    Examples (95 %): 8/10 → (0.4902, 0.9433); 0/10 → (0, 0.2775); 10/10 → (0.7225, 1).
    """
    k = int(successes)
    n = int(n)
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"need 0 <= successes <= n, got successes={k}, n={n}")
    z = _z(confidence)
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2.0 * n)) / denom
    half = (z / denom) * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n))
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return (float(lo), float(hi))


def _as_bool_1d(a: Any, name: str) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    return arr.astype(bool)


def mcnemar_test(a: Any, b: Any) -> dict[str, float | int]:
    """Exact (binomial) two-sided McNemar test on paired success flags.

    ``a[i]`` and ``b[i]`` are the outcomes of controllers A and B on episode *i*.
    Only discordant pairs carry information:

    * ``b01`` = #{A fails, B succeeds},  ``b10`` = #{A succeeds, B fails},
    * under H0 (equal success probability) b01 ~ Binomial(b01 + b10, 1/2).

    Returns a dict with

    * ``b01``, ``b10``, ``n_discordant`` (= b01 + b10), ``n`` (number of pairs);
    * ``statistic`` = min(b01, b10) (the exact test's statistic, as statsmodels);
    * ``p_value`` = min(1, 2 · BinomCDF(min(b01, b10); b01 + b10, 1/2));
    * ``mid_p_value`` = min(1, 2 · [BinomCDF(m; N, 1/2) − ½ · BinomPMF(m; N, 1/2)]),
      the less conservative mid-p variant.

    With no discordant pairs both p-values are 1.0.
    Example: b01 = 1, b10 = 9 → p = 2 · BinomCDF(1; 10, ½) = 0.021484375.
    """
    x = _as_bool_1d(a, "a")
    y = _as_bool_1d(b, "b")
    if x.shape != y.shape:
        raise ValueError(f"a and b must have the same length, got {x.size} and {y.size}")
    b01 = int(np.count_nonzero(~x & y))
    b10 = int(np.count_nonzero(x & ~y))
    nd = b01 + b10
    m = min(b01, b10)
    if nd == 0:
        p = 1.0
        mid_p = 1.0
    else:
        cdf = float(_scipy_stats().binom.cdf(m, nd, 0.5))
        pmf = float(_scipy_stats().binom.pmf(m, nd, 0.5))
        p = min(1.0, 2.0 * cdf)
        mid_p = min(1.0, 2.0 * (cdf - 0.5 * pmf))
    return {
        "b01": b01,
        "b10": b10,
        "n_discordant": nd,
        "n": int(x.size),
        "statistic": float(m),
        "p_value": float(p),
        "mid_p_value": float(mid_p),
    }


def _clean(x: Any, inf: str) -> np.ndarray:
    """Flatten to float64, drop NaN and (if ``inf == "drop"``) ±inf."""
    if inf not in ("drop", "propagate"):
        raise ValueError(f'inf must be "drop" or "propagate", got {inf!r}')
    arr = np.asarray(x, dtype=np.float64).ravel()
    keep = np.isfinite(arr) if inf == "drop" else ~np.isnan(arr)
    return arr[keep]


def _bootstrap_means(d: np.ndarray, n_boot: int, seed: int | None) -> np.ndarray:
    """Means of ``n_boot`` resamples (with replacement) of ``d``."""
    rng = np.random.default_rng(seed)
    n = d.size
    out = np.empty(n_boot, dtype=np.float64)
    chunk = max(1, _MAX_BLOCK // n)
    for start in range(0, n_boot, chunk):
        stop = min(n_boot, start + chunk)
        idx = rng.integers(0, n, size=(stop - start, n))
        out[start:stop] = d[idx].mean(axis=1)
    return out


def _percentile_ci(d: np.ndarray, confidence: float, n_boot: int, seed: int | None):
    _z(confidence)  # validates confidence
    if n_boot < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot}")
    if d.size == 0:
        return (math.nan, math.nan)
    if not np.all(np.isfinite(d)):  # only reachable with inf="propagate"
        m = float(np.mean(d))
        return (m, m)
    if d.size == 1 or np.all(d == d[0]):
        m = float(d[0])
        return (m, m)
    means = _bootstrap_means(d, n_boot, seed)
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
    return (float(lo), float(hi))


def bootstrap_mean_ci(
    x: Any,
    confidence: float = 0.95,
    n_boot: int = 2000,
    seed: int | None = 0,
    inf: str = "drop",
) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of the mean of ``x``.

    Draw ``n_boot`` resamples of size n with replacement (RNG
    ``numpy.random.default_rng(seed)``), take each resample's mean, and return the
    ``(1 − c)/2`` and ``(1 + c)/2`` empirical quantiles of those means (NumPy's
    default linear interpolation).

    NaNs are ignored; infinities are dropped (default) or propagated, see the
    module docstring. Empty / all-NaN input → ``(nan, nan)``; a constant sample
    (including n = 1) → ``(value, value)``.
    """
    return _percentile_ci(_clean(x, inf), confidence, n_boot, seed)


def paired_bootstrap_diff(
    x: Any,
    y: Any,
    confidence: float = 0.95,
    n_boot: int = 2000,
    seed: int | None = 0,
    inf: str = "drop",
) -> tuple[float, float]:
    """Percentile bootstrap CI of mean(x − y) for paired samples.

    Pairs ``(x[i], y[i])`` are resampled together, which is equivalent to
    bootstrapping the per-episode differences d_i = x_i − y_i; that is what is
    done. A pair is dropped if either member is NaN. With ``inf="drop"`` (default)
    a pair is dropped if either member is infinite; with ``"propagate"`` infinite
    differences are kept (and ``inf − inf`` pairs become NaN and are dropped).

    A CI entirely above 0 means x is larger than y on average.
    """
    xa = np.asarray(x, dtype=np.float64).ravel()
    ya = np.asarray(y, dtype=np.float64).ravel()
    if xa.shape != ya.shape:
        raise ValueError(f"x and y must have the same length, got {xa.size} and {ya.size}")
    if inf == "drop":
        keep = np.isfinite(xa) & np.isfinite(ya)
        xa, ya = xa[keep], ya[keep]
    elif inf == "propagate":
        keep = ~(np.isnan(xa) | np.isnan(ya))
        xa, ya = xa[keep], ya[keep]
    else:
        raise ValueError(f'inf must be "drop" or "propagate", got {inf!r}')
    with np.errstate(invalid="ignore"):
        d = xa - ya
    return _percentile_ci(d[~np.isnan(d)], confidence, n_boot, seed)


def median_ignoring_nan(x: Any) -> float:
    """Median of the non-NaN entries of ``x`` (±inf are kept; they are ordered
    normally). Returns NaN, without a RuntimeWarning, if nothing is left."""
    arr = np.asarray(x, dtype=np.float64).ravel()
    arr = arr[~np.isnan(arr)]
    if arr.size == 0:
        return math.nan
    return float(np.median(arr))


def summarize_rate(bools: Sequence[bool] | np.ndarray, confidence: float = 0.95) -> dict[str, Any]:
    """Success rate with a Wilson interval.

    Returns ``{"rate": k/n, "ci": [lo, hi], "n": n, "successes": k}``. For n = 0 the
    rate is NaN and the interval is [0.0, 1.0]. Plain Python types are returned so
    the dict is directly JSON-serialisable (except NaN for n = 0).
    """
    arr = np.asarray(bools).ravel().astype(bool)
    n = int(arr.size)
    k = int(np.count_nonzero(arr))
    lo, hi = wilson_interval(k, n, confidence)
    return {"rate": (k / n) if n else math.nan, "ci": [lo, hi], "n": n, "successes": k}
