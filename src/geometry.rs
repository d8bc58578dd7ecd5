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

/// Order of two coordinates with −0.0 and +0.0 equal (so a tie goes by index, as the spec
/// says; `f64::total_cmp` alone would put −0.0 first). Adding +0.0 maps −0.0 to +0.0 and
/// leaves every other value unchanged.
#[inline]
pub fn cmp_coord(a: f64, b: f64) -> Ordering {
    (a + 0.0).total_cmp(&(b + 0.0))
}
