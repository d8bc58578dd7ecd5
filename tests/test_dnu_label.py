"""The Δν label (the residual on ν closest to the planner's acceleration) and the controller
that plays it."""

from __future__ import annotations

import numpy as np
import pytest

from fvsa_env.controllers import resolve
from fvsa_env.controllers.dnu_label import dnu_labels
from fvsa_env.controllers.planner import GAIN
from fvsa_env.observation import SCALES, per_slot, slot_feature, slot_index


def _block(e, v, alpha, nu, active=True):
    """One slot's observation block for goal error e, velocity v, R = v + alpha e, ν."""
    row = np.zeros(per_slot(4))
    e, v = np.asarray(e, float), np.asarray(v, float)
    row[slot_feature("goal_error")] = e / SCALES["length"]
    row[slot_feature("velocity")] = v / SCALES["speed"]
    row[slot_feature("combined_error")] = (v + alpha * e) / SCALES["combined"]
    row[slot_index("nu")] = np.arcsinh(nu) / SCALES["nu"]
    row[slot_index("active")] = 1.0 if active else 0.0
    return row


def test_the_label_is_the_least_squares_along_r_perp():
    """Make the planner's force differ from the tuned law's by c·R⊥ + β·R: the label is
    Δν = c − ν (the R component is out of Δν's reach), whatever β."""
    alpha, b, scale = 0.5, 0.7, 100.0
    e, v, nu = np.array([3.0, -1.0]), np.array([0.4, 0.9]), 2.5
    r = v + alpha * e
    perp = np.array([-r[1], r[0]])
    have = -(b + alpha) * v - b * alpha * e
    planner_law = -2 * GAIN * v - GAIN * GAIN * e
    for c, beta in ((1.3, 0.0), (-4.0, 2.0), (0.0, -3.0)):
        waypoint = have + c * perp + beta * r - planner_law
        a = dnu_labels(_block(e, v, alpha, nu)[None], alpha, b, waypoint, scale)
        assert a.shape == (1,)
        assert a[0] == pytest.approx((c - nu) / scale, rel=1e-5, abs=1e-6)


def test_the_label_is_clipped_and_zero_where_it_cannot_act():
    alpha, b = 0.5, 0.5
    blocks = np.stack(
        [
            _block([30.0, 0.0], [0.0, 0.0], alpha, 0.0),  # far: a large label, clipped
            _block([0.0, 0.0], [0.0, 0.0], alpha, 0.0),  # at rest at the goal: R = 0
            _block([3.0, 1.0], [0.0, 0.0], alpha, 0.0, active=False),  # padding slot
        ]
    )
    a = dnu_labels(blocks, alpha, b, np.array([0.0, 50.0]), 1.0)
    assert abs(a[0]) == 1.0
    assert a[1] == 0.0 and a[2] == 0.0


def test_the_ceiling_plays_in_the_nu_mode_over_the_tuned_law():
    c = resolve("dnu-ceiling", "pentagon", "medium")
    assert c.env_kwargs["action_mode"] == "nu"
    assert (
        c.env_kwargs["nu_gain"] == resolve("analytic", "pentagon", "medium").env_kwargs["nu_gain"]
    )
    with pytest.raises(ValueError, match="scenarios"):
        c.reset()

    from fvsa_env.controllers.env import ControlledEnv

    env = ControlledEnv(c, formation="pentagon", field="medium")
    env.reset(seed=5)
    acts = []
    for _ in range(20):
        a = env.controller_action()
        env.step(a)
        acts.append(a)
    acts = np.asarray(acts)
    assert acts.shape[1] == 5
    assert np.all(np.abs(acts) <= 1.0) and np.any(acts != 0.0)
