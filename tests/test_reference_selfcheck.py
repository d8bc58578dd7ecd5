"""Self-checks of the pure numpy/scipy reference (fvsa_env/testing/reference.py): the model
itself, against the spec's invariants, with no call into the Rust engine."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("scipy")

from fvsa_env.testing import reference as ref  # noqa: E402
from tests.helpers.common import PENTAGON  # noqa: E402


def scenario(shape=PENTAGON, **over) -> dict:
    """A canonical scenario dict (all keys present), with top-level sections overridden."""
    s = {
        "name": "selfcheck",
        "formation": {
            "shape": [list(p) for p in shape],
            "mass": 1.0,
            "stiffness": 5500.0,
            "damping": 12000.0,
            "coleaders": "hull",
        },
        "start": {"center": [-12.0, -9.0]},
        "goal": {"center": [0.0, 0.0]},
        "controller": {
            "alpha": 1.0,
            "b": 1.0,
            "nu_gain": 1.0,
            "avoid": "coleaders",
            "nu_d_min": 0.01,
        },
        "obstacles": [],
        "sim": {"duration": 20.0, "dt": 0.05, "max_substep": 0.01, "contact_distance": 0.1},
    }
    for k, v in over.items():
        s[k] = v
    return s


def random_state(model, seed=0, scale=3.0):
    rng = np.random.default_rng(seed)
    return model.initial_state() + scale * rng.normal(size=4 * model.n)


# ---------------------------------------------------------------- (1) internal forces


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_internal_forces_sum_to_zero(seed):
    # a shared abscissa (agents 0 and 2), per-link heterogeneous K and C, unequal masses
    shape = [[0.0, 0.0], [1.0, 0.5], [0.0, 1.5], [2.0, -1.0], [-1.0, 0.7]]
    n = len(shape)
    rng = np.random.default_rng(seed)
    f = {
        "shape": shape,
        "mass": list(rng.uniform(0.5, 2.0, n)),
        "stiffness": {
            "x": list(rng.uniform(100, 6000, n - 1)),
            "y": list(rng.uniform(100, 6000, n - 1)),
        },
        "damping": {
            "x": list(rng.uniform(100, 12000, n - 1)),
            "y": list(rng.uniform(100, 12000, n - 1)),
        },
        "coleaders": "hull",
    }
    ctl = {"alpha": 1.3, "b": 0.7, "nu_gain": 5.0, "avoid": "none", "nu_d_min": 0.01}
    obstacles = [{"center": [1.0, 1.0], "radius": 0.5}]
    model = ref.ReferenceModel(
        scenario(shape, formation=f, controller=ctl, obstacles=obstacles), []
    )
    y = random_state(model, seed)
    q, v = model.unpack(y)
    uf = model.formation_forces(q, v)
    scale = np.abs(uf).max()
    assert scale > 1.0
    np.testing.assert_allclose(uf.sum(axis=0), 0.0, atol=1e-12 * scale)
    # no co-leader terms: the total control is u_f, and Σ m_i a_i = 0 on each axis
    np.testing.assert_allclose(ref.controls(model, y), uf, rtol=0, atol=1e-12 * scale)
    acc = model.rhs(0.0, y)[2 * n :].reshape(2, n) * model.mass
    np.testing.assert_allclose(acc.sum(axis=1), 0.0, atol=1e-10 * scale)


def test_matrix_form_matches_link_by_link():
    obstacles = [{"center": [-6.0, -4.2], "radius": 1.0}, {"center": [-2.5, -2.2], "radius": 0.7}]
    for avoid in ("coleaders", "all", "none"):
        ctl = {"alpha": 1.0, "b": 1.0, "nu_gain": 40.0, "avoid": avoid, "nu_d_min": 0.01}
        model = ref.ReferenceModel(scenario(controller=ctl, obstacles=obstacles))
        y = random_state(model, 3)
        a, b = model.rhs(0.0, y), model.rhs_direct(0.0, y)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10 * np.abs(b).max())


def test_chain_order_is_stable_and_rest_lengths_nonnegative():
    shape = np.array([[1.0, 0.0], [0.0, 0.0], [1.0, 2.0], [-1.0, 1.0]])
    assert list(ref.chain_order(shape, 0)) == [3, 1, 0, 2]
    model = ref.ReferenceModel(scenario(shape.tolist()), [])
    np.testing.assert_array_equal(model.links[0][2], [1.0, 1.0, 0.0])
    assert all((lk[2] >= 0).all() for lk in model.links)


# ---------------------------------------------------------------- (2) equilibrium


@pytest.mark.parametrize("avoid", ["coleaders", "all", "none"])
def test_desired_shape_at_rest_at_goal_is_an_equilibrium(avoid):
    goal = [3.0, -2.0]
    obstacles = [{"center": [0.0, 0.0], "radius": 1.0}, {"center": [5.0, 1.0], "radius": 0.4}]
    ctl = {"alpha": 1.0, "b": 1.0, "nu_gain": 40.0, "avoid": avoid, "nu_d_min": 0.01}
    s = scenario(start={"center": goal}, goal={"center": goal}, controller=ctl, obstacles=obstacles)
    model = ref.ReferenceModel(s)
    np.testing.assert_allclose(model.q0, model.goals)
    np.testing.assert_allclose(model.rhs(0.0, model.initial_state()), 0.0, atol=1e-9)
    np.testing.assert_allclose(ref.controls(model, model.initial_state()), 0.0, atol=1e-9)


# ---------------------------------------------------------------- (3) hull co-leaders


def test_hull_of_square_with_edge_points_and_interior():
    pts = [[0, 0], [2, 0], [2, 2], [0, 2], [1, 0], [1, 1], [2, 1]]
    assert ref.hull_coleaders(pts) == [0, 1, 2, 3, 4, 6]


def test_hull_small_and_collinear_sets_are_all_coleaders():
    assert ref.hull_coleaders([[0, 0], [1, 1], [2, 2], [3, 3]]) == [0, 1, 2, 3]
    assert ref.hull_coleaders([[0, 0], [1, 0], [0.5, 0.1]]) == [0, 1, 2]
    assert ref.hull_coleaders([[0, 0], [1, 0]]) == [0, 1]


def test_hull_of_the_pentagon_leaves_out_its_inner_point():
    # [1, 0.6] lies strictly inside the hull of the other four points
    assert ref.hull_coleaders(PENTAGON) == [0, 2, 3, 4]


# ---------------------------------------------------------------- (4) convergence


@pytest.mark.parametrize("coleaders", [None, [0, 1, 2, 3, 4]], ids=["hull", "all5"])
def test_pentagon_converges_to_its_goals(coleaders):
    t, pos, vel, model = ref.reference_trajectory(scenario(), coleaders, dt=0.5)
    assert t[-1] == pytest.approx(20.0)
    assert pos.shape == (len(t), 5, 2)
    np.testing.assert_allclose(pos[0], model.q0)
    err = np.linalg.norm(pos[-1] - model.goals, axis=1)
    assert err.max() < 1e-3, err
    assert np.abs(vel[-1]).max() < 1e-3


# ---------------------------------------------------------------- the rest of the API


def test_analytic_jacobian_matches_finite_differences():
    obstacles = [{"center": [-6.0, -4.2], "radius": 1.0}, {"center": [-2.5, -2.2], "radius": 0.7}]
    for avoid in ("coleaders", "all"):
        ctl = {"alpha": 1.2, "b": 0.8, "nu_gain": 40.0, "avoid": avoid, "nu_d_min": 0.01}
        f = dict(scenario()["formation"], mass=[1.0, 2.0, 0.5, 1.5, 1.0])
        model = ref.ReferenceModel(scenario(formation=f, controller=ctl, obstacles=obstacles))
        y = random_state(model, 7)
        jac = model.jac(0.0, y)
        h = 1e-6
        fd = np.empty_like(jac)
        for k in range(len(y)):
            e = np.zeros(len(y))
            e[k] = h
            fd[:, k] = (model.rhs(0.0, y + e) - model.rhs(0.0, y - e)) / (2 * h)
        np.testing.assert_allclose(jac, fd, rtol=0, atol=1e-8 * np.abs(jac).max())
        # the regulate blocks are not trivially zero here
        assert np.abs(jac - model.A).max() > 1.0


def test_side_convention():
    # goal at the origin (one agent pair, shape centred), obstacle on the +x axis
    def side(start):
        s = scenario(
            [[-0.5, 0.0], [0.5, 0.0]],
            start={"positions": [[start[0] - 0.5, start[1]], [start[0] + 0.5, start[1]]]},
            obstacles=[{"center": [5.0, 0.0], "radius": 1.0}],
        )
        return ref.ReferenceModel(s).sides[:, 0]

    np.testing.assert_array_equal(side([10.0, -1.0]), [-1.0, -1.0])
    np.testing.assert_array_equal(side([10.0, 1.0]), [1.0, 1.0])
    np.testing.assert_array_equal(side([10.0, 0.0]), [1.0, 1.0])  # on the line: +1


def test_nu_is_floored_at_d_min():
    s = scenario(
        [[-0.5, 0.0], [0.5, 0.0]],
        start={"positions": [[1.0, 0.0], [3.0, 0.0]]},
        obstacles=[{"center": [0.0, 0.0], "radius": 1.0}],
    )
    model = ref.ReferenceModel(s)
    nu = model.nu(model.q0)
    assert nu[0] == pytest.approx(model.sides[0, 0] * 1.0 / 0.01)
    assert nu[1] == pytest.approx(model.sides[1, 0] * 1.0 / 2.0)


def test_sample_times():
    t = ref.sample_times(20.0, 0.05)
    assert len(t) == 401 and t[-1] == pytest.approx(20.0)
    assert len(ref.sample_times(1.0, 0.3)) == 4


def test_duplicate_desired_points_are_an_error():
    with pytest.raises(ValueError, match="share a desired point"):
        ref.ReferenceModel(scenario([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]]))
