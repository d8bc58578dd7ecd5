//! Nearby pairs of points in the plane: a uniform grid of square cells, stored sparsely
//! (the points sorted by cell), so that any layout is indexed in O(n log n) and every pair
//! closer than the cell side lies in the same or in adjacent cells.
//!
//! [`Cells::for_each_pair`] visits every pair of points in the same or adjacent cells once:
//! O(n + P) for P such pairs. P is O(n) when a cell holds a bounded number of points, which
//! is what the callers arrange: a side of the order of the closest distance (points that far
//! apart fit a few to a cell) or of the contact distance (pairs closer than it are the
//! output anyway).

/// Largest number of cells along an axis: a larger side is used instead (a coarser grid
/// still finds every pair closer than the side asked for), so cell coordinates stay exact
/// integers far below 2³² and the rounding of the division stays far below one cell.
const MAX_CELLS_PER_AXIS: f64 = 1.0e9;
/// Relative margin added to the side: a pair closer than the side asked for, with its
/// coordinates rounded, is never two cells apart.
const SIDE_MARGIN: f64 = 1.0e-6;

/// The cell index of a point set; reused between builds (no allocation once warm).
#[derive(Debug, Clone, Default)]
pub struct Cells {
    /// (cell key, point), sorted: key = row << 32 | column.
    keys: Vec<(u64, u32)>,
    /// Per row in order: (row, start, end) into `keys`.
    rows: Vec<(u32, usize, usize)>,
}

/// The bounding box of the points (x[i], y[i]), n ≥ 1: ([min x, max x], [min y, max y]).
pub fn bounds(x: &[f64], y: &[f64]) -> ([f64; 2], [f64; 2]) {
    let (mut bx, mut by) = ([x[0], x[0]], [y[0], y[0]]);
    for (&a, &b) in x.iter().zip(y) {
        bx = [bx[0].min(a), bx[1].max(a)];
        by = [by[0].min(b), by[1].max(b)];
    }
    (bx, by)
}

#[inline]
fn row(key: u64) -> u32 {
    (key >> 32) as u32
}

#[inline]
fn col(key: u64) -> u32 {
    key as u32
}

impl Cells {
    /// An empty index.
    pub fn new() -> Self {
        Self::default()
    }

    /// Index the points (x[i], y[i]) (finite) in cells of side at least `side`; an infinite
    /// or NaN side puts every point in one cell (every pair is then visited). O(n) when the
    /// points moved little since the last build (of as many points), O(n log n) at worst.
    pub fn build(&mut self, x: &[f64], y: &[f64], side: f64) {
        let n = x.len();
        debug_assert_eq!(n, y.len());
        self.rows.clear();
        if n == 0 {
            self.keys.clear();
            return;
        }
        let ([x0, x1], [y0, y1]) = bounds(x, y);
        let extent = (x1 - x0).max(y1 - y0);
        let inv = if side.is_nan() || side == f64::INFINITY {
            0.0
        } else {
            let s = (side * (1.0 + SIDE_MARGIN))
                .max(extent / MAX_CELLS_PER_AXIS)
                .max(f64::MIN_POSITIVE);
            let inv = 1.0 / s;
            if inv.is_finite() { inv } else { 0.0 }
        };
        let key = |i: usize| {
            let cx = ((x[i] - x0) * inv).floor() as u64;
            let cy = ((y[i] - y0) * inv).floor() as u64;
            (cy << 32) | cx
        };
        if self.keys.len() == n {
            // the points of the last build, in its order: after a small motion nearly
            // sorted, so insertion sort takes O(n); past 8n swaps a full sort takes over
            // (the entries are distinct, so the sorted order is the same either way)
            for e in self.keys.iter_mut() {
                e.0 = key(e.1 as usize);
            }
            let mut budget = 8 * n;
            'sort: for a in 1..n {
                let mut b = a;
                while b > 0 && self.keys[b - 1] > self.keys[b] {
                    self.keys.swap(b - 1, b);
                    b -= 1;
                    if budget == 0 {
                        self.keys.sort_unstable();
                        break 'sort;
                    }
                    budget -= 1;
                }
            }
        } else {
            self.keys.clear();
            self.keys.extend((0..n).map(|i| (key(i), i as u32)));
            self.keys.sort_unstable();
        }
        let mut start = 0;
        for k in 1..=n {
            if k == n || row(self.keys[k].0) != row(self.keys[start].0) {
                self.rows.push((row(self.keys[start].0), start, k));
                start = k;
            }
        }
    }

    /// Call `f(i, j)` once for every pair of distinct points in the same or in adjacent
    /// cells (in no particular orientation), among them every pair closer than the side.
    pub fn for_each_pair(&self, mut f: impl FnMut(usize, usize)) {
        let keys = &self.keys;
        for (r, &(ry, start, end)) in self.rows.iter().enumerate() {
            // the row above, if it is adjacent: cells (ry + 1, c − 1 ..= c + 1)
            let above = self
                .rows
                .get(r + 1)
                .filter(|a| a.0 == ry + 1)
                .map(|a| (a.1, a.2));
            let mut lo = above.map_or(0, |a| a.0);
            for p in start..end {
                let (kp, i) = keys[p];
                let c = col(kp);
                // same row: the rest of this cell and the cell to the right
                for &(kq, j) in &keys[p + 1..end] {
                    if col(kq) > c + 1 {
                        break;
                    }
                    f(i as usize, j as usize);
                }
                if let Some((a0, a1)) = above {
                    while lo < a1 && col(keys[lo].0) + 1 < c {
                        lo += 1;
                    }
                    for &(kq, j) in &keys[lo.max(a0)..a1] {
                        if col(kq) > c + 1 {
                            break;
                        }
                        f(i as usize, j as usize);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pairs `for_each_pair` visits, as sorted (min, max) index pairs, each once.
    fn visited(c: &Cells) -> Vec<(usize, usize)> {
        let mut v = Vec::new();
        c.for_each_pair(|i, j| v.push((i.min(j), i.max(j))));
        let len = v.len();
        v.sort_unstable();
        v.dedup();
        assert_eq!(v.len(), len, "a pair was visited twice");
        v
    }

    fn close_pairs(x: &[f64], y: &[f64], side: f64) -> Vec<(usize, usize)> {
        let mut v = Vec::new();
        for i in 0..x.len() {
            for j in i + 1..x.len() {
                if (x[i] - x[j]).hypot(y[i] - y[j]) < side {
                    v.push((i, j));
                }
            }
        }
        v
    }

    #[test]
    fn every_pair_closer_than_the_side_is_visited() {
        let mut rng = 0x2545_f491_4f6c_dd1du64;
        let mut u = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut c = Cells::new();
        for trial in 0..200 {
            let n = 1 + trial % 60;
            let scale = [1e-3, 1.0, 50.0, 1e6][trial % 4];
            // clustered, gridded (ties on both axes) and spread layouts
            let (x, y): (Vec<f64>, Vec<f64>) = (0..n)
                .map(|k| match trial % 3 {
                    0 => (u() * scale, u() * scale),
                    1 => ((k % 7) as f64 * scale, (k / 7) as f64 * scale),
                    _ => ((k % 2) as f64 * 1e3 * scale + u(), u() * 1e-9),
                })
                .unzip();
            for side in [0.0, 1e-9, 0.3 * scale, scale, 2.5 * scale, f64::INFINITY] {
                c.build(&x, &y, side);
                let seen = visited(&c);
                for p in close_pairs(&x, &y, side) {
                    assert!(seen.binary_search(&p).is_ok(), "{p:?} side {side}");
                }
                if side == f64::INFINITY {
                    assert_eq!(seen.len(), n * (n - 1) / 2);
                }
            }
        }
    }

    #[test]
    fn cells_hold_neighbours_only() {
        // a 10 × 10 lattice of spacing 1, side 1: each point meets its 8 neighbours at most
        let x: Vec<f64> = (0..100).map(|k| (k % 10) as f64).collect();
        let y: Vec<f64> = (0..100).map(|k| (k / 10) as f64).collect();
        let mut c = Cells::new();
        c.build(&x, &y, 1.0);
        let seen = visited(&c);
        assert!(seen.len() <= 100 * 8 / 2, "{}", seen.len());
        for &(i, j) in &seen {
            assert!((x[i] - x[j]).abs() <= 2.0 && (y[i] - y[j]).abs() <= 2.0);
        }
    }
}
