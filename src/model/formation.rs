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

/// Indices of the agents on the boundary of the convex hull of `pts` (vertices and points
/// on hull edges), sorted. With n ≤ 3 or all points collinear, every agent.
pub fn hull_boundary(pts: &[[f64; 2]]) -> Vec<usize> {
    let n = pts.len();
    if n <= 3 {
        return (0..n).collect();
    }
    let scale = pts
        .iter()
        .flat_map(|p| p.iter())
        .fold(0.0f64, |a, &x| a.max(x.abs()))
        .max(1e-300);
    let eps = 1e-9 * scale * scale;
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    // Andrew's monotone chain, strict hull vertices.
    let mut idx: Vec<usize> = (0..n).collect();
    idx.sort_by(|&a, &b| cmp_coord(pts[a][0], pts[b][0]).then(cmp_coord(pts[a][1], pts[b][1])));
    let mut hull: Vec<usize> = Vec::with_capacity(2 * n);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &usize>> = if pass == 0 {
            Box::new(idx.iter())
        } else {
            Box::new(idx.iter().rev())
        };
        for &i in iter {
            while hull.len() >= start + 2
                && cross(pts[hull[hull.len() - 2]], pts[hull[hull.len() - 1]], pts[i]) <= eps
            {
                hull.pop();
            }
            hull.push(i);
        }
        hull.pop();
    }
    if hull.len() < 3 {
        return (0..n).collect(); // collinear
    }
    let m = hull.len();
    let mut on = vec![false; n];
    for (i, p) in pts.iter().enumerate() {
        for e in 0..m {
            let a = pts[hull[e]];
            let b = pts[hull[(e + 1) % m]];
            if cross(a, b, *p).abs() <= eps {
                let dot = (p[0] - a[0]) * (b[0] - a[0]) + (p[1] - a[1]) * (b[1] - a[1]);
                let len2 = (b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2);
                if dot >= -eps && dot <= len2 + eps {
                    on[i] = true;
                    break;
                }
            }
        }
    }
    (0..n).filter(|&i| on[i]).collect()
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
