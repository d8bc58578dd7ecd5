//! Plane geometry shared by every layer: the Euclidean norm, the coordinate order with
//! −0.0 = +0.0, the circular obstacle, and a cell index of nearby pairs ([`Cells`]). A leaf
//! module: it imports nothing of the crate.

use crate::simd::Real;
use std::cmp::Ordering;

mod cells;
pub use cells::{Cells, bounds};

/// A circular obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Centre O_k (m).
    pub center: [f64; 2],
    /// Radius r_k (m), > 0.
    pub radius: f64,
}

/// √(dx² + dy²): IEEE-exact (portable), and several times cheaper than libm's `hypot`.
#[inline(always)]
pub fn norm<T: Real>(dx: T, dy: T) -> T {
    (dx * dx + dy * dy).sqrt()
}

/// ‖a − b‖.
#[inline(always)]
pub fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    norm(a[0] - b[0], a[1] - b[1])
}

/// ‖q − O‖ − r: the signed clearance of q from the circle of centre O and radius r (< 0
/// inside, 0 on the boundary). A radius of −∞ gives +∞ (the padding obstacle of lane groups).
#[inline(always)]
pub fn clearance<T: Real>(q: [T; 2], center: [T; 2], radius: T) -> T {
    norm(q[0] - center[0], q[1] - center[1]) - radius
}

impl Obstacle {
    /// ‖p − O‖ − r: the signed clearance of p from this obstacle (m; < 0 inside, 0 on the
    /// boundary).
    #[inline(always)]
    pub fn clearance(&self, p: [f64; 2]) -> f64 {
        clearance(p, self.center, self.radius)
    }
}

/// Order of two coordinates with −0.0 and +0.0 equal (so a tie goes by index, as the spec
/// says; `f64::total_cmp` alone would put −0.0 first). Adding +0.0 maps −0.0 to +0.0 and
/// leaves every other value unchanged.
#[inline]
pub fn cmp_coord(a: f64, b: f64) -> Ordering {
    (a + 0.0).total_cmp(&(b + 0.0))
}
