"""The plain numpy baseline of benchmarks/ implements the same physics as fvsa_env.testing.reference.

A correctness test of the baseline that the throughput benchmark compares the engine with
(not a timing test): its right-hand side equals the reference's at arbitrary states, its
short rollouts follow the Radau solution, and its stability bound is where the spec says.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from tests.helpers.common import ROOT

pytest.importorskip("scipy")

sys.path.insert(0, str(ROOT / "benchmarks"))

from numpy_baseline import (  # noqa: E402
    NumpyBatch,
    amplification_radius,
    linear_stability_substeps,
)

from fvsa_env import Scenario  # noqa: E402
from fvsa_env.testing.reference import ReferenceModel, reference_rollout  # noqa: E402

GAIN = {"nu_gain": 10.0}


def _scenarios() -> list[dict]:
    """A batch that exercises every code path: different chain orders (random shapes),
    different obstacle counts (padding), different co-leader counts (fallback to all agents
    with s = 0), a per-agent mass and "avoid": "all"."""
    out = []
    for seed in range(3):
        s = Scenario.random(seed, formation="random", n_agents=6, field="medium", controller=GAIN)
        out.append(s.to_dict())
    out[1]["formation"]["mass"] = [1.0, 2.0, 0.5, 1.5, 1.0, 3.0]
    out[2]["controller"]["avoid"] = "all"
    out[2]["obstacles"] = out[2]["obstacles"][:1]
    return out


def _state(model: ReferenceModel, rng: np.random.Generator) -> np.ndarray:
    """A state near an obstacle-laden path: start positions perturbed, random velocities."""
    q = model.q0 + rng.normal(0.0, 0.5, model.q0.shape)
    v = rng.normal(0.0, 1.0, model.q0.shape)
    return np.concatenate([q[:, 0], q[:, 1], v[:, 0], v[:, 1]])


def test_batched_right_hand_side_equals_the_reference():
    ds = _scenarios()
    counts = {ReferenceModel(d).avoids.sum() for d in ds}
    assert len(counts) > 1, "the batch should mix co-leader counts"
    nb = NumpyBatch(ds, substeps=10)
    assert not all(c[-1] for c in nb.chains), "the batch should mix chain orders"
    rng = np.random.default_rng(0)
    ys = [_state(m, rng) for m in nb.models]
    n = nb.n
    X = np.stack([y[:n] for y in ys])
    Y = np.stack([y[n : 2 * n] for y in ys])
    VX = np.stack([y[2 * n : 3 * n] for y in ys])
    VY = np.stack([y[3 * n :] for y in ys])
    ax, ay = nb.accel(X, Y, VX, VY)
    for b, (m, y) in enumerate(zip(nb.models, ys, strict=True)):
        want = m.rhs(0.0, y)
        scale = np.abs(want).max()
        np.testing.assert_allclose(ax[b], want[2 * n : 3 * n], rtol=0, atol=1e-11 * scale)
        np.testing.assert_allclose(ay[b], want[3 * n :], rtol=0, atol=1e-11 * scale)


def test_residual_dnu_adds_to_nu():
    d = _scenarios()[0]
    nb = NumpyBatch([d], substeps=10)
    m = nb.models[0]
    y = _state(m, np.random.default_rng(1))
    n = nb.n
    args = (y[None, :n], y[None, n : 2 * n], y[None, 2 * n : 3 * n], y[None, 3 * n :])
    base = np.concatenate(nb.accel(*args), axis=1)
    dnu = np.zeros((1, n))
    dnu[0, m.coleaders[0]] = 3.0
    nb.dnu = np.take_along_axis(dnu, nb.av, 1)
    nb._dnu_active = True
    diff = np.concatenate(nb.accel(*args), axis=1) - base
    j = m.coleaders[0]
    R = (
        y[2 * n + j] + m.alpha * (y[j] - m.goals[j, 0]),
        y[3 * n + j] + m.alpha * (y[n + j] - m.goals[j, 1]),
    )
    expect = np.zeros(2 * n)
    expect[j] = -3.0 * R[1] / m.mass[j]
    expect[n + j] = 3.0 * R[0] / m.mass[j]
    np.testing.assert_allclose(diff[0], expect, atol=1e-12)


def test_short_rollout_follows_radau():
    # a short start-goal distance: the formation meets its obstacles early
    s = Scenario.random(
        3,
        formation="pentagon",
        field={"preset": "medium", "distance": [6.0, 7.0]},
        controller=GAIN,
    )
    d = s.to_dict()
    H = 0.3
    _, ref = reference_rollout(d, duration=H)
    N = linear_stability_substeps([d])
    errs = {}
    for scheme in ("symplectic", "heun"):
        _, pos = NumpyBatch([d], N, scheme=scheme).rollout(H)
        assert pos.shape == (ref.shape[0], 1, *ref.shape[1:])
        errs[scheme] = np.abs(pos[:, 0] - ref).max()
    # first order at h ≈ 4.6e-5 (errors grow ~linearly in h), second order far below
    assert errs["symplectic"] < 1e-3, errs
    assert errs["heun"] < 1e-6, errs
    # and the ν term matters here (the test would see a wrong ν)
    d0 = {**d, "controller": {**d["controller"], "nu_gain": 0.0}}
    _, pos0 = NumpyBatch([d0], N, scheme="heun").rollout(H)
    assert np.abs(pos0[:, 0] - ref).max() > 100 * errs["heun"]


def test_stability_bound_is_the_fast_mode():
    d = Scenario.random(0, formation="pentagon", field="medium", controller=GAIN).to_dict()
    N = linear_stability_substeps([d])
    h = 0.05 / N
    # the fast mode is near −4C/m = −48000 1/s: h ≈ 2/48000 ≈ 4.2e-5 or a little above
    assert 3.5e-5 < h < 5.5e-5, h
    m = ReferenceModel(d)
    assert amplification_radius(m, h) <= 1.0 + 1e-12
    assert amplification_radius(m, 0.05 / (N - 1)) > 1.0
    # well below the bound the explicit run blows up within a few control steps
    nb = NumpyBatch([d], int(0.9 * N))
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(4):
            nb.step()
    assert nb.diverged()
    nb = NumpyBatch([d], N)
    for _ in range(2):
        nb.step()
    assert not nb.diverged()
