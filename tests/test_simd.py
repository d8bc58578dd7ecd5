"""The native batch's SIMD lanes: every instruction set gives the same bits, and the level
is chosen (and can be overridden) the documented way."""

from __future__ import annotations

import numpy as np
import pytest

from fvsa_env import _core
from fvsa_env.envs.common import make_batch

LEVELS = ("scalar", "avx2", "avx512")
RANK = {lv: k for k, lv in enumerate(LEVELS)}


def _run(level: str, monkeypatch: pytest.MonkeyPatch, kwargs: dict, steps: int = 40):
    monkeypatch.setenv("FVSA_SIMD", level)
    core = make_batch(11, 2, 30, kwargs)
    rng = np.random.default_rng(5)
    obs = [core.reset(3)]
    out = []
    for _ in range(steps):
        r = core.step(rng.uniform(-1, 1, (11, core.act_dim)).astype(np.float32))
        obs.append(r["obs"])
        out.append((r["reward"], r["terminated"], r["truncated"], r["reset"]))
    return core.simd, np.stack(obs), out, [core.metrics(i) for i in range(11)]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"formation": "ring", "n_agents": 10, "field": "medium"},
        {"formation": "pentagon", "field": "dense", "action_mode": "accel"},
    ],
)
def test_every_simd_level_gives_the_same_bits(monkeypatch, kwargs):
    # 11 environments, 2 threads, episodes of 30 steps: lane pools with autoresets
    # in them and a partly filled pool
    best = _core.simd_detected()
    runs = {lv: _run(lv, monkeypatch, kwargs) for lv in LEVELS}
    for lv, (got, obs, out, metrics) in runs.items():
        assert got == LEVELS[min(RANK[lv], RANK[best])]
        ref_obs, ref_out, ref_metrics = runs["scalar"][1:]
        assert obs.tobytes() == ref_obs.tobytes(), lv
        for a, b in zip(out, ref_out, strict=True):
            for x, y in zip(a, b, strict=True):
                assert np.asarray(x).tobytes() == np.asarray(y).tobytes(), lv
        assert metrics == ref_metrics
    assert any(r[3].any() for r in runs["scalar"][2]), "no autoreset: the test is weaker"


def test_default_level_is_avx2_where_the_cpu_has_it(monkeypatch):
    monkeypatch.delenv("FVSA_SIMD", raising=False)
    core = make_batch(2, 1, None, {})
    best = _core.simd_detected()
    assert core.simd == ("avx2" if RANK[best] >= RANK["avx2"] else "scalar")
    assert core.lanes == (4 if core.simd == "avx2" else 1)


def test_unknown_simd_level_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("FVSA_SIMD", "avx9")
    with pytest.raises(ValueError, match=r"FVSA_SIMD.*avx9"):
        make_batch(2, 1, None, {})


def test_empty_simd_level_is_the_default(monkeypatch):
    monkeypatch.delenv("FVSA_SIMD", raising=False)
    default = make_batch(2, 1, None, {}).simd
    for blank in ("", "  "):
        monkeypatch.setenv("FVSA_SIMD", blank)
        assert make_batch(2, 1, None, {}).simd == default
