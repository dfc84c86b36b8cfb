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
/// Most heading bins a grid may have: the wrapped index `(-bins/2, bins/2]` must fit the key's
/// 21 bits, or different headings would share one cell key.
pub const MAX_HEADING_BINS: i64 = 2 * MAX_INDEX;

/// Largest cell size (m): a cell of a thousand kilometres already holds any workspace these
/// vehicles reach; larger values are typos or hostile input (found by `tools/fuzz-cli.py`:
/// `cell_y = 9223372036854775807` was accepted and put every state in one row of cells).
pub const MAX_CELL: f64 = 1e6;

/// A regular grid over `(x, y)` and, for 3-D systems, a wrapped heading.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// Cell size in x (m).
    pub cell_x: f64,
    /// Cell size in y (m).
    pub cell_y: f64,
    /// Number of heading bins over the full circle; `None` for planar systems.
    pub heading_bins: Option<u32>,
    /// Heading cell size `2 pi / bins` (0 for planar grids), cached for the hot path.
    cell_h: f64,
}

/// Round half to even without a libm call: adding and subtracting 1.5 * 2^52 rounds to the
/// nearest integer, ties to even, under the default floating-point rounding mode. Exact for
/// |x| < 2^51; larger values fall back to `round_ties_even`. (Baseline x86-64 has no SSE4.1
/// `roundsd`, so `f64::round_ties_even` compiles to a function call in the innermost loop.)
#[inline(always)]
pub fn round_half_even(x: f64) -> f64 {
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    if x.abs() < 2_251_799_813_685_248.0 {
        (x + MAGIC) - MAGIC
    } else {
        x.round_ties_even()
    }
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
            if v > MAX_CELL {
                return Err(Error::config(
                    format!("grid.{name}"),
                    format!("must be at most {MAX_CELL} m, got {v}"),
                ));
            }
        }
        if heading_bins == Some(0) {
            return Err(Error::config("grid.heading_bins", "must be at least 1"));
        }
        if let Some(n) = heading_bins {
            if n as i64 > MAX_HEADING_BINS {
                return Err(Error::config(
                    "grid.heading_bins",
                    format!(
                        "must be at most {MAX_HEADING_BINS} (the cell key holds 21 bits of \
                         heading index), got {n}"
                    ),
                ));
            }
        }
        Ok(Self {
            cell_x,
            cell_y,
            heading_bins,
            cell_h: heading_bins.map_or(0.0, |n| 2.0 * PI / n as f64),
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
        self.heading_bins.map(|_| self.cell_h)
    }

    /// Integer cell index of a state. Ties round half to even; the heading index is wrapped.
    #[inline]
    pub fn index(&self, s: &State) -> [i64; 3] {
        let ix = round_half_even(s[0] / self.cell_x) as i64;
        let iy = round_half_even(s[1] / self.cell_y) as i64;
        let ih = match self.heading_bins {
            Some(n) => wrap_index(round_half_even(s[2] / self.cell_h) as i64, n as i64),
            None => 0,
        };
        [ix, iy, ih]
    }

    /// Packed key of the cell containing `s`, or `None` if an index does not fit the key
    /// (|index| > [`MAX_INDEX`], or a non-finite state).
    #[inline]
    pub fn try_key(&self, s: &State) -> Option<CellKey> {
        let i = self.index(s);
        if i[0].abs() <= MAX_INDEX && i[1].abs() <= MAX_INDEX && s[2].is_finite() {
            Some(pack(i))
        } else {
            None
        }
    }

    /// Packed key of the cell containing `s`.
    #[inline]
    pub fn key(&self, s: &State) -> CellKey {
        pack(self.index(s))
    }

    /// Append the keys of `states` to `out`, skipping a key equal to the last one appended.
    /// Consecutive states with the same position (the bicycle's actions only change the
    /// heading) share the x/y part of the index. Returns `false` if a state is out of range.
    #[inline]
    pub fn push_keys(&self, states: &[State], out: &mut Vec<CellKey>) -> bool {
        let mut last_xy = [f64::NAN; 2];
        let mut xy_part = 0u64;
        for s in states {
            if s[0] != last_xy[0] || s[1] != last_xy[1] {
                let ix = round_half_even(s[0] / self.cell_x) as i64;
                let iy = round_half_even(s[1] / self.cell_y) as i64;
                if ix.abs() > MAX_INDEX || iy.abs() > MAX_INDEX {
                    return false;
                }
                xy_part = pack([ix, iy, 0]) & !MASK;
                last_xy = [s[0], s[1]];
            }
            let ih = match self.heading_bins {
                Some(n) => {
                    if !s[2].is_finite() {
                        return false;
                    }
                    wrap_index(round_half_even(s[2] / self.cell_h) as i64, n as i64)
                }
                None => 0,
            };
            let key = xy_part | (((ih + OFFSET) as u64) & MASK);
            if out.last() != Some(&key) {
                out.push(key);
            }
        }
        true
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
    // Headings are rarely more than a turn or two out of range: a few subtractions beat an
    // integer division in the innermost loop.
    if i.abs() <= 4 * n {
        let mut m = i;
        while 2 * m > n {
            m -= n;
        }
        while 2 * m <= -n {
            m += n;
        }
        return m;
    }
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
    fn cell_sizes_are_bounded() {
        assert!(Grid::new(MAX_CELL, 0.1, None).is_ok());
        let e = Grid::new(0.1, 9.223_372_036_854_776e18, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("grid.cell_y") && e.contains("at most"), "{e}");
    }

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
    fn rejects_heading_bins_beyond_the_key() {
        assert!(Grid::new(0.1, 0.1, Some(MAX_HEADING_BINS as u32)).is_ok());
        let e = Grid::new(0.1, 0.1, Some(4_000_000))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("grid.heading_bins") && e.contains("4000000"),
            "{e}"
        );
        assert!(Grid::new(0.1, 0.1, Some(u32::MAX)).is_err());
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
        fn magic_rounding_matches_std(x in -1e12f64..1e12, k in -100000i64..100000) {
            prop_assert_eq!(round_half_even(x), x.round_ties_even());
            let tie = k as f64 + 0.5;
            prop_assert_eq!(round_half_even(tie), tie.round_ties_even());
        }

        #[test]
        fn push_keys_matches_key(xs in proptest::collection::vec((-3.0f64..3.0, -3.0f64..3.0, -7.0f64..7.0), 1..40)) {
            let g = Grid::new(0.03, 0.05, Some(60)).unwrap();
            let states: Vec<State> = xs.iter().map(|&(x, y, h)| [x, y, h]).collect();
            // Repeat positions so the shared-xy path is exercised.
            let states: Vec<State> = states.iter().flat_map(|s| [*s, [s[0], s[1], s[2] + 0.3]]).collect();
            let mut got = Vec::new();
            prop_assert!(g.push_keys(&states, &mut got));
            let mut want: Vec<CellKey> = states.iter().map(|s| g.key(s)).collect();
            want.dedup();
            prop_assert_eq!(got, want);
        }

        #[test]
        fn wrap_index_matches_rem_euclid(i in -100_000i64..100_000, n in 1i64..400) {
            let m = i.rem_euclid(n);
            let want = if 2 * m > n { m - n } else { m };
            prop_assert_eq!(wrap_index(i, n), want);
        }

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
