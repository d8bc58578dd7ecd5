"""Co-leaders (the agents on the boundary of the shape's convex hull) do not depend on where
the shape is or on its scale: presets shifted, scaled and as large as coordinates go keep
their co-leaders, and shapes whose hull is known exactly (integer coordinates, checked in
integer arithmetic) get exactly that hull's boundary."""

from __future__ import annotations

from bisect import bisect_left, bisect_right
from fractions import Fraction

import numpy as np
import pytest

from fvsa_env import Scenario


def exact_boundary(pts) -> list[int]:
    """Indices of the points on the boundary of the convex hull of ``pts`` (vertices and
    points on edges), in exact arithmetic: every float is an integer over a common power of
    two. With n ≤ 3 or all points collinear, every point."""
    fr = [(Fraction(float(x)), Fraction(float(y))) for x, y in pts]
    den = max(max(a.denominator, b.denominator) for a, b in fr)
    p = [(int(a * den), int(b * den)) for a, b in fr]
    n = len(p)
    if n <= 3:
        return list(range(n))

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    order = sorted(range(n), key=lambda i: p[i])

    def chain(seq):
        c: list[int] = []
        for i in seq:
            while len(c) >= 2 and cross(p[c[-2]], p[c[-1]], p[i]) <= 0:
                c.pop()
            c.append(i)
        return c

    lower, upper = chain(order), chain(reversed(order))
    if len(lower) + len(upper) < 5:
        return list(range(n))
    on = set()
    for c, sign in ((lower, 1), (upper, -1)):
        xs = [sign * p[i][0] for i in c]  # nondecreasing along the chain
        for i in range(n):
            x = sign * p[i][0]
            for j in range(max(bisect_left(xs, x) - 1, 0), min(bisect_right(xs, x), len(c) - 1)):
                a, b = p[c[j]], p[c[j + 1]]
                if (
                    cross(a, b, p[i]) == 0
                    and min(a[0], b[0]) <= p[i][0] <= max(a[0], b[0])
                    and min(a[1], b[1]) <= p[i][1] <= max(a[1], b[1])
                ):
                    on.add(i)
                    break
    return sorted(on)


def coleaders(shape) -> list[int]:
    # scaled down, the agents are within the contact distance of each other: that check is
    # off here (co-leaders are a property of the shape alone)
    s = Scenario.from_dict(
        {
            "formation": {"shape": np.asarray(shape, float).tolist()},
            "sim": {"contact_distance": 0.0},
        }
    )
    return [int(i) for i in s.coleaders]


def preset_shape(preset: str, n: int | None) -> np.ndarray:
    formation = {"preset": preset} if n is None else {"preset": preset, "n": n}
    return Scenario.random(3, formation=formation).shape


def test_exact_boundary_reference():
    square = [(0, 0), (2, 0), (2, 2), (0, 2), (1, 0), (1, 1), (2, 1)]
    assert exact_boundary(square) == [0, 1, 2, 3, 4, 6]
    assert exact_boundary([(0, 0), (1, 1), (2, 2), (3, 3)]) == [0, 1, 2, 3]


def test_ring_coleaders_are_every_agent_on_the_circle():
    shape = preset_shape("ring", 30000)
    on_circle = int(np.sum(np.isclose(np.hypot(*shape.T), np.hypot(*shape[0]))))
    assert on_circle == 20000
    got = coleaders(shape)
    assert got == list(range(on_circle))
    assert got == exact_boundary(shape)
    # at the agent limit two thirds of the agents are on the circle, every one a co-leader
    big = preset_shape("ring", 100_000)
    assert coleaders(big) == list(range(66_667))


def test_shifted_grid_does_not_mark_its_centre():
    grid = np.array([(x, y) for y in range(3) for x in range(3)], float)
    for shift in (0.0, 1e5, -7.3e5, 999_997.0):
        assert coleaders(grid + shift) == [0, 1, 2, 3, 5, 6, 7, 8], shift


def test_grid_with_one_far_agent_keeps_its_interior_out():
    grid = [(x, y) for y in range(30) for x in range(30)]
    for far in ((1e5, 3.0), (-4e5, 9e5), (1e6, 1e6)):
        shape = np.array([*grid, far], float)
        got = coleaders(shape)
        assert got == exact_boundary(shape), far
        interior = {30 * y + x for y in range(1, 29) for x in range(1, 29)}
        assert not interior & set(got), far


PRESETS = [
    ("pentagon", None),
    ("wedge", 9),
    ("line", 6),
    ("grid", 16),
    ("grid", 30),
    ("ring", 12),
    ("ring", 400),
    ("random", 40),
]
# (scale, shift): moved, scaled down and up, and out to the coordinates' limit (1e6 m)
TRANSFORMS = [
    (1.0, (1e5, 0.0)),
    (1.0, (-3.3e5, 7.7e5)),
    (1e-3, (0.0, 0.0)),
    (1e-3, (1e3, -2e3)),
    (37.0, (0.0, 0.0)),
    (1e3, (0.0, 0.0)),
]


@pytest.mark.parametrize(("preset", "n"), PRESETS)
def test_presets_keep_their_coleaders_when_moved_and_scaled(preset, n):
    shape = preset_shape(preset, n)
    want = coleaders(shape)
    if preset != "wedge":  # the wedge's rays are collinear only up to rounding
        assert want == exact_boundary(shape)
    huge = 0.9e6 / np.abs(shape).max()
    for scale, shift in [*TRANSFORMS, (huge, (0.0, 0.0))]:
        moved = shape * scale + np.asarray(shift)
        if np.abs(moved).max() > 1e6:
            moved = shape * scale
        assert coleaders(moved) == want, (scale, shift)


@pytest.mark.parametrize("seed", range(6))
def test_integer_shapes_get_their_exact_hull_at_any_place_and_scale(seed):
    # points on a small lattice: many on the hull's edges, many just inside them
    rng = np.random.default_rng(seed)
    side = int(rng.integers(3, 12))
    pts = {tuple(int(v) for v in rng.integers(0, side + 1, 2)) for _ in range(60)}
    pts |= {(0, 0), (side, side)}
    shape = np.array(sorted(pts), float)
    want = exact_boundary(shape)
    # powers of two and integer shifts keep the coordinates exact; the others round them
    for scale, shift in [(1.0, 0.0), (2.0**-10, 0.0), (2.0**12, 12345.0), (0.1, 1e5), (3e4, -5e5)]:
        assert coleaders(shape * scale + shift) == want, (scale, shift)
