"""Cost of an ``rgb_array`` frame: the package's NumPy rasterizer (``fvsa_env.render``) against a
minimal Pillow (``PIL.ImageDraw``) drawing of the same frame, measured in the same run.

    python benchmarks/render.py                 # ~1.5 min (Pillow on the 3e4 m wall: ~1 min)
    python benchmarks/render.py --walls --json out/bench/render.json   # no walls, ~15 s

Scenes: ``FVSA-v0`` episodes (pentagon on a medium field, grid on a dense field) run for
``--steps`` control steps with the analytic law, so every frame has its obstacles, goals,
both chains, co-leaders and a trail per agent; each scene is drawn at 400×400 and 800×800
with the view the env uses (start, goals and obstacles). Both renderers get the same inputs
and return a fresh ``(H, W, 3)`` uint8 array. Each cell is the best of ``--repeats`` rounds
of ``--frames`` frames, the two renderers alternating round by round (the same load on the
machine for both; the best round is the one least disturbed by other processes).
``differ`` is the share of pixels where the two frames differ (rasterization rules at shape
edges; same palette and draw order).

The last rows add to the pentagon scene an obstacle whose rim crosses the view (a wall
across the frame), of radius ``--walls`` (1e4 and 3e4 m; scenarios accept radii up to
1e6 m), one frame each: the NumPy renderer clips every shape to the image; Pillow's cost
depends on the disc's size in pixels.

The Pillow version is the least that draws the same picture well: it draws into an RGBA
numpy buffer it shares (Pillow keeps RGB as 4 bytes a pixel), with integer line widths
(chains 2 px, trails 1 px) and the trails blended once through a mask, as the NumPy
renderer does. It is not part of the package: it is the alternative the measurement is
about.
"""

from __future__ import annotations

import argparse
import importlib.metadata as md
import json
import time
from pathlib import Path

import numpy as np

from fvsa_env.envs.common import fit_scenario_view
from fvsa_env.envs.single import FVSAEnv
from fvsa_env.render import Renderer

SCENES = {"pentagon/medium": ("pentagon", "medium"), "grid/dense": ("grid", "dense")}
SIZES = (400, 800)


def scene(formation: str, field: str, steps: int, seed: int = 3) -> dict:
    """The inputs of one frame after ``steps`` zero-residual steps of an episode."""
    env = FVSAEnv(formation=formation, field=field)
    env.reset(seed=seed)
    trail = [env.positions.copy()]
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(np.zeros(env.action_space.shape, np.float32))
        trail.append(env.positions.copy())
        if term or trunc:
            break
    scn = env.scenario
    xo, yo = scn.chain_orders
    return {
        "scenario": scn,
        "positions": env.positions.copy(),
        "goals": np.asarray(scn.goals),
        "obstacles": np.asarray(scn.obstacles, dtype=float).reshape(-1, 3),
        "coleaders": list(scn.coleaders),
        "x_order": list(xo),
        "y_order": list(yo),
        "trails": np.asarray(trail),
    }


def numpy_frame(r: Renderer, s: dict, view) -> np.ndarray:
    return r.draw(
        s["positions"],
        s["goals"],
        s["obstacles"],
        s["coleaders"],
        x_order=s["x_order"],
        y_order=s["y_order"],
        trails=s["trails"],
        view=view,
    )


class PillowRenderer:
    """The same frame with ``PIL.ImageDraw``: grid, obstacles, trails, goals, chains, agents."""

    def __init__(self, r: Renderer) -> None:
        from PIL import Image, ImageDraw

        self.Image, self.ImageDraw = Image, ImageDraw
        self.r = r
        self._bg: dict = {}

    def draw(self, s: dict, view) -> np.ndarray:
        r, Image, ImageDraw = self.r, self.Image, self.ImageDraw
        c = r.colors
        sc, _, _ = r._transform(view)
        if view not in self._bg:  # the same background and grid, cached per view (RGBA)
            bg = r._background(view)
            self._bg[view] = np.dstack([bg, np.full(bg.shape[:2], 255, np.uint8)])
        # Pillow keeps RGB as 4 bytes a pixel: draw into an RGBA numpy buffer it shares
        frame = self._bg[view].copy()
        img = Image.frombuffer("RGBA", (r.width, r.height), frame, "raw", "RGBA", 0, 1)
        img.readonly = 0
        d = ImageDraw.Draw(img)
        edge = max(1, round(min(r.width, r.height) / 240.0))
        uv = r.world_to_pixel(s["obstacles"][:, :2], view)
        for (u, v), rad in zip(uv, np.abs(s["obstacles"][:, 2]) * sc, strict=True):
            d.ellipse((u - rad, v - rad, u + rad, v + rad), c["obstacle"], c["obstacle_edge"], edge)
        tp = r.world_to_pixel(s["trails"], view)  # (k, n, 2)
        mask = Image.new("L", img.size, 0)
        md_ = ImageDraw.Draw(mask)
        for a in range(tp.shape[1]):
            md_.line(tp[:, a].ravel().tolist(), fill=round(255 * r.trail_alpha), width=1)
        box = mask.getbbox()
        if box is not None:  # blend the trails' bounding box once
            img.paste(c["trail"], box, mask.crop(box))
        rad = max(1.5, r.agent_radius_px)
        half = rad * 1.2
        for u, v in r.world_to_pixel(s["goals"], view):
            d.rectangle((u - half, v - half, u + half, v + half), None, c["goal"], edge)
        pp = r.world_to_pixel(s["positions"], view)
        for order, key in ((s["x_order"], "x_chain"), (s["y_order"], "y_chain")):
            d.line(pp[order].ravel().tolist(), fill=c[key], width=round(r.chain_width))
        co = set(s["coleaders"])
        for i, (u, v) in enumerate(pp):
            color = c["coleader"] if i in co else c["agent"]
            d.ellipse((u - rad, v - rad, u + rad, v + rad), color)
        return frame[:, :, :3].copy()


def timed(fn, frames: int) -> tuple[float, np.ndarray]:
    """ms per frame of ``frames`` calls of ``fn``, and the last frame."""
    t0 = time.perf_counter()
    for _ in range(frames):
        out = fn()
    return (time.perf_counter() - t0) / frames * 1e3, out


def installed_mib(dist: str) -> float:
    """Size of a distribution's installed files (MiB)."""
    files = md.distribution(dist).files or []
    total = 0
    for f in files:
        p = Path(f.locate())
        if p.is_file():
            total += p.stat().st_size
    return total / 2**20


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=10, help="frames per round")
    ap.add_argument("--repeats", type=int, default=30, help="rounds per cell (the best)")
    ap.add_argument("--steps", type=int, default=200, help="episode steps before the frame")
    ap.add_argument(
        "--walls", type=float, nargs="*", default=[1e4, 3e4], help="the walls' radii (m)"
    )
    ap.add_argument("--json", type=Path, help="write the table as JSON here")
    args = ap.parse_args(argv)

    scenes = {name: scene(f, fd, args.steps) for name, (f, fd) in SCENES.items()}
    cells = [
        (name, s, size, None, args.frames, args.repeats)
        for name, s in scenes.items()
        for size in SIZES
    ]
    # the wall: a disc whose rim passes through the view's centre
    pentagon = scenes["pentagon/medium"]
    view = fit_scenario_view(Renderer(width=SIZES[0], height=SIZES[0]), pentagon["scenario"])
    cx, cy = (view[0] + view[1]) / 2, (view[2] + view[3]) / 2
    for rad in args.walls:
        wall = {**pentagon, "obstacles": np.vstack([pentagon["obstacles"], [[cx - rad, cy, rad]]])}
        cells.append((f"pentagon + {rad:g} m disc", wall, SIZES[0], view, 1, 1))

    rows = []
    for name, s, size, view, frames, repeats in cells:
        r = Renderer(width=size, height=size)
        view = view or fit_scenario_view(r, s["scenario"])
        pil = PillowRenderer(r)
        tn, tp = [], []
        for _ in range(repeats):
            t, a = timed(lambda r=r, s=s, v=view: numpy_frame(r, s, v), frames)
            tn.append(t)
            t, b = timed(lambda p=pil, s=s, v=view: p.draw(s, v), frames)
            tp.append(t)
        assert a.shape == b.shape == (size, size, 3) and a.dtype == b.dtype == np.uint8
        differ = float((a != b).any(axis=2).mean())
        rows.append(
            {
                "scene": name,
                "size": f"{size}x{size}",
                "agents": int(s["positions"].shape[0]),
                "obstacles": int(s["obstacles"].shape[0]),
                "trail_points": int(s["trails"].shape[0]),
                "numpy_ms": min(tn),
                "pillow_ms": min(tp),
                "numpy_over_pillow": min(tn) / min(tp),
                "differ": differ,
            }
        )

    print(f"{'scene':<24} {'size':>8} {'numpy ms':>9} {'Pillow ms':>10} {'ratio':>6} {'differ':>7}")
    for row in rows:
        print(
            f"{row['scene']:<24} {row['size']:>8} {row['numpy_ms']:>9.2f} {row['pillow_ms']:>10.2f}"
            f" {row['numpy_over_pillow']:>6.2g} {row['differ']:>7.2%}"
        )
    print("ratio = NumPy ms / Pillow ms per frame (same run); differ = share of pixels that differ")
    need = {
        "numpy": f"numpy {np.__version__} ({installed_mib('numpy'):.0f} MiB installed; "
        "the package's one required dependency)",
        "pillow": f"pillow {md.version('pillow')} ({installed_mib('pillow'):.0f} MiB installed; "
        "a dependency of matplotlib, not of the [gym] extra)",
    }
    for k, v in need.items():
        print(f"needs {k:<7} {v}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"rows": rows, "needs": need}, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
