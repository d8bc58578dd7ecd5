"""Rendering for fvsa-env: a NumPy-only rasterizer and a matplotlib display window.

:class:`Renderer` turns a formation state into an ``(H, W, 3)`` ``uint8`` RGB frame
(``render_mode="rgb_array"``); :class:`HumanWindow` shows such frames on screen
(``render_mode="human"``). Importing this module does not import matplotlib;
:class:`HumanWindow` imports it on first use.

World → pixel mapping
---------------------
A view ``(xmin, xmax, ymin, ymax)`` is mapped with a *uniform* scale
``s = min(W / (xmax − xmin), H / (ymax − ymin))`` and centred in the image, so
circles stay circles whatever the view's aspect ratio. The y axis points up.
Continuous pixel coordinates ``(u, v)`` have pixel ``(row, col) = (floor(v),
floor(u))`` covering ``[col, col+1) × [row, row+1)``; a pixel is painted when its
centre ``(col + ½, row + ½)`` lies inside a shape (no anti-aliasing).

Primitives are vectorised across *all* shapes of one kind: every shape's clipped
bounding box is enumerated in one flat ragged index array, then a per-pixel
inside test is evaluated at once. Long segments are split into short pieces so the
cost stays linear in the segment length. Nothing is ever written outside the
image; non-finite coordinates are skipped.

Draw order: background, grid, obstacles, trails, goals, X chain, Y chain,
interior agents, co-leaders.

Why NumPy and not Pillow
------------------------
Measured by ``python benchmarks/render.py`` (the same frames drawn by this module and by a
minimal ``PIL.ImageDraw`` equivalent, alternating in one run; ms per frame, best of 30
rounds, on 2 cores shared with other jobs):

====================== ======= ===== ====== ==============
scene                  size    NumPy Pillow NumPy / Pillow
====================== ======= ===== ====== ==============
pentagon/medium        400×400 3.5   1.8    1.9
pentagon/medium        800×800 3.8   5.1    0.75
grid/dense             400×400 2.9   1.5    1.9
grid/dense             800×800 4.5   5.3    0.84
obstacle of r = 1e4 m  400×400 7.1   19     0.38
obstacle of r = 3e4 m  400×400 6.2   73 900 0.00008
====================== ======= ===== ====== ==============

This module stays: Pillow is at most about twice as fast on small frames, slower on large
ones (it keeps 4 bytes a pixel, so the frame is converted and copied), and both are far
inside the 50 ms of a frame at ``render_fps`` 20. Pillow rasterizes a disc whole, so one
large obstacle (scenarios allow radii up to 1e6 m) costs it up to a minute a frame, where
this module clips every shape to the image (a Pillow renderer would need the same clipping
and the same handling of non-finite coordinates). And it needs nothing beyond NumPy, the
package's one required dependency, where Pillow (21 MiB) is not in the ``[gym]`` extra;
its integer line widths and edge rules would also change 0.6–1.5 % of a frame's pixels.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["COLORS", "Renderer", "HumanWindow", "draw_text", "fit_view", "nice_length", "text_mask"]

View = tuple[float, float, float, float]

#: Default palette (RGB). Copied into each :class:`Renderer` (``renderer.colors``).
COLORS: dict[str, tuple[int, int, int]] = {
    "background": (255, 255, 255),
    "grid": (236, 236, 236),
    "obstacle": (160, 160, 160),
    "obstacle_edge": (80, 80, 80),
    "goal": (230, 130, 0),
    "x_chain": (40, 100, 230),
    "y_chain": (30, 160, 60),
    "trail": (110, 130, 190),
    "coleader": (220, 30, 30),
    "agent": (20, 35, 110),
}

# Segments longer than this many pixels are split into pieces of at most this length.
_MAX_PIECE_PX = 8.0


# --------------------------------------------------------------------------- text

#: The characters of the built-in 5×7 pixel font (lower case: labels are drawn lower case).
_FONT_CHARS = "0123456789abcdefghijklmnopqrstuvwxyz .-=:+/()"
#: Each glyph's 35 pixels, row-major from the top left, as the bits of one int.
_FONT_BITS = (
    15623448110,
    4701950094,
    15603929375,
    33357366830,
    2359917634,
    33854359086,
    6728664622,
    33321787656,
    15621113390,
    15621129292,
    14728751,
    17748772414,
    15221294,
    1123599919,
    15269390,
    6753755400,
    521714734,
    17740645937,
    4307685518,
    2153843276,
    17736295058,
    13023449230,
    27973169,
    23905841,
    15255086,
    32045584,
    16301089,
    23904784,
    16267326,
    8888000806,
    18400877,
    18400580,
    18405034,
    18157905,
    18393240,
    32575775,
    0,
    396,
    1015808,
    32537600,
    415248768,
    139432064,
    1109533200,
    2290360450,
    8726317192,
)
_GLYPHS = {
    c: np.array([(b >> (34 - i)) & 1 for i in range(35)], dtype=bool).reshape(7, 5)
    for c, b in zip(_FONT_CHARS, _FONT_BITS, strict=True)
}


def text_mask(text: str, scale: int = 1) -> np.ndarray:
    """The pixels of ``text`` in the built-in 5×7 font, ``scale`` × ``scale`` pixels a font
    pixel: a ``(7 s, 6 s · len - s)`` boolean array (a character the font lacks, upper case
    aside, is drawn as a space)."""
    scale = max(1, int(scale))
    chars = [_GLYPHS.get(c, _GLYPHS[" "]) for c in text.lower()] or [_GLYPHS[" "]]
    gap = np.zeros((7, 1), dtype=bool)
    row = np.concatenate([part for g in chars for part in (g, gap)][:-1], axis=1)
    return np.kron(row, np.ones((scale, scale), dtype=bool))


def _blend_box(img: np.ndarray, r0: int, c0: int, r1: int, c1: int, color, alpha: float) -> None:
    """Blend a rectangle (clipped to the image) with ``color``."""
    h, w = img.shape[:2]
    r0, r1, c0, c1 = max(r0, 0), min(r1, h), max(c0, 0), min(c1, w)
    if r0 >= r1 or c0 >= c1:
        return
    sub = img[r0:r1, c0:c1].astype(np.float32)
    sub += alpha * (np.asarray(color, dtype=np.float32) - sub)
    img[r0:r1, c0:c1] = np.round(sub).astype(np.uint8)


def draw_text(img: np.ndarray, text: str, col: int, row: int, color, scale: int = 1) -> tuple:
    """Draw ``text`` with its top left corner at pixel ``(row, col)`` (clipped to the
    image); returns its ``(height, width)`` in pixels."""
    m = text_mask(text, scale)
    h, w = img.shape[:2]
    r0, c0 = max(row, 0), max(col, 0)
    r1, c1 = min(row + m.shape[0], h), min(col + m.shape[1], w)
    if r0 < r1 and c0 < c1:
        sub = m[r0 - row : r1 - row, c0 - col : c1 - col]
        img[r0:r1, c0:c1][sub] = np.asarray(color, dtype=np.uint8)
    return m.shape


def nice_length(span: float) -> float:
    """A round length (1, 2 or 5 × 10^k) near a fifth of ``span``, at most half of it."""
    target = max(span / 5.0, 1e-12)
    k = math.floor(math.log10(target))
    options = [m * 10.0**j for j in (k - 1, k, k + 1) for m in (1.0, 2.0, 5.0)]
    fits = [x for x in options if x <= span / 2.0] or [min(options)]
    return min(fits, key=lambda x: abs(math.log(x / target)))


def _format_length(x: float) -> str:
    """``2 m``, ``0.5 m``, ``20 m``: a scale bar's label."""
    return f"{x:g} m"


# --------------------------------------------------------------------------- views


def _obstacle_array(obstacles: Any) -> np.ndarray:
    """Obstacles as an ``(m, 3)`` float array of ``(cx, cy, r)``.

    Accepts an ``(m, 3)`` array, a sequence of ``(cx, cy, r)`` triples, or a
    sequence of mappings with ``"center"`` and ``"radius"`` (the scenario schema).
    """
    if obstacles is None:
        return np.zeros((0, 3))
    if isinstance(obstacles, np.ndarray):
        arr = np.asarray(obstacles, dtype=np.float64)
    else:
        rows = []
        for o in obstacles:
            if isinstance(o, dict):
                (cx, cy), r = o["center"], o["radius"]
                rows.append((cx, cy, r))
            else:
                rows.append(tuple(o))
        arr = np.asarray(rows, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 3))
    arr = arr.reshape(-1, 3)
    return arr


def _points(a: Any) -> np.ndarray:
    """Any array-like of 2-D points (``(..., 2)``, possibly ragged list) → ``(k, 2)``."""
    if a is None:
        return np.zeros((0, 2))
    if isinstance(a, np.ndarray):
        arr = a.astype(np.float64, copy=False)
    else:
        seq = list(a)
        if not seq:
            return np.zeros((0, 2))
        arr = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in seq])
    return arr.reshape(-1, 2)


def fit_view(
    positions: Any = None,
    goals: Any = None,
    obstacles: Any = None,
    trails: Any = None,
    margin: float = 0.08,
    aspect: float = 1.0,
    min_size: float = 1.0,
) -> View:
    """Smallest box of width/height ratio ``aspect`` (1 = square) containing all
    positions, goals, trail points and obstacle discs, enlarged by ``margin`` × its
    size on every side. Each side is at least ``min_size`` world units (so a single
    agent still gets a sensible zoom). Non-finite values are ignored; with nothing
    to fit the box is centred on the origin.

    Returns ``(xmin, xmax, ymin, ymax)``. Compute it once per episode (e.g. from the
    start, goals and obstacles) if the camera should not move.
    """
    pts = [_points(positions), _points(goals), _points(trails)]
    obs = _obstacle_array(obstacles)
    if obs.shape[0]:
        r = np.abs(obs[:, 2:3])
        pts.append(obs[:, :2] - r)
        pts.append(obs[:, :2] + r)
    allp = np.concatenate(pts)
    allp = allp[np.all(np.isfinite(allp), axis=1)]
    if allp.shape[0] == 0:
        cx = cy = 0.0
        w = h = 0.0
    else:
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        cx, cy = (lo + hi) / 2.0
        w, h = hi - lo
    aspect = float(aspect)
    if not aspect > 0:
        raise ValueError(f"aspect must be > 0, got {aspect}")
    bw = max(w, h * aspect, min_size, min_size * aspect)
    bw *= 1.0 + 2.0 * margin
    bh = bw / aspect
    return (float(cx - bw / 2), float(cx + bw / 2), float(cy - bh / 2), float(cy + bh / 2))


# ---------------------------------------------------------------------- primitives
#
# Every primitive works on a batch of shapes. Each shape has a pixel bounding box,
# clipped to the image. Boxes are bucketed by size (powers of two), and within a
# bucket all boxes are padded to the bucket's largest box and shifted, if needed, to
# lie fully inside the image (the shifted box still covers the shape's visible part),
# so a bucket is one dense (m, BH * BW) array computation with no per-pixel bounds checks.
# Primitives return flat pixel indices (row * W + col); a draw call paints them once.


def _box_groups(u_lo, u_hi, v_lo, v_hi, width: int, height: int):
    """Yield ``(sel, c0, r0, BW, BH)`` per bucket of visible boxes.

    ``sel`` indexes the input shapes; ``c0``/``r0`` are the (shifted) top-left pixel
    of each padded ``BH × BW`` box. A pixel ``(r, c)`` belongs to a box if its centre
    ``(c + ½, r + ½)`` may be inside ``[u_lo, u_hi] × [v_lo, v_hi]``.
    """
    # Clip in float first so huge coordinates never overflow the int cast.
    c0 = np.floor(np.clip(u_lo, 0, width)).astype(np.int64)
    c1 = np.ceil(np.clip(u_hi, 0, width)).astype(np.int64)
    r0 = np.floor(np.clip(v_lo, 0, height)).astype(np.int64)
    r1 = np.ceil(np.clip(v_hi, 0, height)).astype(np.int64)
    bw, bh = c1 - c0, r1 - r0
    vis = (bw > 0) & (bh > 0)
    if not vis.any():
        return
    # Bucket by (ceil log2 width, ceil log2 height): padding wastes < 4x per bucket.
    kw = np.ceil(np.log2(np.maximum(bw, 1))).astype(np.int64)
    kh = np.ceil(np.log2(np.maximum(bh, 1))).astype(np.int64)
    key = np.where(vis, kw * 64 + kh, -1)
    for k in np.unique(key[vis]):
        sel = np.flatnonzero(key == k)
        BW, BH = int(bw[sel].max()), int(bh[sel].max())
        yield sel, np.minimum(c0[sel], width - BW), np.minimum(r0[sel], height - BH), BW, BH


def _grid_offsets(c0, r0, cu, cv, BW: int, BH: int, dtype=np.float32):
    """Pixel-centre offsets from reference points ``(cu, cv)`` for every pixel of every
    padded box, as arrays ``du``, ``dv`` of shape ``(m, BH * BW)`` (box pixels
    flattened row-major, so inner loops are long and contiguous). float32 by default;
    callers pass float64 when offsets can be large (huge discs)."""
    jj = np.tile(np.arange(BW, dtype=dtype), BH)
    ii = np.repeat(np.arange(BH, dtype=dtype), BW)
    du = (c0 + 0.5 - cu).astype(dtype)[:, None] + jj
    dv = (r0 + 0.5 - cv).astype(dtype)[:, None] + ii
    return du, dv


def _flat(mask: np.ndarray, c0, r0, BW: int, BH: int, width: int) -> np.ndarray:
    """Flat image indices ``row * width + col`` of the True entries of an
    ``(m, BH * BW)`` box mask."""
    k, idx = np.nonzero(mask)
    offs = (np.repeat(np.arange(BH), BW) * width + np.tile(np.arange(BW), BH))[idx]
    return (r0 * width + c0)[k] + offs


def _concat(parts: list[np.ndarray]) -> np.ndarray:
    if not parts:
        return np.zeros(0, dtype=np.int64)
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def _paint(img: np.ndarray, flat: np.ndarray, color, alpha: float = 1.0) -> None:
    """Set (or alpha-blend) pixels given by flat indices. A pixel listed several
    times is blended once (all writes compute from the original value)."""
    if flat.size == 0:
        return
    view = img.reshape(-1, 3)
    if alpha >= 1.0:
        view[flat] = np.asarray(color, dtype=np.uint8)
    else:
        old = view[flat].astype(np.float32)
        col = np.asarray(color, dtype=np.float32)
        view[flat] = np.rint(old * (1.0 - alpha) + col * alpha).astype(np.uint8)


def _finite_rows(*arrays: np.ndarray) -> np.ndarray:
    ok = np.ones(arrays[0].shape[0], dtype=bool)
    for a in arrays:
        a2 = a.reshape(a.shape[0], int(np.prod(a.shape[1:], dtype=np.int64)))
        ok &= np.all(np.isfinite(a2), axis=1)
    return ok


def _disc_pixels(centers, radii, width: int, height: int, thickness: float | None = None):
    """Flat indices of pixels with centre at distance ≤ r (and > r − thickness if a
    thickness is given, i.e. a ring) from each centre."""
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    r = np.broadcast_to(np.asarray(radii, dtype=np.float64), (c.shape[0],))
    ok = _finite_rows(c, r[:, None]) & (r > 0)
    c, r = c[ok], r[ok]
    parts: list[np.ndarray] = []
    if c.shape[0] == 0:
        return _concat(parts)
    u, v = c[:, 0], c[:, 1]
    for sel, c0, r0, BW, BH in _box_groups(u - r, u + r, v - r, v + r, width, height):
        # float32 is exact enough for radii up to a few thousand pixels
        dt = np.float32 if r[sel].max() < 2048.0 else np.float64
        du, dv = _grid_offsets(c0, r0, u[sel], v[sel], BW, BH, dt)
        d2 = du * du + dv * dv
        rs = r[sel].astype(dt)[:, None]
        mask = d2 <= rs * rs
        if thickness is not None:
            rin = np.maximum(rs - dt(thickness), 0)
            mask &= d2 > rin * rin
        parts.append(_flat(mask, c0, r0, BW, BH, width))
    return _concat(parts)


def fill_discs(img: np.ndarray, centers: np.ndarray, radii, color, alpha: float = 1.0) -> None:
    """Fill discs with centres ``(m, 2)`` in pixel coordinates ``(u, v)`` and radii (px)."""
    h, w = img.shape[:2]
    _paint(img, _disc_pixels(centers, radii, w, h), color, alpha)


def draw_rings(img: np.ndarray, centers: np.ndarray, radii, thickness: float, color) -> None:
    """Circle outlines: pixels with ``r − thickness < dist ≤ r``."""
    h, w = img.shape[:2]
    _paint(img, _disc_pixels(centers, radii, w, h, thickness=thickness), color)


def draw_squares(img: np.ndarray, centers: np.ndarray, half: float, thickness: float, color):
    """Hollow axis-aligned squares: Chebyshev distance in ``(half − thickness, half]``."""
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    c = c[_finite_rows(c)]
    if c.shape[0] == 0 or half <= 0:
        return
    h, w = img.shape[:2]
    u, v = c[:, 0], c[:, 1]
    parts = []
    for sel, c0, r0, BW, BH in _box_groups(u - half, u + half, v - half, v + half, w, h):
        du, dv = _grid_offsets(c0, r0, u[sel], v[sel], BW, BH)
        cheb = np.maximum(np.abs(du), np.abs(dv))
        mask = (cheb <= half) & (cheb > half - thickness)
        parts.append(_flat(mask, c0, r0, BW, BH, w))
    _paint(img, _concat(parts), color)


def _clip_segments(a, b, xmin, xmax, ymin, ymax):
    """Liang–Barsky clip of segments to a box; drops segments fully outside."""
    d = b - a
    t0 = np.zeros(a.shape[0])
    t1 = np.ones(a.shape[0])
    keep = np.ones(a.shape[0], dtype=bool)
    for p, q in (
        (-d[:, 0], a[:, 0] - xmin),
        (d[:, 0], xmax - a[:, 0]),
        (-d[:, 1], a[:, 1] - ymin),
        (d[:, 1], ymax - a[:, 1]),
    ):
        par = p == 0
        keep &= ~(par & (q < 0))
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(par, 0.0, q / np.where(par, 1.0, p))
        t0 = np.where(~par & (p < 0), np.maximum(t0, r), t0)
        t1 = np.where(~par & (p > 0), np.minimum(t1, r), t1)
    keep &= t0 <= t1
    return (a + t0[:, None] * d)[keep], (a + t1[:, None] * d)[keep]


def _segment_pixels(p0, p1, width: float, img_w: int, img_h: int) -> np.ndarray:
    a = np.asarray(p0, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(p1, dtype=np.float64).reshape(-1, 2)
    ok = _finite_rows(a, b)
    a, b = a[ok], b[ok]
    if a.shape[0] == 0:
        return _concat([])
    hw = max(0.5 * float(width), 0.5)
    # Clip to a box slightly larger than the image (drops invisible segments and
    # bounds the work for absurdly long ones), then split long segments so every
    # piece has a small bounding box: cost ~ length, not length².
    pad = hw + 1.0
    ends = np.concatenate((a, b))
    if ends.min() < -pad or ends[:, 0].max() > img_w + pad or ends[:, 1].max() > img_h + pad:
        a, b = _clip_segments(a, b, -pad, img_w + pad, -pad, img_h + pad)
        if a.shape[0] == 0:
            return _concat([])
    length = np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])
    pieces = np.maximum(np.ceil(length / _MAX_PIECE_PX).astype(np.int64), 1)
    if np.any(pieces > 1):
        seg = np.repeat(np.arange(a.shape[0]), pieces)
        k = np.arange(seg.size) - np.repeat(np.cumsum(pieces) - pieces, pieces)
        d = b[seg] - a[seg]
        t0 = (k / pieces[seg])[:, None]
        t1 = ((k + 1) / pieces[seg])[:, None]
        a, b = a[seg] + t0 * d, a[seg] + t1 * d
    lo = np.minimum(a, b) - hw
    hi = np.maximum(a, b) + hw
    d = (b - a).astype(np.float32)
    dd = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
    inv = np.where(dd > 0, 1.0 / np.where(dd > 0, dd, 1.0), 0.0).astype(np.float32)
    hw2 = np.float32(hw * hw)
    parts = []
    for sel, c0, r0, BW, BH in _box_groups(lo[:, 0], hi[:, 0], lo[:, 1], hi[:, 1], img_w, img_h):
        qx, qy = _grid_offsets(c0, r0, a[sel, 0], a[sel, 1], BW, BH)
        dx = d[sel, 0][:, None]
        dy = d[sel, 1][:, None]
        t = qx * dx + qy * dy  # projection onto the segment, then clamp to [0, 1]
        t *= inv[sel][:, None]
        np.clip(t, 0.0, 1.0, out=t)
        ex = qx - t * dx
        ey = qy - t * dy
        ex *= ex
        ey *= ey
        ex += ey
        parts.append(_flat(ex <= hw2, c0, r0, BW, BH, img_w))
    return _concat(parts)


def draw_segments(
    img: np.ndarray, p0: np.ndarray, p1: np.ndarray, width: float, color, alpha: float = 1.0
) -> None:
    """Thick line segments ``p0[i] → p1[i]`` (pixel coordinates ``(u, v)``).

    A pixel is painted if its centre is within ``max(width / 2, 0.5)`` px of the
    segment (distance to the segment, not the infinite line, so ends are rounded;
    a width-1 line is gap-free). Segments with a non-finite end are skipped.
    """
    h, w = img.shape[:2]
    _paint(img, _segment_pixels(p0, p1, width, w, h), color, alpha)


# ------------------------------------------------------------------------ renderer


def _index_array(idx: Any, n: int, name: str) -> np.ndarray:
    """Indices (or a length-n boolean mask) → int array, validated against n."""
    if idx is None:
        return np.zeros(0, dtype=np.int64)
    arr = np.asarray(idx)
    if arr.dtype == bool:
        if arr.shape != (n,):
            raise ValueError(f"{name} mask must have shape ({n},), got {arr.shape}")
        return np.flatnonzero(arr)
    arr = arr.astype(np.int64).ravel()
    if arr.size and (arr.min() < -n or arr.max() >= n):
        raise ValueError(f"{name} has an index outside [0, {n})")
    return arr % n if n else arr


class Renderer:
    """RGB rasterizer for formation states.

    Parameters
    ----------
    width, height:
        Image size in pixels; frames have shape ``(height, width, 3)``.
    agent_radius:
        Agent disc radius in *world* units (e.g. the robot radius). ``None`` uses a
        fixed pixel radius ``agent_radius_px``.
    agent_radius_px:
        Pixel radius used when ``agent_radius`` is None (default ``max(2, min(W, H)/110)``).
        Discs are never drawn smaller than 1.5 px.
    grid:
        Draw light grid lines at a "nice" world spacing (1, 2 or 5 × 10^k).
    chain_width, trail_width:
        Line widths in pixels.
    trail_alpha:
        Opacity of trail lines (they are blended over what is below).
    max_trail_points:
        Longer trails are sub-sampled uniformly (always keeping the newest point).
    margin:
        Margin passed to :func:`fit_view` when ``view`` is not given.
    colors:
        Overrides for entries of :data:`COLORS`.
    """

    def __init__(
        self,
        width: int = 480,
        height: int = 480,
        *,
        agent_radius: float | None = None,
        agent_radius_px: float | None = None,
        grid: bool = True,
        chain_width: float = 1.5,
        trail_width: float = 1.0,
        trail_alpha: float = 0.35,
        max_trail_points: int = 256,
        margin: float = 0.08,
        colors: dict[str, Sequence[int]] | None = None,
    ) -> None:
        if int(width) < 1 or int(height) < 1:
            raise ValueError(f"image size must be positive, got {width}x{height}")
        self.width = int(width)
        self.height = int(height)
        self.agent_radius = agent_radius
        self.agent_radius_px = (
            float(agent_radius_px)
            if agent_radius_px is not None
            else max(2.0, min(self.width, self.height) / 110.0)
        )
        self.grid = bool(grid)
        self.chain_width = float(chain_width)
        self.trail_width = float(trail_width)
        self.trail_alpha = float(trail_alpha)
        self.max_trail_points = int(max_trail_points)
        self.margin = float(margin)
        self._bg: np.ndarray | None = None
        self._bg_key: tuple | None = None
        self.colors: dict[str, tuple[int, int, int]] = dict(COLORS)
        if colors:
            for k, v in colors.items():
                if k not in self.colors:
                    raise KeyError(f"unknown colour {k!r}; known: {sorted(self.colors)}")
                self.colors[k] = tuple(int(c) for c in v)  # type: ignore[assignment]

    # -- geometry -----------------------------------------------------------------

    def fit_view(self, positions=None, goals=None, obstacles=None, trails=None) -> View:
        """:func:`fit_view` with this renderer's aspect ratio and margin."""
        return fit_view(
            positions, goals, obstacles, trails, margin=self.margin, aspect=self.width / self.height
        )

    def _transform(self, view: View) -> tuple[float, float, float]:
        xmin, xmax, ymin, ymax = (float(t) for t in view)
        vw, vh = xmax - xmin, ymax - ymin
        if not (np.isfinite([xmin, xmax, ymin, ymax]).all() and vw > 0 and vh > 0):
            raise ValueError(f"view must be finite with xmax > xmin and ymax > ymin, got {view}")
        s = min(self.width / vw, self.height / vh)
        ox = (self.width - vw * s) / 2.0 - xmin * s
        oy = (self.height - vh * s) / 2.0 - ymin * s
        return s, ox, oy

    def world_to_pixel(self, points: Any, view: View) -> np.ndarray:
        """World points ``(..., 2)`` → continuous pixel coords ``(..., 2)`` as ``(u, v)``
        = (column, row); the pixel containing a point is ``img[floor(v), floor(u)]``."""
        s, ox, oy = self._transform(view)
        p = np.asarray(points, dtype=np.float64)
        out = np.empty_like(p)
        out[..., 0] = ox + p[..., 0] * s
        out[..., 1] = self.height - (oy + p[..., 1] * s)
        return out

    # -- drawing ------------------------------------------------------------------

    def _draw_grid(self, img: np.ndarray, view: View) -> None:
        s, ox, oy = self._transform(view)
        # World extent actually visible (the view may be letterboxed).
        x_lo, x_hi = (0 - ox) / s, (self.width - ox) / s
        y_lo = (0 - oy) / s
        y_hi = (self.height - oy) / s
        span = max(x_hi - x_lo, y_hi - y_lo)
        raw = span / 8.0
        mag = 10.0 ** math.floor(math.log10(raw))
        step = next(m * mag for m in (1.0, 2.0, 5.0, 10.0) if m * mag >= raw)
        color = np.asarray(self.colors["grid"], dtype=np.uint8)
        xs = np.arange(math.ceil(x_lo / step), math.floor(x_hi / step) + 1) * step
        cols = np.floor(ox + xs * s).astype(np.int64)
        cols = cols[(cols >= 0) & (cols < self.width)]
        img[:, cols] = color
        ys = np.arange(math.ceil(y_lo / step), math.floor(y_hi / step) + 1) * step
        rows = np.floor(self.height - (oy + ys * s)).astype(np.int64)
        rows = rows[(rows >= 0) & (rows < self.height)]
        img[rows, :] = color

    def _background(self, view: View) -> np.ndarray:
        """Background (+ grid) for ``view``; cached, as the view is usually fixed."""
        key = (
            tuple(float(t) for t in view),
            self.grid,
            self.colors["background"],
            self.colors["grid"],
        )
        if self._bg_key != key or self._bg is None:
            bg = np.empty((self.height, self.width, 3), dtype=np.uint8)
            for ch in range(3):
                bg[:, :, ch] = self.colors["background"][ch]
            if self.grid:
                self._draw_grid(bg, view)
            self._bg, self._bg_key = bg, key
        return self._bg

    def _chain_segments(self, pix: np.ndarray, order: Any, name: str):
        idx = _index_array(order, pix.shape[0], name)
        if idx.size < 2:
            return None
        return pix[idx[:-1]], pix[idx[1:]]

    def _trail_array(self, trails: Any) -> np.ndarray | None:
        if trails is None:
            return None
        t = np.asarray(trails, dtype=np.float64)
        if t.size == 0:
            return None
        if t.ndim == 2:  # a single agent's trail (k, 2)
            t = t[:, None, :]
        if t.ndim != 3 or t.shape[2] != 2:
            raise ValueError(f"trails must have shape (k, n, 2), got {t.shape}")
        k = t.shape[0]
        if k > self.max_trail_points > 1:
            keep = np.unique(np.round(np.linspace(0, k - 1, self.max_trail_points)).astype(int))
            t = t[keep]
        return t

    def draw(
        self,
        positions: Any,
        goals: Any = None,
        obstacles: Any = None,
        coleaders: Any = None,
        x_order: Any = None,
        y_order: Any = None,
        trails: Any = None,
        view: View | None = None,
        *,
        time: float | None = None,
        legend: bool = False,
        scale_bar: bool = False,
    ) -> np.ndarray:
        """Rasterize one frame.

        Parameters
        ----------
        positions:
            ``(n, 2)`` agent positions (world units).
        goals:
            ``(n, 2)`` (or any ``(m, 2)``) goal points, drawn as hollow squares.
        obstacles:
            Circular obstacles: ``(m, 3)`` array / list of ``(cx, cy, r)`` or of
            ``{"center": [cx, cy], "radius": r}``.
        coleaders:
            Indices (or a length-n boolean mask) of co-leader agents (drawn red).
        x_order, y_order:
            Chain orders on the X and Y axes; consecutive agents are joined by blue
            (X) and green (Y) segments.
        trails:
            Past positions ``(k, n, 2)`` (oldest first) or a list of ``(n, 2)``
            arrays; drawn as faint lines per agent. Non-finite points break a trail.
        view:
            ``(xmin, xmax, ymin, ymax)``; default :meth:`fit_view` of everything
            given (so the camera follows the formation).
        time:
            Seconds into the episode, written at the top left (``t = 12.3 s``).
        legend:
            A small legend at the top right: the colours of co-leaders, interior
            robots, goals, obstacles, chains and trails (those drawn).
        scale_bar:
            A bar of a round length (1, 2 or 5 × 10^k m) at the bottom left, labelled.

        The environments' ``rgb_array`` frames have all three; the annotations are
        drawn over the scene on a light box, in a built-in 5×7 pixel font (twice as
        large from 720 px on).

        Returns
        -------
        ``np.ndarray`` of dtype ``uint8`` and shape ``(height, width, 3)`` (a new array).
        """
        pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        n = pos.shape[0]
        gl = _points(goals)
        obs = _obstacle_array(obstacles)
        tr = self._trail_array(trails)
        if view is None:
            view = self.fit_view(pos, gl, obs, tr)
        s, _, _ = self._transform(view)

        img = self._background(view).copy()

        px = self.world_to_pixel  # local alias
        edge = max(1.0, min(self.width, self.height) / 240.0)
        if obs.shape[0]:
            oc = px(obs[:, :2], view)
            orad = np.abs(obs[:, 2]) * s
            fill_discs(img, oc, orad, self.colors["obstacle"])
            draw_rings(img, oc, orad, edge, self.colors["obstacle_edge"])

        if tr is not None and tr.shape[0] >= 2:
            tp = px(tr, view)
            draw_segments(
                img,
                tp[:-1].reshape(-1, 2),
                tp[1:].reshape(-1, 2),
                self.trail_width,
                self.colors["trail"],
                alpha=self.trail_alpha,
            )

        if self.agent_radius is not None:
            r_agent = max(1.5, float(self.agent_radius) * s)
        else:
            r_agent = max(1.5, self.agent_radius_px)
        if gl.shape[0]:
            draw_squares(img, px(gl, view), r_agent * 1.2, edge, self.colors["goal"])

        if n:
            pp = px(pos, view)
            for order, key, name in (
                (x_order, "x_chain", "x_order"),
                (y_order, "y_chain", "y_order"),
            ):
                segs = self._chain_segments(pp, order, name)
                if segs is not None:
                    draw_segments(img, segs[0], segs[1], self.chain_width, self.colors[key])
            co = np.zeros(n, dtype=bool)
            co[_index_array(coleaders, n, "coleaders")] = True
            fill_discs(img, pp[~co], r_agent, self.colors["agent"])
            fill_discs(img, pp[co], r_agent, self.colors["coleader"])
        if time is not None:
            self._draw_time(img, float(time))
        if scale_bar:
            self._draw_scale_bar(img, s)
        if legend:
            co = np.zeros(n, dtype=bool)
            if n:
                co[_index_array(coleaders, n, "coleaders")] = True
            entries = [("disc", "coleader", "co-leader")] * bool(co.any())
            entries += [("disc", "agent", "interior robot")] * bool((~co).any())
            entries += [("square", "goal", "goal")] * bool(gl.shape[0])
            entries += [("disc", "obstacle", "obstacle")] * bool(obs.shape[0])
            entries += [("line", "x_chain", "x chain")] * (x_order is not None and n > 1)
            entries += [("line", "y_chain", "y chain")] * (y_order is not None and n > 1)
            entries += [("line", "trail", "trail")] * (tr is not None and tr.shape[0] >= 2)
            self._draw_legend(img, entries)
        return img

    # -- annotations --------------------------------------------------------------

    @property
    def _text_scale(self) -> int:
        return 2 if min(self.width, self.height) >= 720 else 1

    def _draw_time(self, img: np.ndarray, t: float) -> None:
        k = self._text_scale
        text = f"t = {t:.1f} s" if math.isfinite(t) else "t = nan s"
        th, tw = text_mask(text, k).shape
        pad = 3 * k
        _blend_box(img, 0, 0, th + 2 * pad, tw + 2 * pad, self.colors["background"], 0.8)
        draw_text(img, text, pad, pad, (0, 0, 0), k)

    def _draw_scale_bar(self, img: np.ndarray, s: float) -> None:
        """A bar of a round world length (``s`` pixels a metre), labelled, bottom left."""
        if not (math.isfinite(s) and s > 0):
            return
        k = self._text_scale
        length = nice_length(self.width / s)
        px_len = length * s
        label = _format_length(length)
        th, tw = text_mask(label, k).shape
        pad = 3 * k
        box_w = int(max(px_len, tw) + 2 * pad)
        box_h = th + 2 * pad + 4 * k
        top = self.height - box_h
        _blend_box(img, top, 0, self.height, box_w, self.colors["background"], 0.8)
        x0 = pad
        y_bar = self.height - pad - k  # the bar's centre row
        black = (0, 0, 0)
        draw_segments(
            img, np.array([[x0, y_bar]]), np.array([[x0 + px_len, y_bar]]), 2.0 * k, black
        )
        for x in (x0, x0 + px_len):  # end ticks
            draw_segments(
                img, np.array([[x, y_bar - 3 * k]]), np.array([[x, y_bar]]), 1.0 * k, black
            )
        draw_text(img, label, int(x0 + (px_len - tw) / 2), top + pad, black, k)

    def _draw_legend(self, img: np.ndarray, entries: list[tuple[str, str, str]]) -> None:
        """One row per ``(kind, colour key, label)``, top right, on a light box."""
        if not entries:
            return
        k = self._text_scale
        pad, swatch, gap, line_h = 3 * k, 8 * k, 4 * k, 10 * k
        tw = max(text_mask(label, k).shape[1] for _, _, label in entries)
        box_w = pad + swatch + gap + tw + pad
        box_h = pad + line_h * len(entries) + pad - 3 * k
        left = self.width - box_w
        _blend_box(img, 0, left, box_h, self.width, self.colors["background"], 0.8)
        for i, (kind, key, label) in enumerate(entries):
            top = pad + i * line_h
            cu, cv = left + pad + swatch / 2.0, top + 3.5 * k
            color = self.colors[key]
            if kind == "disc":
                fill_discs(img, np.array([[cu, cv]]), 3.2 * k, color)
                if key == "obstacle":
                    draw_rings(
                        img, np.array([[cu, cv]]), 3.2 * k, 1.0, self.colors["obstacle_edge"]
                    )
            elif kind == "square":
                draw_squares(img, np.array([[cu, cv]]), 3.0 * k, 1.0 * k, color)
            else:
                a = np.array([[cu - swatch / 2.0, cv]])
                b = np.array([[cu + swatch / 2.0, cv]])
                draw_segments(img, a, b, 1.5 * k, color)
            draw_text(img, label, int(left + pad + swatch + gap), top, (0, 0, 0), k)

    __call__ = draw


# --------------------------------------------------------------------- human window


#: Modules whose render calls are an API check, not a person waiting for a window:
#: Gymnasium's and SB3's env checkers, PettingZoo's API tests.
CHECKER_MODULES = (
    "gymnasium.utils.env_checker",
    "gymnasium.utils.passive_env_checker",
    "stable_baselines3.common.env_checker",
    "pettingzoo.test",
)


def _called_by_a_checker() -> bool:
    """Whether a function of :data:`CHECKER_MODULES` is on the call stack."""
    import sys

    frame: Any = sys._getframe(1)
    while frame is not None:
        name = str(frame.f_globals.get("__name__", ""))
        if any(name == m or name.startswith(m + ".") for m in CHECKER_MODULES):
            return True
        frame = frame.f_back
    return False


class HumanWindow:
    """Show RGB frames in a matplotlib window (``render_mode="human"``).

    matplotlib is imported on first :meth:`show`. If the user closes the window,
    :attr:`is_open` becomes False and later :meth:`show` calls do nothing.
    """

    def __init__(self, fps: float = 30.0, title: str = "fvsa-env") -> None:
        self.fps = float(fps)
        self.title = title
        self._plt: Any = None
        self._fig: Any = None
        self._im: Any = None
        self._closed_by_user = False
        self._headless = False
        self._said = False
        self._backend = ""

    @property
    def is_open(self) -> bool:
        if self._fig is None:
            return not self._closed_by_user
        return bool(self._plt.fignum_exists(self._fig.number))

    #: matplotlib backends that draw into files or memory, never onto a screen
    NON_INTERACTIVE = frozenset({"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"})

    @property
    def headless(self) -> bool:
        """True once :meth:`show` found no display (a non-interactive backend)."""
        return self._headless

    def _open(self, frame: np.ndarray) -> None:
        import matplotlib.pyplot as plt

        backend = str(plt.get_backend()).lower()
        if backend in self.NON_INTERACTIVE or backend.startswith("module://matplotlib_inline"):
            self._headless = True
            self._backend = backend
            return
        self._plt = plt
        plt.ion()
        h, w = frame.shape[:2]
        dpi = 100.0
        self._fig = plt.figure(self.title, figsize=(w / dpi, h / dpi), dpi=dpi)
        ax = self._fig.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.set_axis_off()
        self._im = ax.imshow(frame, interpolation="nearest")
        self._fig.show()

    def _say_headless(self) -> None:
        """Tell the person waiting for a window that there is none: on stderr, once per
        window, not as a warning (Gymnasium's env checker and any warnings-as-errors run must
        not fail on a machine without a screen), and not while a checker renders (its frames
        are an API test: nobody waits for them), so the first frame asked for outside one."""
        if self._said or _called_by_a_checker():
            return
        import sys

        self._said = True
        print(
            f"fvsa-env: render_mode='human' has no display to show frames on "
            f"(matplotlib backend {self._backend!r} is non-interactive; "
            f"DISPLAY={os.environ.get('DISPLAY')!r}): nothing is shown and render() "
            "does not wait. Run with a display, or use render_mode='rgb_array' for the "
            "frames.",
            file=sys.stderr,
            flush=True,
        )

    def show(self, frame: np.ndarray) -> None:
        """Display ``frame`` (``(H, W, 3)`` uint8) and wait ``1 / fps`` seconds."""
        if self._closed_by_user:
            return
        if self._headless:
            self._say_headless()
            return
        if self._fig is None:
            self._open(frame)
            if self._headless:
                self._say_headless()
                return
        elif not self._plt.fignum_exists(self._fig.number):
            self._closed_by_user = True
            self._fig = self._im = None
            return
        elif self._im.get_array().shape != frame.shape:
            self._im.remove()
            ax = self._fig.axes[0]
            self._im = ax.imshow(frame, interpolation="nearest")
        else:
            self._im.set_data(frame)
        self._fig.canvas.draw_idle()
        self._plt.pause(1.0 / self.fps if self.fps > 0 else 1e-3)

    def close(self) -> None:
        if self._fig is not None and self._plt is not None:
            self._plt.close(self._fig)
        self._fig = self._im = None

    def __enter__(self) -> HumanWindow:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
