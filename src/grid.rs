//! The discretisation of configuration space that level sets and metrics are defined on.
//!
//! A cell index is `round_half_even(s / cell)` per dimension, the heading index being wrapped
//! into `(-bins/2, bins/2]`, so the represented heading lies in `(-pi, pi]`. Heading resolution is
//! an integer number of bins, which rules out the reference code's `int(pi / radians(6)) = 29`
//! truncation bug by construction. Cells are packed into one `u64` key (21 bits per dimension,
//! offset binary) so that level sets are flat sorted vectors, not heaps of tuples; sorting the
//! keys sorts cells lexicographically by `(ix, iy, ih)`.

use crate::dynamics::State;
use crate::error::{Error, Result};
use std::f64::consts::PI;

/// Packed cell index, see the module docs.
pub type CellKey = u64;

const BITS: u32 = 21;
const OFFSET: i64 = 1 << (BITS - 1);
const MASK: u64 = (1 << BITS) - 1;
/// Largest representable absolute cell index per dimension.
pub const MAX_INDEX: i64 = OFFSET - 1;

/// A regular grid over `(x, y)` and, for 3-D systems, a wrapped heading.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// Cell size in x (m).
    pub cell_x: f64,
    /// Cell size in y (m).
    pub cell_y: f64,
    /// Number of heading bins over the full circle; `None` for planar systems.
    pub heading_bins: Option<u32>,
}

impl Grid {
    /// A validated grid. `heading_bins` must be `Some(n >= 1)` for 3-D systems.
    pub fn new(cell_x: f64, cell_y: f64, heading_bins: Option<u32>) -> Result<Self> {
        for (name, v) in [("cell_x", cell_x), ("cell_y", cell_y)] {
            if !v.is_finite() || v <= 0.0 {
                return Err(Error::config(
                    format!("grid.{name}"),
                    format!("must be a positive finite length, got {v}"),
                ));
            }
        }
        if heading_bins == Some(0) {
            return Err(Error::config("grid.heading_bins", "must be at least 1"));
        }
        Ok(Self {
            cell_x,
            cell_y,
            heading_bins,
        })
    }

    /// Number of dimensions the grid discretises (2 or 3).
    pub fn dims(&self) -> usize {
        if self.heading_bins.is_some() {
            3
        } else {
            2
        }
    }

    /// Heading cell size in radians (`2 pi / bins`), or `None` for planar grids.
    pub fn cell_heading(&self) -> Option<f64> {
        self.heading_bins.map(|n| 2.0 * PI / n as f64)
    }

    /// Integer cell index of a state. Ties round half to even; the heading index is wrapped.
    #[inline]
    pub fn index(&self, s: &State) -> [i64; 3] {
        let ix = (s[0] / self.cell_x).round_ties_even() as i64;
        let iy = (s[1] / self.cell_y).round_ties_even() as i64;
        let ih = match self.heading_bins {
            Some(n) => {
                let n = n as i64;
                let raw = (s[2] / (2.0 * PI / n as f64)).round_ties_even() as i64;
                wrap_index(raw, n)
            }
            None => 0,
        };
        [ix, iy, ih]
    }

    /// Packed key of the cell containing `s`.
    #[inline]
    pub fn key(&self, s: &State) -> CellKey {
        pack(self.index(s))
    }

    /// Whether every index of `s` fits the packed key (|index| <= [`MAX_INDEX`]).
    pub fn in_range(&self, s: &State) -> bool {
        let [ix, iy, _] = self.index(s);
        ix.abs() <= MAX_INDEX && iy.abs() <= MAX_INDEX
    }

    /// Centre of a cell: the cell's representative state.
    #[inline]
    pub fn center(&self, key: CellKey) -> State {
        let [ix, iy, ih] = unpack(key);
        [
            ix as f64 * self.cell_x,
            iy as f64 * self.cell_y,
            self.cell_heading().map_or(0.0, |h| ih as f64 * h),
        ]
    }

    /// The `3^dims` deterministic sub-cell samples around `c`: offsets of `{-1, 0, +1} * cell /
    /// divisor` per dimension (divisor 2.01 keeps every sample strictly inside the cell). A
    /// divisor of zero means "the centre only".
    pub fn subcell_samples(&self, c: &State, divisor: f64) -> Vec<State> {
        if divisor == 0.0 {
            return vec![*c];
        }
        let dx = self.cell_x / divisor;
        let dy = self.cell_y / divisor;
        let dh = self.cell_heading().map(|h| h / divisor);
        let mut out = Vec::with_capacity(27);
        for ox in [-1.0, 0.0, 1.0] {
            for oy in [-1.0, 0.0, 1.0] {
                match dh {
                    Some(dh) => {
                        for oh in [-1.0, 0.0, 1.0] {
                            out.push([c[0] + ox * dx, c[1] + oy * dy, c[2] + oh * dh]);
                        }
                    }
                    None => out.push([c[0] + ox * dx, c[1] + oy * dy, 0.0]),
                }
            }
        }
        out
    }
}

/// Wrap a heading index into `(-n/2, n/2]` (period `n`).
#[inline]
pub fn wrap_index(i: i64, n: i64) -> i64 {
    let m = i.rem_euclid(n);
    if 2 * m > n {
        m - n
    } else {
        m
    }
}

/// Wrap an angle into `(-pi, pi]`.
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}

/// Pack an index triple into a [`CellKey`]. Indices must satisfy `|i| <= MAX_INDEX`.
#[inline]
pub fn pack(i: [i64; 3]) -> CellKey {
    let f = |v: i64| ((v + OFFSET) as u64) & MASK;
    (f(i[0]) << (2 * BITS)) | (f(i[1]) << BITS) | f(i[2])
}

/// Unpack a [`CellKey`] into its index triple.
#[inline]
pub fn unpack(k: CellKey) -> [i64; 3] {
    let f = |v: u64| (v & MASK) as i64 - OFFSET;
    [f(k >> (2 * BITS)), f(k >> BITS), f(k)]
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn rounds_half_to_even() {
        let g = Grid::new(1.0, 1.0, None).unwrap();
        assert_eq!(g.index(&[0.5, 1.5, 0.0]), [0, 2, 0]);
        assert_eq!(g.index(&[-0.5, -1.5, 0.0]), [0, -2, 0]);
        assert_eq!(g.index(&[2.5, 2.4999, 0.0]), [2, 2, 0]);
    }

    #[test]
    fn heading_wraps_into_half_open_range() {
        let g = Grid::new(0.1, 0.1, Some(40)).unwrap();
        assert_eq!(g.index(&[0.0, 0.0, PI])[2], 20);
        assert_eq!(g.index(&[0.0, 0.0, -PI])[2], 20);
        assert_eq!(g.index(&[0.0, 0.0, 3.0 * PI])[2], 20);
        assert_eq!(g.index(&[0.0, 0.0, 2.0 * PI])[2], 0);
        assert_eq!(g.index(&[0.0, 0.0, -PI + 0.2])[2], -19);
    }

    #[test]
    fn six_degree_bins_have_full_period() {
        // The reference computes int(pi / radians(6)) = 29 and wraps with period 58 bins (348
        // degrees). With 60 integer bins a full turn maps back onto the same cell.
        let g = Grid::new(0.03, 0.03, Some(60)).unwrap();
        let six = 6f64.to_radians();
        for k in -90..90 {
            let a = g.index(&[0.0, 0.0, k as f64 * six])[2];
            let b = g.index(&[0.0, 0.0, k as f64 * six + 2.0 * PI])[2];
            assert_eq!(a, b, "k = {k}");
            assert!(a > -30 && a <= 30);
        }
        let distinct: std::collections::BTreeSet<i64> = (0..60)
            .map(|k| g.index(&[0.0, 0.0, k as f64 * six])[2])
            .collect();
        assert_eq!(distinct.len(), 60);
    }

    #[test]
    fn odd_bin_counts_wrap() {
        assert_eq!(wrap_index(3, 5), -2);
        assert_eq!(wrap_index(2, 5), 2);
        assert_eq!(wrap_index(-3, 5), 2);
    }

    #[test]
    fn rejects_bad_grids() {
        assert!(Grid::new(0.0, 0.1, Some(40)).is_err());
        assert!(Grid::new(0.1, f64::NAN, Some(40)).is_err());
        assert!(Grid::new(0.1, 0.1, Some(0)).is_err());
    }

    #[test]
    fn subcell_samples_stay_inside_the_cell() {
        let g = Grid::new(0.05, 0.05, Some(40)).unwrap();
        let c = g.center(pack([3, -2, 7]));
        let s = g.subcell_samples(&c, 2.01);
        assert_eq!(s.len(), 27);
        for p in &s {
            assert_eq!(g.index(p), [3, -2, 7]);
        }
        assert_eq!(g.subcell_samples(&c, 0.0), vec![c]);
        let planar = Grid::new(0.02, 0.02, None).unwrap();
        assert_eq!(planar.subcell_samples(&[0.0; 3], 2.01).len(), 9);
    }

    proptest! {
        #[test]
        fn pack_roundtrip(ix in -MAX_INDEX..=MAX_INDEX, iy in -MAX_INDEX..=MAX_INDEX, ih in -1000i64..1000) {
            prop_assert_eq!(unpack(pack([ix, iy, ih])), [ix, iy, ih]);
        }

        #[test]
        fn center_is_in_its_cell(ix in -5000i64..5000, iy in -5000i64..5000, ih in -19i64..=20) {
            let g = Grid::new(0.03, 0.05, Some(40)).unwrap();
            let k = pack([ix, iy, ih]);
            prop_assert_eq!(g.key(&g.center(k)), k);
        }

        #[test]
        fn wrap_angle_range(a in -100.0f64..100.0) {
            let w = wrap_angle(a);
            prop_assert!(w > -PI - 1e-12 && w <= PI + 1e-12);
            prop_assert!(((w - a) / (2.0 * PI)).round() * 2.0 * PI - (w - a) < 1e-9);
        }
    }
}
