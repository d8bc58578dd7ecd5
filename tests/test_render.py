"""Tests for fvsa_env/render.py: the rgb_array rasterizer and the human window."""

from __future__ import annotations

import numpy as np
import pytest

from fvsa_env import render as rd
from tests.helpers.common import run_python

BG = np.array(rd.COLORS["background"], dtype=np.uint8)
VIEW = (-5.0, 5.0, -5.0, 5.0)
SIZE = 480  # px, the image side the pixel-exact tests below use
PX_PER_UNIT = SIZE / (VIEW[1] - VIEW[0])


def _pixel(r, img, xy, view=VIEW):
    u, v = r.world_to_pixel(np.asarray(xy, dtype=float), view)
    return img[int(np.floor(v)), int(np.floor(u))]


def _scene(n=12, seed=0):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-3, 3, size=(n, 2))
    goals = pos + 0.5
    obstacles = [(0.0, 4.0, 0.6), (-4.0, -4.0, 0.5)]
    x_order = np.argsort(pos[:, 0])
    y_order = np.argsort(pos[:, 1])
    trails = pos[None] + np.linspace(-0.5, 0.0, 6)[:, None, None]
    return pos, goals, obstacles, [0, 3], x_order, y_order, trails


def test_dtype_shape_and_fresh_array():
    r = rd.Renderer(width=320, height=200)
    img = r.draw(*_scene())
    assert img.dtype == np.uint8 and img.shape == (200, 320, 3)
    img2 = r.draw(*_scene())
    assert img2 is not img and not np.shares_memory(img, img2)
    img[:] = 0  # mutating a frame must not corrupt the cached background
    assert np.array_equal(r.draw(*_scene()), img2)


def test_agent_colours_at_projected_positions():
    r = rd.Renderer()
    pos = np.array([[1.0, 2.0], [-2.0, -1.5], [3.0, -3.0]])
    img = r.draw(pos, coleaders=[0, 2], view=VIEW)
    co = np.array(rd.COLORS["coleader"])
    ag = np.array(rd.COLORS["agent"])
    assert np.array_equal(_pixel(r, img, pos[0]), co)
    assert np.array_equal(_pixel(r, img, pos[2]), co)
    assert np.array_equal(_pixel(r, img, pos[1]), ag)
    # boolean mask form
    img_m = r.draw(pos, coleaders=np.array([True, False, True]), view=VIEW)
    assert np.array_equal(img, img_m)


def test_y_axis_up_and_x_right():
    r = rd.Renderer(SIZE, SIZE)
    uv = r.world_to_pixel(np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]]), VIEW)
    assert uv[1, 1] < uv[0, 1]  # larger y -> smaller row
    assert uv[2, 0] > uv[0, 0]  # larger x -> larger column
    # the view's corners map to the image's corners
    corners = r.world_to_pixel(np.array([[-5.0, -5.0], [5.0, 5.0]]), VIEW)
    assert np.allclose(corners, [[0, SIZE], [SIZE, 0]])


def test_obstacle_centre_grey_with_dark_outline():
    r = rd.Renderer()
    img = r.draw(np.zeros((0, 2)), obstacles=[(1.0, -1.0, 1.5)], view=VIEW)
    assert np.array_equal(_pixel(r, img, (1.0, -1.0)), rd.COLORS["obstacle"])
    # just inside the rim is the outline colour
    edge = _pixel(r, img, (1.0 + 1.5 - 0.01, -1.0))
    assert np.array_equal(edge, rd.COLORS["obstacle_edge"])
    # outside is background
    assert np.array_equal(_pixel(r, img, (1.0 + 1.8, -1.0)), BG)
    # scenario-style dict obstacles give the same picture
    img_d = r.draw(np.zeros((0, 2)), obstacles=[{"center": [1.0, -1.0], "radius": 1.5}], view=VIEW)
    assert np.array_equal(img, img_d)


def test_goal_is_hollow_square():
    r = rd.Renderer(grid=False)
    img = r.draw(np.zeros((0, 2)), goals=[[0.0, 0.0]], view=VIEW)
    assert np.array_equal(_pixel(r, img, (0.0, 0.0)), BG)
    goal = np.array(rd.COLORS["goal"])
    assert (img == goal).all(axis=2).sum() > 8


def test_chains_coloured_between_consecutive_agents():
    r = rd.Renderer(grid=False)
    pos = np.array([[-3.0, 0.0], [3.0, 0.0], [3.0, 3.0]])
    img = r.draw(pos, x_order=[0, 1], y_order=[1, 2], view=VIEW)
    assert np.array_equal(_pixel(r, img, (0.0, 0.0)), rd.COLORS["x_chain"])
    assert np.array_equal(_pixel(r, img, (3.0, 1.5)), rd.COLORS["y_chain"])
    # nothing between agents that are not consecutive in a chain
    assert np.array_equal(_pixel(r, img, (0.0, 1.5)), BG)


def test_diagonal_line_has_no_gaps():
    img = np.zeros((100, 100, 3), dtype=np.uint8)
    rd.draw_segments(img, np.array([[5.3, 7.1]]), np.array([[93.7, 61.2]]), 1.0, (255, 0, 0))
    cols = np.flatnonzero((img[..., 0] == 255).any(axis=0))
    assert cols.min() <= 6 and cols.max() >= 92
    assert np.all(np.diff(cols) == 1)


def test_trails_are_faint():
    r = rd.Renderer(grid=False)
    pos = np.array([[2.0, 0.0]])
    trails = np.array([[[-2.0, 0.0]], [[0.0, 0.0]], [[2.0, 0.0]]])
    img = r.draw(pos, trails=trails, view=VIEW)
    px = _pixel(r, img, (-1.0, 0.0)).astype(int)
    assert not np.array_equal(px, BG)
    trail = np.array(rd.COLORS["trail"])
    assert np.all(px >= np.minimum(trail, BG)) and np.all(px <= np.maximum(trail, BG))
    assert not np.array_equal(px, trail)  # blended, not opaque
    # a list of (n, 2) arrays is accepted
    assert np.array_equal(img, r.draw(pos, trails=list(trails), view=VIEW))


def test_outside_view_nonfinite_and_huge_do_not_crash():
    r = rd.Renderer(width=64, height=48)
    far = np.array([[100.0, 100.0], [-1e30, 5.0], [np.nan, 0.0], [np.inf, -np.inf], [1e12, -1e12]])
    img = r.draw(
        far,
        goals=far,
        obstacles=[(50.0, 50.0, 1.0), (1e20, 0.0, 1.0), (np.nan, 0.0, 1.0)],
        coleaders=[0, 1],
        x_order=[0, 1, 2, 3, 4],
        y_order=[4, 3, 2, 1, 0],
        trails=np.stack([far, far * 2.0]),
        view=VIEW,
    )
    assert img.shape == (48, 64, 3)
    # segment from a NaN agent is skipped; the -1e30 -> (100, 100) chain link crosses
    # the view, and may be drawn, but nothing else is
    r2 = rd.Renderer(width=64, height=48, grid=False)
    only_far = r2.draw(far[[0, 4]], goals=far[[0, 4]], obstacles=[(50.0, 50.0, 1.0)], view=VIEW)
    assert (only_far == BG).all()
    # a huge obstacle containing the whole view fills it
    full = r2.draw(np.zeros((0, 2)), obstacles=[(0.0, 0.0, 1e9)], view=VIEW)
    assert (full == np.array(rd.COLORS["obstacle"], dtype=np.uint8)).all()


def test_partially_visible_shapes_do_not_wrap_around():
    # An agent straddling the right edge must not leak onto the left edge (flat-index
    # wrap), nor one straddling the bottom edge onto the top.
    r = rd.Renderer(width=100, height=100, grid=False, agent_radius_px=6)
    view = (0.0, 10.0, 0.0, 10.0)
    img = r.draw(np.array([[10.0, 5.0], [5.0, 0.0]]), view=view)
    assert (img[:, :8] == BG).all()
    assert (img[:8, :] == BG).all()
    assert not (img[:, -6:] == BG).all()
    assert not (img[-6:, :] == BG).all()
    seg = np.zeros((20, 20, 3), dtype=np.uint8)
    rd.draw_segments(seg, np.array([[19.5, 2.0]]), np.array([[40.0, 2.0]]), 3.0, (9, 9, 9))
    assert (seg[:, :10] == 0).all() and (seg[:, 18:] == 9).any()


def test_deterministic():
    a = rd.Renderer().draw(*_scene(seed=4))
    b = rd.Renderer().draw(*_scene(seed=4))
    assert np.array_equal(a, b)


def test_fit_view_contains_everything_and_is_square():
    pos, goals, obstacles, *_, trails = _scene()
    xmin, xmax, ymin, ymax = rd.fit_view(pos, goals, obstacles, trails)
    assert xmax - xmin == pytest.approx(ymax - ymin)
    pts = np.concatenate([pos, goals, trails.reshape(-1, 2)])
    assert np.all((pts[:, 0] > xmin) & (pts[:, 0] < xmax))
    assert np.all((pts[:, 1] > ymin) & (pts[:, 1] < ymax))
    for cx, cy, rad in obstacles:
        assert xmin < cx - rad and cx + rad < xmax and ymin < cy - rad and cy + rad < ymax
    # one agent: min_size keeps a sensible zoom; nothing at all: centred on origin
    v1 = rd.fit_view(np.array([[3.0, 4.0]]))
    assert v1[1] - v1[0] >= 1.0 and v1[0] < 3.0 < v1[1]
    v0 = rd.fit_view()
    assert v0[0] < 0 < v0[1] and v0[2] < 0 < v0[3]
    # renderer method matches the image aspect ratio
    w = rd.Renderer(width=400, height=200).fit_view(pos)
    assert (w[1] - w[0]) / (w[3] - w[2]) == pytest.approx(2.0)


def test_default_view_shows_all_agents():
    r = rd.Renderer()
    pos = np.array([[100.0, 100.0], [130.0, 90.0]])
    img = r.draw(pos, coleaders=[0, 1])
    co = np.array(rd.COLORS["coleader"])
    view = r.fit_view(pos)
    for p in pos:
        assert np.array_equal(_pixel(r, img, p, view), co)


def test_agent_radius_in_world_units():
    r = rd.Renderer(SIZE, SIZE, grid=False, agent_radius=0.5)
    img = r.draw(np.array([[0.0, 0.0]]), view=VIEW)
    painted = (img != BG).any(axis=2).sum()
    expected = np.pi * (0.5 * PX_PER_UNIT) ** 2
    assert painted == pytest.approx(expected, rel=0.05)


def test_bad_inputs_raise():
    r = rd.Renderer()
    pos = np.zeros((3, 2))
    with pytest.raises(ValueError):
        r.draw(pos, x_order=[0, 5], view=VIEW)
    with pytest.raises(ValueError):
        r.draw(pos, view=(1.0, 1.0, 0.0, 1.0))
    with pytest.raises(ValueError):
        r.draw(pos, trails=np.zeros((2, 3, 3)), view=VIEW)
    with pytest.raises(KeyError):
        rd.Renderer(colors={"nope": (0, 0, 0)})


# A fresh interpreter for these two: this one has imported matplotlib already (other tests),
# and chosen its backend.
def test_import_does_not_import_matplotlib():
    res = run_python(
        """
        import sys
        from fvsa_env import render as m
        m.Renderer().draw([[0.0, 0.0]])
        m.HumanWindow()
        assert "matplotlib" not in sys.modules, "matplotlib imported eagerly"
        print("ok")
        """
    )
    assert res.returncode == 0, res.stderr
    assert "ok" in res.stdout


def test_human_window_smoke_headless():
    pytest.importorskip("matplotlib")
    res = run_python(
        """
        import warnings
        warnings.simplefilter("ignore")
        from fvsa_env import render as m
        r = m.Renderer(64, 48)
        with m.HumanWindow(fps=1000) as w:
            w.show(r.draw([[0.0, 0.0]]))
            w.show(r.draw([[0.5, 0.0]]))
            w.show(m.Renderer(32, 32).draw([[0.0, 0.0]]))  # size change
            assert w.is_open
        print("ok")
        """,
        env={"MPLBACKEND": "Agg"},
    )
    assert res.returncode == 0, res.stderr
    assert "ok" in res.stdout


def test_huge_obstacle_rim_is_precise():
    # radius 1e5 world units = 4.8e6 px; its rim passes through x = 0, the middle column;
    # the outline is 2 px wide at this size (1 px per 240 px of the image's side)
    r = rd.Renderer(SIZE, SIZE, grid=False)
    img = r.draw(np.zeros((0, 2)), obstacles=[(-1e5, 0.0, 1e5)], view=VIEW)
    mid = SIZE // 2
    row = img[mid]
    edge = np.flatnonzero((row == rd.COLORS["obstacle_edge"]).all(axis=1))
    assert edge.tolist() == [mid - 2, mid - 1]
    assert (row[: mid - 2] == rd.COLORS["obstacle"]).all() and (row[mid:] == BG).all()


def test_text_mask_and_nice_lengths():
    m = rd.text_mask("t = 1.5 s")
    assert m.shape == (7, 9 * 6 - 1) and m.any()
    assert rd.text_mask("ab", 2).shape == (14, 22)
    assert not rd.text_mask(" ").any()
    for span, want in [(10.0, 2.0), (48.0, 10.0), (3.0, 0.5), (0.7, 0.1), (1e4, 2000.0)]:
        assert rd.nice_length(span) == pytest.approx(want), span
        assert rd.nice_length(span) <= span / 2


def test_annotations_are_opt_in_and_drawn_in_their_corners():
    r = rd.Renderer(SIZE, SIZE)
    pos, goals, obstacles, co, xo, yo, trails = _scene()
    plain = r.draw(pos, goals, obstacles, co, xo, yo, trails, view=VIEW)
    rich = r.draw(
        pos, goals, obstacles, co, xo, yo, trails, view=VIEW, time=12.3, legend=True, scale_bar=True
    )
    changed = np.any(plain != rich, axis=2)
    h = w = SIZE
    # the legend top right, the time top left, the scale bar bottom left; nothing else
    assert changed[:40, -60:].any() and changed[:20, :60].any() and changed[-30:, :80].any()
    assert not changed[h // 3 : 2 * h // 3, w // 3 : 2 * w // 3].any()
    # the scale bar: a black run of a round length (2 m at 48 px/m)
    rows = np.flatnonzero(np.all(rich[-30:, :, :] == 0, axis=2).sum(axis=1) > 50)
    assert len(rows)
    run = np.all(rich[-30 + rows[-1], :, :] == 0, axis=1)
    assert abs(run.sum() - 2.0 * PX_PER_UNIT) <= 2
    # the time changes the top left only
    later = r.draw(
        pos, goals, obstacles, co, xo, yo, trails, view=VIEW, time=13.4, legend=True, scale_bar=True
    )
    diff = np.any(later != rich, axis=2)
    assert diff.any() and not diff[20:].any()


def test_env_frames_carry_a_legend_the_time_and_a_scale_bar():
    from fvsa_env.envs.single import FVSAEnv
    from fvsa_env.envs.vector import FVSAVectorEnv

    env = FVSAEnv(render_mode="rgb_array", field="sparse")
    env.reset(seed=0)
    first = env.render()
    for _ in range(20):
        env.step(np.zeros(env.action_space.shape, np.float32))
    later = env.render()
    bare = rd.Renderer(480, 480)
    assert first.shape == (480, 480, 3)
    # the time stamp differs between the frames (t = 0.0 s and t = 1.0 s)
    assert np.any(first[:14, :60] != later[:14, :60])
    # a legend box: dark text pixels at the top right
    assert (first[:60, -110:].sum(axis=2) < 100).sum() > 40
    assert bare.width == 480
    v = FVSAVectorEnv(num_envs=2, render_mode="rgb_array", field="sparse")
    v.reset(seed=0)
    f0 = v.render()[0]
    v.step(np.zeros(v.action_space.shape, np.float32))
    f1 = v.render()[0]
    assert np.any(f0[:14, :60] != f1[:14, :60])
