"""The benchmark's statistics (fvsa_env.benchmark.summary, on scipy.stats): known values, the
closed-form Wilson interval, McNemar's p-value by exact enumeration, and the bootstrap's
handling of seeds, NaN, infinities and empty input."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

pytest.importorskip("scipy.stats")

from fvsa_env.benchmark import summary as st  # noqa: E402
from fvsa_env.report import format_p  # noqa: E402


def _pairs(b01: int, b10: int, both: int = 0, neither: int = 0):
    """Paired flags with the given discordant/concordant counts."""
    a = [False] * b01 + [True] * b10 + [True] * both + [False] * neither
    b = [True] * b01 + [False] * b10 + [True] * both + [False] * neither
    return np.array(a), np.array(b)


# ----------------------------------------------------------------------------- Wilson


@pytest.mark.parametrize(
    ("k", "n", "expected"),
    [
        (8, 10, (0.4902, 0.9433)),
        (0, 10, (0.0, 0.2775)),
        (10, 10, (0.7225, 1.0)),
        (5, 10, (0.2366, 0.7634)),
    ],
)
def test_wilson_known_values(k, n, expected):
    lo, hi = st.wilson_interval(k, n)
    assert lo == pytest.approx(expected[0], abs=1e-3)
    assert hi == pytest.approx(expected[1], abs=1e-3)


def test_wilson_explicit_formula():
    z = 1.959963984540054  # the standard normal's 0.975 quantile
    for k, n in [(3, 7), (8, 10), (1, 50), (49, 50), (120, 200)]:
        p = k / n
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        lo, hi = st.wilson_interval(k, n)
        assert lo == pytest.approx(centre - half, abs=1e-12)
        assert hi == pytest.approx(centre + half, abs=1e-12)


def test_wilson_edges_symmetry_and_confidence():
    assert st.wilson_interval(0, 0) == (0.0, 1.0)
    assert st.wilson_interval(0, 10)[0] == 0.0
    assert st.wilson_interval(10, 10)[1] == 1.0
    lo, hi = st.wilson_interval(3, 20)
    lo2, hi2 = st.wilson_interval(17, 20)
    assert lo == pytest.approx(1 - hi2) and hi == pytest.approx(1 - lo2)
    w90 = np.diff(st.wilson_interval(8, 10, confidence=0.90))[0]
    w99 = np.diff(st.wilson_interval(8, 10, confidence=0.99))[0]
    assert w90 < w99
    with pytest.raises(ValueError):
        st.wilson_interval(11, 10)
    with pytest.raises(ValueError):
        st.wilson_interval(1, 10, confidence=1.5)


# ---------------------------------------------------------------------------- McNemar


def test_mcnemar_exact_known_value():
    a, b = _pairs(b01=1, b10=9, both=30, neither=5)
    r = st.mcnemar_test(a, b)
    assert (r["b01"], r["b10"], r["n_discordant"], r["n"]) == (1, 9, 10, 45)
    assert r["statistic"] == 1
    assert r["p_value"] == pytest.approx(0.021484375, abs=1e-9)
    # mid-p: 2 * (cdf(1) - pmf(1) / 2) = 2 * (11 - 5) / 1024
    assert r["mid_p_value"] == pytest.approx(12 / 1024)


def test_mcnemar_direction_and_symmetry():
    a, b = _pairs(b01=9, b10=1)
    r = st.mcnemar_test(a, b)
    assert (r["b01"], r["b10"]) == (9, 1)
    assert r["p_value"] == pytest.approx(0.021484375)
    r2 = st.mcnemar_test(b, a)
    assert (r2["b01"], r2["b10"]) == (1, 9) and r2["p_value"] == r["p_value"]


@pytest.mark.parametrize(("b01", "b10"), [(5, 5), (0, 0), (1, 1)])
def test_mcnemar_balanced_or_no_discordant_is_one(b01, b10):
    a, b = _pairs(b01, b10, both=3, neither=2)
    r = st.mcnemar_test(a, b)
    assert r["p_value"] == 1.0
    assert r["mid_p_value"] <= 1.0


def test_mcnemar_matches_exact_enumeration():
    """p = min(1, 2 P(X <= min(b01, b10))), X ~ Binomial(b01 + b10, 1/2), summed exactly."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        a = rng.random(60) < 0.6
        b = rng.random(60) < 0.5
        r = st.mcnemar_test(a, b)
        nd, m = r["n_discordant"], min(r["b01"], r["b10"])
        if nd == 0:
            continue
        exact = min(1.0, 2 * sum(math.comb(nd, i) for i in range(m + 1)) / 2**nd)
        assert r["p_value"] == pytest.approx(exact, rel=1e-9)


def test_p_values_below_the_float_range_print_as_a_bound():
    from fvsa_env.benchmark.report import format_report

    tiny = st.mcnemar_test(*_pairs(0, 1100))  # 2 * 2**-1100: below the smallest float
    assert tiny["p_value"] == 0.0
    some = st.mcnemar_test(*_pairs(0, 900))  # 2 * 2**-900 = 2.37e-271: a float
    assert some["p_value"] > 0.0
    assert format_p(tiny["p_value"]) == "< 1e-300"
    assert format_p(some["p_value"]) == f"{some['p_value']:.3g}" == "2.37e-271"
    assert format_p(0.0123, ".1e") == "1.2e-02"
    by = {
        "a": [{"seed": s, "success": False, "obstacle_collision": True} for s in range(1100)],
        "b": [{"seed": s, "success": True, "obstacle_collision": False} for s in range(1100)],
    }
    table = format_report(
        {
            "config": {"episodes": 1100, "formation": "f", "field": "g", "seeds": [0, 1099]},
            "controllers": {},
            "paired": st.paired_tests(by),
        }
    )
    row = next(line for line in table.splitlines() if line.startswith("a vs b"))
    assert row.split()[-4:] == ["<", "1e-300", "<", "1e-300"]


def test_mcnemar_input_validation():
    with pytest.raises(ValueError):
        st.mcnemar_test([True, False], [True])
    r = st.mcnemar_test([1, 0, 1], [0, 1, 1])  # 0/1 ints are accepted
    assert (r["b01"], r["b10"]) == (1, 1)


# -------------------------------------------------------------------------- bootstrap


def test_bootstrap_deterministic_under_seed():
    x = np.random.default_rng(0).normal(size=50)
    assert st.bootstrap_mean_ci(x, seed=7) == st.bootstrap_mean_ci(x, seed=7)
    assert st.bootstrap_mean_ci(x, seed=7) != st.bootstrap_mean_ci(x, seed=8)


def test_bootstrap_does_not_touch_global_rng():
    np.random.seed(123)
    state = np.random.get_state()
    st.bootstrap_mean_ci(np.arange(20.0))
    st.paired_bootstrap_diff(np.arange(20.0), np.arange(20.0)[::-1])
    after = np.random.get_state()
    assert state[0] == after[0] and np.array_equal(state[1], after[1]) and state[2] == after[2]


def test_bootstrap_contains_true_mean_and_has_sane_width():
    x = np.random.default_rng(1).normal(3.0, 1.0, size=400)
    lo, hi = st.bootstrap_mean_ci(x)
    assert lo < 3.0 < hi
    assert lo < x.mean() < hi
    # normal-theory width 2 * 1.96 / sqrt(400) ~ 0.196
    assert 0.15 < hi - lo < 0.25


def test_bootstrap_coverage_on_normal_samples():
    rng = np.random.default_rng(2)
    trials, hits = 200, 0
    for i in range(trials):
        x = rng.normal(1.0, 2.0, size=40)
        lo, hi = st.bootstrap_mean_ci(x, n_boot=500, seed=i)
        hits += lo <= 1.0 <= hi
    # percentile bootstrap slightly under-covers at n = 40; expect ~0.93-0.95
    assert 0.87 <= hits / trials <= 0.99


def test_bootstrap_nan_inf_and_empty():
    x = np.array([1.0, 2.0, 3.0, 4.0, 10.0])
    with_nan = np.array([1.0, np.nan, 2.0, 3.0, np.nan, 4.0, 10.0])
    assert st.bootstrap_mean_ci(with_nan, seed=5) == st.bootstrap_mean_ci(x, seed=5)
    with_inf = np.append(x, [np.inf, -np.inf])
    assert st.bootstrap_mean_ci(with_inf, seed=5) == st.bootstrap_mean_ci(x, seed=5)
    assert st.bootstrap_mean_ci(np.append(x, np.inf), inf="propagate") == (np.inf, np.inf)
    for empty in ([], [np.nan, np.nan], [np.inf]):
        lo, hi = st.bootstrap_mean_ci(empty)
        assert math.isnan(lo) and math.isnan(hi)
    assert st.bootstrap_mean_ci([2.5]) == (2.5, 2.5)
    assert st.bootstrap_mean_ci([2.5, 2.5, 2.5]) == (2.5, 2.5)
    with pytest.raises(ValueError):
        st.bootstrap_mean_ci(x, inf="keep")


def test_bootstrap_long_sample():
    x = np.random.default_rng(4).exponential(size=5000)
    lo, hi = st.bootstrap_mean_ci(x, n_boot=1000, seed=0)
    assert lo < x.mean() < hi


def test_paired_diff_sign():
    rng = np.random.default_rng(5)
    base = rng.normal(10.0, 5.0, size=100)  # large between-episode spread
    x = base + 0.3 + rng.normal(0.0, 0.1, size=100)
    y = base
    lo, hi = st.paired_bootstrap_diff(x, y)
    assert 0.0 < lo < 0.3 < hi
    lo2, hi2 = st.paired_bootstrap_diff(y, x)
    assert hi2 < 0.0
    assert lo2 == pytest.approx(-hi, abs=0.05) and hi2 == pytest.approx(-lo, abs=0.05)
    # pairing removes the between-episode variance: much tighter than an unpaired CI
    ulo, uhi = st.bootstrap_mean_ci(x)
    assert (hi - lo) < 0.2 * (uhi - ulo)


def test_paired_diff_drops_incomplete_pairs():
    x = np.array([1.0, 2.0, np.nan, 4.0, np.inf, 6.0])
    y = np.array([0.0, 1.0, 5.0, np.nan, 1.0, 5.0])
    # only pairs 0, 1, 5 survive, all with difference 1
    assert st.paired_bootstrap_diff(x, y) == (1.0, 1.0)
    lo, hi = st.paired_bootstrap_diff([np.nan], [1.0])
    assert math.isnan(lo) and math.isnan(hi)
    with pytest.raises(ValueError):
        st.paired_bootstrap_diff([1.0, 2.0], [1.0])


# ---------------------------------------------------------------------------- helpers


def test_median_ignoring_nan():
    assert st.median_ignoring_nan([1.0, np.nan, 3.0, 2.0]) == 2.0
    assert st.median_ignoring_nan([1.0, np.inf, 2.0]) == 2.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert math.isnan(st.median_ignoring_nan([np.nan, np.nan]))
        assert math.isnan(st.median_ignoring_nan([]))


def test_summarize_rate():
    s = st.summarize_rate([True, True, False, True])
    assert s["rate"] == 0.75 and s["n"] == 4 and s["successes"] == 3
    assert s["ci"] == list(st.wilson_interval(3, 4))
    json.dumps(s)
    e = st.summarize_rate([])
    assert math.isnan(e["rate"]) and e["ci"] == [0.0, 1.0] and e["n"] == 0


def test_holm_known_values_and_order():
    assert st.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    # step-down: monotone in the sorted order, capped at 1, NaN left out of the family
    adj = st.holm([0.5, float("nan"), 0.001, 0.02])
    assert math.isnan(adj[1])
    assert adj[2] == pytest.approx(0.003) and adj[3] == pytest.approx(0.04)
    assert adj[0] == pytest.approx(min(1.0, max(0.04, 0.5)))
    assert st.holm([]) == [] and st.holm([0.7]) == [0.7]
    with pytest.raises(ValueError, match="p-values"):
        st.holm([0.1, 1.5])


def test_holm_rejects_what_bonferroni_does_and_never_fewer():
    rng = np.random.default_rng(3)
    for _ in range(50):
        p = rng.uniform(0, 0.1, size=8)
        adj = np.array(st.holm(p))
        assert np.all(adj >= p - 1e-15)  # never below the raw p
        assert np.all((np.minimum(1, 8 * p) < 0.05) <= (adj < 0.05))
