//! The flexible virtual structure: chain orders σ_X, σ_Y, rest lengths, link parameters,
//! and the co-leaders (agents on the boundary of the convex hull of the desired shape).
//!
//! On each axis a the agents are sorted by their desired coordinate (stable sort, ties by
//! index). Link k (1 ≤ k < n) joins σ_a(k−1) and σ_a(k) with stiffness K_{a,k}, damping
//! C_{a,k} and rest length L_{a,k} = shape_{σ(k),a} − shape_{σ(k−1),a} ≥ 0 (0 for a shared
//! abscissa or ordinate). The tension
//! T_k = K_k((p_{σ(k)} − p_{σ(k−1)}) − L_k) + C_k(v_{σ(k)} − v_{σ(k−1)}) pushes −T_k on σ(k) and +T_k on σ(k−1); summed over links this
//! is u_f = −(B Ẋ + D X + E) with D = ξᵀKξ, B = ξᵀCξ, E = −ξᵀK L.

use crate::geometry::cmp_coord;
use crate::scenario::{CoLeaders, PerLink};
use crate::simd::Real;

/// One axis' chain of spring-dampers, in chain order.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    /// σ: `order[k]` is the agent at chain position k.
    pub order: Vec<usize>,
    /// K_k for link k = 1..n−1 (index k−1), N/m.
    pub k: Vec<f64>,
    /// C_k, N·s/m.
    pub c: Vec<f64>,
    /// L_k ≥ 0, m.
    pub rest: Vec<f64>,
}

impl Chain {
    /// Build the chain of axis `axis` (0 = X, 1 = Y).
    pub fn new(shape: &[[f64; 2]], axis: usize, stiffness: &PerLink, damping: &PerLink) -> Self {
        let n = shape.len();
        let mut order: Vec<usize> = (0..n).collect();
        // stable sort: ties keep index order
        order.sort_by(|&a, &b| cmp_coord(shape[a][axis], shape[b][axis]));
        let rest = (1..n)
            .map(|k| shape[order[k]][axis] - shape[order[k - 1]][axis])
            .collect();
        Chain {
            k: (0..n - 1).map(|k| stiffness.get(axis, k)).collect(),
            c: (0..n - 1).map(|k| damping.get(axis, k)).collect(),
            order,
            rest,
        }
    }

    /// Add the link forces of positions `p` and velocities `v` (agent-indexed, this axis)
    /// to `f` (agent-indexed).
    #[inline]
    pub fn add_forces(&self, p: &[f64], v: &[f64], f: &mut [f64]) {
        let o = &self.order;
        for k in 1..o.len() {
            let (a, b) = (o[k - 1], o[k]);
            let t = tension(
                self.k[k - 1],
                self.c[k - 1],
                self.rest[k - 1],
                p[b] - p[a],
                v[b] - v[a],
            );
            f[b] -= t;
            f[a] += t;
        }
    }
}

/// T_k = K_k (Δp − L_k) + C_k Δv of a link, from the differences of position and velocity
/// across it (upper end minus lower end).
#[inline(always)]
pub fn tension<T: Real>(k: T, c: T, rest: T, dp: T, dv: T) -> T {
    k * (dp - rest) + c * dv
}

/// T_k with zero velocities.
#[inline(always)]
pub fn spring_tension<T: Real>(k: T, rest: T, dp: T) -> T {
    k * (dp - rest)
}

/// T_k with zero rest length and zero velocities (the stiffness Laplacian's term).
#[inline(always)]
pub fn stiffness_tension<T: Real>(k: T, dp: T) -> T {
    k * dp
}

/// The link forces of a chain in chain order, as a stencil: f_k ← (f_k − t(k − 1)) + t(k),
/// t(k) the tension of the link between positions k and k + 1. These are the operations of
/// the agent-indexed loops (−T on the link's upper end, then +T on its lower end, link by
/// link) in the same order, so the same bits, without their store-to-load chain through `f`.
#[inline(always)]
pub fn stencil<T: Real>(f: &mut [T], t: impl Fn(usize) -> T) {
    let n = f.len();
    if n < 2 {
        return;
    }
    let mut below = t(0);
    f[0] += below;
    for k in 1..n - 1 {
        let above = t(k);
        f[k] = (f[k] - below) + above;
        below = above;
    }
    f[n - 1] -= below;
}

/// Distance from an edge, relative to the shape's half-extent, within which an agent counts
/// as on it (the tolerance is the shape's own: shifting or scaling a shape keeps its
/// co-leaders).
pub const HULL_TOLERANCE: f64 = 1e-9;

/// Indices of the agents on the boundary of the convex hull of `pts` (vertices and points
/// on hull edges), sorted. With n ≤ 3 or all points collinear, every agent.
///
/// "On" is within δ of an edge: δ = [`HULL_TOLERANCE`] × h, h the larger half-side of the
/// shape's bounding box (its scale about its own centre), plus the coordinates' own
/// rounding (64 ulps of the largest |coordinate|), below which points far from the origin
/// cannot be told apart from the edge. The coordinates are taken about the box's centre
/// in units of h, so the arithmetic neither overflows nor depends on where the shape is.
pub fn hull_boundary(pts: &[[f64; 2]]) -> Vec<usize> {
    let n = pts.len();
    if n <= 3 {
        return (0..n).collect();
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    let mut big = 0.0f64;
    for p in pts {
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
            big = big.max(p[a].abs());
        }
    }
    let centre = [0.5 * lo[0] + 0.5 * hi[0], 0.5 * lo[1] + 0.5 * hi[1]];
    let h = (0.5 * hi[0] - 0.5 * lo[0]).max(0.5 * hi[1] - 0.5 * lo[1]);
    if h <= 0.0 {
        return (0..n).collect(); // every agent at one point
    }
    let q: Vec<[f64; 2]> = pts
        .iter()
        .map(|p| [(p[0] - centre[0]) / h, (p[1] - centre[1]) / h])
        .collect();
    let delta = HULL_TOLERANCE + 64.0 * f64::EPSILON * (big / h);
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let dist = |a: [f64; 2], b: [f64; 2]| crate::geometry::norm(b[0] - a[0], b[1] - a[1]);
    // Andrew's monotone chain: hull vertices, dropping a vertex within δ of the segment
    // that skips it (or inside it). `lower` runs left to right, `upper` right to left.
    let mut idx: Vec<usize> = (0..n).collect();
    idx.sort_by(|&a, &b| cmp_coord(pts[a][0], pts[b][0]).then(cmp_coord(pts[a][1], pts[b][1])));
    let chain = |order: &mut dyn Iterator<Item = usize>| {
        let mut c: Vec<usize> = Vec::new();
        for i in order {
            while c.len() >= 2 {
                let (o, a) = (q[c[c.len() - 2]], q[c[c.len() - 1]]);
                if cross(o, a, q[i]) <= delta * dist(o, q[i]) {
                    c.pop();
                } else {
                    break;
                }
            }
            c.push(i);
        }
        c
    };
    let lower = chain(&mut idx.iter().copied());
    let upper = chain(&mut idx.iter().rev().copied());
    if lower.len() + upper.len() < 5 {
        return (0..n).collect(); // collinear (within δ)
    }
    // An agent is on an edge when within δ of its line and its projection within δ of the
    // segment; the edges it can be on are those whose x-range comes within 2δ of its x (a
    // contiguous run of each chain, which is monotone in x).
    let on_edge = |p: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        let len = dist(a, b);
        let dot = (p[0] - a[0]) * (b[0] - a[0]) + (p[1] - a[1]) * (b[1] - a[1]);
        cross(a, b, p).abs() <= delta * len && dot >= -delta * len && dot <= len * len + delta * len
    };
    let near = |c: &[usize], p: [f64; 2], rising: bool| {
        // edge j joins c[j] and c[j + 1]; its far end's x passes p.x − 2δ (rising chain) or
        // falls below p.x + 2δ (falling chain) from the first edge that can reach p
        let x = |j: usize| q[c[j]][0];
        let first = first_false(c.len() - 1, |j| {
            if rising {
                x(j + 1) < p[0] - 2.0 * delta
            } else {
                x(j + 1) > p[0] + 2.0 * delta
            }
        });
        (first..c.len() - 1)
            .take_while(|&j| {
                if rising {
                    x(j) <= p[0] + 2.0 * delta
                } else {
                    x(j) >= p[0] - 2.0 * delta
                }
            })
            .any(|j| on_edge(p, q[c[j]], q[c[j + 1]]))
    };
    (0..n)
        .filter(|&i| near(&lower, q[i], true) || near(&upper, q[i], false))
        .collect()
}

/// The first j in 0..len where `pred` is false, `pred` true on a prefix and false after.
fn first_false(len: usize, pred: impl Fn(usize) -> bool) -> usize {
    let (mut a, mut b) = (0, len);
    while a < b {
        let m = a + (b - a) / 2;
        if pred(m) {
            a = m + 1;
        } else {
            b = m;
        }
    }
    a
}

/// Resolve the co-leader choice to sorted agent indices.
pub fn coleaders(shape: &[[f64; 2]], choice: &CoLeaders) -> Vec<usize> {
    match choice {
        CoLeaders::Hull => hull_boundary(shape),
        CoLeaders::List(l) => {
            let mut v = l.clone();
            v.sort_unstable();
            v
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_of_square_with_edge_points_and_interior() {
        let pts = [
            [0.0, 0.0],
            [2.0, 0.0],
            [2.0, 2.0],
            [0.0, 2.0],
            [1.0, 0.0], // on an edge
            [1.0, 1.0], // interior
            [2.0, 1.0], // on an edge
        ];
        assert_eq!(hull_boundary(&pts), vec![0, 1, 2, 3, 4, 6]);
    }

    #[test]
    fn hull_is_the_same_moved_and_scaled() {
        let grid: Vec<[f64; 2]> = (0..9).map(|k| [(k % 3) as f64, (k / 3) as f64]).collect();
        let edge = vec![0, 1, 2, 3, 5, 6, 7, 8];
        for (scale, shift) in [
            (1.0, 0.0),
            (1.0, 1e5),
            (1e-3, -3e5),
            (2e5, 5e5),
            (0.1, 999_990.0),
        ] {
            let moved: Vec<[f64; 2]> = grid
                .iter()
                .map(|p| [p[0] * scale + shift, p[1] * scale + shift])
                .collect();
            assert_eq!(hull_boundary(&moved), edge, "scale {scale}, shift {shift}");
        }
    }

    #[test]
    fn collinear_and_small_sets_are_all_coleaders() {
        let line = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]];
        assert_eq!(hull_boundary(&line), vec![0, 1, 2, 3]);
        let tri = [[0.0, 0.0], [1.0, 0.0], [0.5, 0.1]];
        assert_eq!(hull_boundary(&tri), vec![0, 1, 2]);
    }

    #[test]
    fn negative_zero_is_the_same_coordinate_as_zero() {
        // The same shape written with −0.0 and with 0.0: same chains, same hull.
        let a = [[0.0, 1.0], [0.0, 0.0], [1.0, 0.0], [-1.0, 0.5], [0.5, 2.0]];
        let b = [
            [-0.0, 1.0],
            [0.0, -0.0],
            [1.0, 0.0],
            [-1.0, 0.5],
            [0.5, 2.0],
        ];
        for axis in 0..2 {
            let ca = Chain::new(&a, axis, &PerLink::Scalar(1.0), &PerLink::Scalar(1.0));
            let cb = Chain::new(&b, axis, &PerLink::Scalar(1.0), &PerLink::Scalar(1.0));
            assert_eq!(ca.order, cb.order, "axis {axis}");
            assert_eq!(ca.rest, cb.rest, "axis {axis}");
        }
        // ties on x between agents 0 and 1 go by index: 0 before 1
        let cb = Chain::new(&b, 0, &PerLink::Scalar(1.0), &PerLink::Scalar(1.0));
        assert_eq!(cb.order, vec![3, 0, 1, 4, 2]);
        assert_eq!(hull_boundary(&a), hull_boundary(&b));
    }

    #[test]
    fn chain_order_is_stable_and_rest_lengths_nonnegative() {
        let shape = [[1.0, 0.0], [0.0, 0.0], [1.0, 2.0], [-1.0, 1.0]];
        let c = Chain::new(&shape, 0, &PerLink::Scalar(1.0), &PerLink::Scalar(1.0));
        assert_eq!(c.order, vec![3, 1, 0, 2]);
        assert_eq!(c.rest, vec![1.0, 1.0, 0.0]);
    }
}
