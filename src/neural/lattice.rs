//! Lattice (particle-mesh) soft assignment, [`super::Assignment::Grid`].
//!
//! The representatives of L_{k+1} are cell centres, so they lie on the level-set lattice
//! `(ix * cell_x, iy * cell_y, ih * cell_heading)`. This module works on a lattice `refine` times
//! finer per dimension, covering L_{k+1}'s bounding box plus the kernel cutoff (heading periodic):
//!
//! - **deposit**: every next state `y` spreads its mass `pi(a|s)` over the 8 surrounding nodes
//!   (4 for planar systems) with trilinear (cloud-in-cell) weights `w_n(y)`;
//! - **counts**: `c_r = sum_n K(n, r) D_n`, the deposit field `D` convolved with the kernel
//!   tabulated on lattice offsets (truncated at the cutoff), computed by FFT and read at the
//!   representatives' nodes;
//! - **gradient**: with `g_r = dL/dc_r`, `dL/dpi(a|s) = sum_n w_n(y) F_n` where
//!   `F = K * sum_r g_r delta_r` (K is symmetric), again one FFT convolution; so the gradient is
//!   the exact gradient of the lattice approximation of the loss.
//!
//! The approximation replaces `K(y, r)` by the trilinear interpolant, in `y`, of `K(n, r)` over
//! the nodes `n` around `y`; for representatives on nodes this is exact when `y` is a node and
//! its error is largest near the kernel's cusp (`beta * node spacing` = 0.6 at the paper grid,
//! refine 1). The convolutions run only at *refreshes*; between refreshes a batch costs one
//! deposit and one interpolation (`O(B A)`), and its gradient uses the field of the last
//! refresh. A refresh happens on the level's first batch, whenever the mass deposited since the
//! last refresh exceeds `refresh_fraction` of the level's total (so refreshes thin out
//! geometrically as counts settle), every `refresh_every` batches if set, and at the end of the
//! level (so the logged loss is that of the final counts).
//!
//! For [`Objective::Mass`] every next state's kernel row is normalised by
//! `S(y) = sum_r K(y, r)`, itself interpolated from the field `K * sum_r delta_r` (computed once
//! per level); next states outside L_{k+1} deposit nothing.
//!
//! Measured error against the dense assignment (one whole level, see the tests in `train`):
//! at the paper grid (L_3) refine 1/1 gives the loss within 2.7e-5 relative, the counts within
//! 3.7 % on average (24 % at the worst, low-count edge cells) and the gradient within 3.5 % (L2);
//! refine 3/6 gives 0.10 % / 0.52 % / 0.34 %. Speed at the paper grid: about 3 ms per batch
//! (deposit, interpolation, network step) plus 26 refreshes per level of up to 0.6 s (3.1 M
//! lattice values at L_15), against 66-135 ms per batch for the sparse k-d tree assignment.

use super::assign::{Counts, Objective};
use crate::dynamics::State;
use crate::error::{Error, Result};
use crate::grid::{unpack, wrap_index, CellKey, Grid};
use rayon::prelude::*;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};
use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};
use std::sync::Arc;

/// Precision of the FFTs. Single precision halves the memory traffic and doubles the SIMD
/// width of the transforms (the refreshes take about half the time of f64); the deposit and
/// the counts stay f64, and the convolution's relative error (about 1e-6 of the largest value)
/// is far below the trilinear interpolation's.
type F = f32;

/// Nodes of one next state's stencil: flat lattice indices and trilinear weights (unused
/// entries have weight 0). `None` for states off the lattice (farther than the cutoff from
/// every representative).
pub(crate) type Stencil = Option<([u32; 8], [f32; 8])>;

/// When to refresh the lattice counts and gradient field.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Refresh {
    /// Refresh when the mass deposited since the last refresh exceeds this fraction of the
    /// level's total so far.
    pub fraction: f64,
    /// Also refresh every this many batches (0: never by count).
    pub every: usize,
}

/// Smallest `n' >= n` whose prime factors are 2, 3 and 5 (fast FFT lengths).
fn smooth_len(n: usize) -> usize {
    let mut m = n.max(1);
    loop {
        let mut r = m;
        for p in [2, 3, 5] {
            while r.is_multiple_of(p) {
                r /= p;
            }
        }
        if r == 1 {
            return m;
        }
        m += 1;
    }
}

/// Forward and inverse plans of one axis.
struct AxisFft {
    fwd: Arc<dyn Fft<F>>,
    inv: Arc<dyn Fft<F>>,
}

impl AxisFft {
    fn new(planner: &mut FftPlanner<F>, n: usize) -> Self {
        Self {
            fwd: planner.plan_fft_forward(n),
            inv: planner.plan_fft_inverse(n),
        }
    }
}

/// Real-input plans of the heading axis (the innermost): a real line of `n` values has
/// `n / 2 + 1` independent coefficients, so the two outer axes transform half the data.
struct RealAxis {
    fwd: Arc<dyn RealToComplex<F>>,
    inv: Arc<dyn ComplexToReal<F>>,
}

impl RealAxis {
    fn new(n: usize) -> Self {
        let mut planner = RealFftPlanner::<F>::new();
        Self {
            fwd: planner.plan_fft_forward(n),
            inv: planner.plan_fft_inverse(n),
        }
    }

    /// Coefficients per line.
    fn half(&self) -> usize {
        self.fwd.len() / 2 + 1
    }

    /// Real lines of `real` (each `n` long) to their half spectra in `out`, in parallel.
    fn forward(&self, real: &mut [F], out: &mut [Complex<F>]) {
        let (n, c) = (self.fwd.len(), self.half());
        if n == 1 {
            out.par_iter_mut()
                .zip(real.par_iter())
                .for_each(|(o, &r)| *o = Complex::new(r, 0.0));
            return;
        }
        let lines = (65_536 / n).max(1);
        real.par_chunks_mut(lines * n)
            .zip(out.par_chunks_mut(lines * c))
            .for_each(|(r, o)| {
                let mut scratch = self.fwd.make_scratch_vec();
                for (r, o) in r.chunks_exact_mut(n).zip(o.chunks_exact_mut(c)) {
                    self.fwd
                        .process_with_scratch(r, o, &mut scratch)
                        .expect("buffer sizes match the plan");
                }
            });
    }

    /// Half spectra of `spec` back to real lines in `out` (unnormalised); `spec` is scratch.
    fn inverse(&self, spec: &mut [Complex<F>], out: &mut [F]) {
        let (n, c) = (self.inv.len(), self.half());
        if n == 1 {
            out.par_iter_mut()
                .zip(spec.par_iter())
                .for_each(|(o, s)| *o = s.re);
            return;
        }
        let lines = (65_536 / n).max(1);
        spec.par_chunks_mut(lines * c)
            .zip(out.par_chunks_mut(lines * n))
            .for_each(|(s, o)| {
                let mut scratch = self.inv.make_scratch_vec();
                for (s, o) in s.chunks_exact_mut(c).zip(o.chunks_exact_mut(n)) {
                    // The spectrum of a real line has real end points; rounding leaves tiny
                    // imaginary parts there, which the real output drops.
                    s[0].im = 0.0;
                    if n % 2 == 0 {
                        s[c - 1].im = 0.0;
                    }
                    self.inv
                        .process_with_scratch(s, o, &mut scratch)
                        .expect("buffer sizes match the plan");
                }
            });
    }
}

/// In-place FFT of every contiguous line of `fft.len()` values in `data`, in parallel.
fn lines(fft: &Arc<dyn Fft<F>>, data: &mut [Complex<F>]) {
    let n = fft.len();
    if n == 1 {
        return;
    }
    // Chunks of whole lines, about 64k values each.
    let per = (65_536 / n).max(1) * n;
    data.par_chunks_mut(per).for_each(|chunk| {
        let mut scratch = vec![Complex::default(); fft.get_inplace_scratch_len()];
        fft.process_with_scratch(chunk, &mut scratch);
    });
}

/// Node spacing, origin, nodes in use and FFT extent of a lattice (see [`Lattice::new`]).
struct Shape {
    h: [f64; 3],
    lo: [i64; 2],
    n: [usize; 3],
    size: [usize; 3],
    reach: [i64; 2],
}

impl Shape {
    fn new(
        grid: &Grid,
        idx: &[[i64; 3]],
        refine: usize,
        refine_heading: usize,
        cutoff: f64,
    ) -> Self {
        let r = refine as i64;
        let h = [
            grid.cell_x / refine as f64,
            grid.cell_y / refine as f64,
            grid.cell_heading()
                .map_or(0.0, |c| c / refine_heading as f64),
        ];
        let nh = grid.heading_bins.map_or(1, |b| b as usize * refine_heading);
        let min = |d: usize| idx.iter().map(|i| i[d]).min().unwrap_or(0) * r;
        let max = |d: usize| idx.iter().map(|i| i[d]).max().unwrap_or(0) * r;
        // Kernel reach in nodes per axis; states farther than the cutoff from every
        // representative in x or y have no counted pair, so a margin of reach + 1 nodes holds
        // every stencil that matters.
        let reach = [
            (cutoff / h[0]).floor() as i64,
            (cutoff / h[1]).floor() as i64,
        ];
        let lo = [min(0) - reach[0] - 1, min(1) - reach[1] - 1];
        let n = [
            (max(0) + reach[0] + 2 - lo[0]) as usize,
            (max(1) + reach[1] + 2 - lo[1]) as usize,
            nh,
        ];
        // Linear (not circular) convolution over the nodes in use.
        let size = [
            smooth_len(n[0] + reach[0] as usize + 1),
            smooth_len(n[1] + reach[1] as usize + 1),
            nh,
        ];
        Self {
            h,
            lo,
            n,
            size,
            reach,
        }
    }
}

/// The `(refine, refine_heading)` for the lattice of `keys`: starting from the given values,
/// refine (by one more node per cell) whichever axis has the coarser node spacing in kernel
/// units (x/y in metres, heading as the chord `~ angle`), as long as the lattice still holds at
/// most `budget` values (0: no refinement).
pub(crate) fn adaptive_refine(
    grid: &Grid,
    keys: &[CellKey],
    refine: usize,
    refine_heading: usize,
    cutoff: f64,
    budget: usize,
) -> (usize, usize) {
    let idx: Vec<[i64; 3]> = keys.iter().map(|&k| unpack(k)).collect();
    let total = |r: (usize, usize)| {
        let s = Shape::new(grid, &idx, r.0, r.1, cutoff);
        s.size.iter().product::<usize>()
    };
    let mut cur = (refine, refine_heading);
    while budget > 0 && cur.0 < 64 && cur.1 < 64 {
        let hx = grid.cell_x.max(grid.cell_y) / cur.0 as f64;
        let hh = grid.cell_heading().map_or(0.0, |c| c / cur.1 as f64);
        let next = if hh > hx {
            (cur.0, cur.1 + 1)
        } else {
            (cur.0 + 1, cur.1)
        };
        if total(next) > budget {
            break;
        }
        cur = next;
    }
    cur
}

/// The lattice of one level set, its kernel spectrum and FFT plans.
pub(crate) struct Lattice {
    /// 2 (planar) or 3.
    dims: usize,
    /// Node spacing (x, y, heading).
    h: [f64; 3],
    /// Fine node index of lattice node 0 in x and y.
    lo: [i64; 2],
    /// Nodes in use (x, y, heading); heading is periodic with `n[2]` nodes.
    n: [usize; 3],
    /// FFT extents (x, y padded against wrap-around; heading = `n[2]`).
    size: [usize; 3],
    /// Flat index (layout `[x][y][h]` over `size`) of every representative's node.
    reps: Vec<u32>,
    /// Real kernel spectrum (the kernel is even), layout `[y][hc][x]` with `hc = size[2] / 2
    /// + 1` heading coefficients, including `1/N`.
    kernel_hat: Vec<F>,
    /// Complex plans of the x and y axes.
    axes: [AxisFft; 2],
    /// Real plans of the heading axis.
    heading: RealAxis,
}

impl Lattice {
    /// The lattice of the representatives `keys` (cell keys of `grid`), `refine` nodes per cell
    /// in x and y and `refine_heading` in heading, for the kernel `exp(-beta d)` truncated at
    /// `cutoff`.
    pub fn new(
        grid: &Grid,
        keys: &[CellKey],
        refine: usize,
        refine_heading: usize,
        beta: f64,
        cutoff: f64,
    ) -> Result<Self> {
        if refine == 0 {
            return Err(Error::config("refine", "must be at least 1"));
        }
        if refine_heading == 0 {
            return Err(Error::config("refine_heading", "must be at least 1"));
        }
        let rh = refine_heading as i64;
        if keys.is_empty() {
            return Err(Error::Input("lattice of an empty level set".into()));
        }
        let dims = grid.dims();
        let r = refine as i64;
        let idx: Vec<[i64; 3]> = keys.iter().map(|&k| unpack(k)).collect();
        let Shape {
            h,
            lo,
            n,
            size,
            reach,
        } = Shape::new(grid, &idx, refine, refine_heading, cutoff);
        let nh = n[2];
        let total = size[0] * size[1] * size[2];
        if total >= u32::MAX as usize / 2 {
            return Err(Error::config(
                "refine",
                format!("lattice of {total} nodes is too large"),
            ));
        }
        let flat = |x: usize, y: usize, t: usize| (x * size[1] + y) * size[2] + t;
        let reps = idx
            .iter()
            .map(|i| {
                let t = if dims == 3 {
                    (i[2] * rh).rem_euclid(nh as i64) as usize
                } else {
                    0
                };
                flat((i[0] * r - lo[0]) as usize, (i[1] * r - lo[1]) as usize, t) as u32
            })
            .collect();
        let mut planner = FftPlanner::new();
        let axes = [
            AxisFft::new(&mut planner, size[0]),
            AxisFft::new(&mut planner, size[1]),
        ];
        let heading = RealAxis::new(size[2]);
        let mut lat = Self {
            dims,
            h,
            lo,
            n,
            size,
            reps,
            kernel_hat: Vec::new(),
            axes,
            heading,
        };
        // The kernel on periodic offsets.
        let mut k: Vec<F> = vec![0.0; total];
        for ox in -reach[0]..=reach[0] {
            for oy in -reach[1]..=reach[1] {
                for ot in 0..nh {
                    let dx = ox as f64 * h[0];
                    let dy = oy as f64 * h[1];
                    let chord = if dims == 3 {
                        2.0 * (0.5 * ot as f64 * h[2]).sin()
                    } else {
                        0.0
                    };
                    let d = (dx * dx + dy * dy + chord * chord).sqrt();
                    if d < cutoff {
                        let x = ox.rem_euclid(size[0] as i64) as usize;
                        let y = oy.rem_euclid(size[1] as i64) as usize;
                        k[flat(x, y, ot)] = (-beta * d).exp() as F;
                    }
                }
            }
        }
        let mut buf = Buffers::default();
        lat.forward(&mut k, &mut buf);
        let scale = 1.0 / total as f64;
        lat.kernel_hat = buf.a.iter().map(|c| (c.re as f64 * scale) as F).collect();
        Ok(lat)
    }

    /// Number of lattice values (FFT extent).
    pub fn total(&self) -> usize {
        self.size.iter().product()
    }

    /// Number of representatives.
    pub fn reps(&self) -> usize {
        self.reps.len()
    }

    /// Trilinear stencil of state `s`.
    #[inline]
    pub fn stencil(&self, s: &State) -> Stencil {
        let u = s[0] / self.h[0] - self.lo[0] as f64;
        let v = s[1] / self.h[1] - self.lo[1] as f64;
        if !(u.is_finite() && v.is_finite()) {
            return None;
        }
        let (iu, iv) = (u.floor(), v.floor());
        if iu < 0.0 || iv < 0.0 || iu + 1.0 >= self.n[0] as f64 || iv + 1.0 >= self.n[1] as f64 {
            return None;
        }
        let (fu, fv) = ((u - iu) as f32, (v - iv) as f32);
        let (iu, iv) = (iu as usize, iv as usize);
        let (sy, sh) = (self.size[2], self.size[1] * self.size[2]);
        let base = iu * sh + iv * sy;
        let mut idx = [0u32; 8];
        let mut w = [0f32; 8];
        let xy = [
            (0, (1.0 - fu) * (1.0 - fv)),
            (sy, (1.0 - fu) * fv),
            (sh, fu * (1.0 - fv)),
            (sh + sy, fu * fv),
        ];
        if self.dims == 3 {
            let t = s[2] / self.h[2];
            if !t.is_finite() {
                return None;
            }
            let it = t.floor();
            let ft = (t - it) as f32;
            let nh = self.n[2] as i64;
            let t0 = wrap_index(it as i64, nh).rem_euclid(nh) as usize;
            let t1 = (t0 + 1) % self.n[2];
            for (q, &(o, wxy)) in xy.iter().enumerate() {
                idx[2 * q] = (base + o + t0) as u32;
                w[2 * q] = wxy * (1.0 - ft);
                idx[2 * q + 1] = (base + o + t1) as u32;
                w[2 * q + 1] = wxy * ft;
            }
        } else {
            for (q, &(o, wxy)) in xy.iter().enumerate() {
                idx[q] = (base + o) as u32;
                w[q] = wxy;
            }
        }
        Some((idx, w))
    }

    /// Complex values of the half spectrum (`size[0] * size[1] * (size[2] / 2 + 1)`).
    fn spectrum_len(&self) -> usize {
        self.size[0] * self.size[1] * self.heading.half()
    }

    /// 3-D forward FFT of the real `real` (layout `[x][y][h]`, used as scratch) into `buf.a`
    /// (half spectrum, layout `[y][hc][x]`).
    fn forward(&self, real: &mut [F], buf: &mut Buffers) {
        let [sx, sy, _] = self.size;
        let hc = self.heading.half();
        let m = self.spectrum_len();
        buf.a.resize(m, Complex::default());
        buf.b.resize(m, Complex::default());
        self.heading.forward(real, &mut buf.a); // [x][y][hc]
        transpose::transpose(&buf.a, &mut buf.b, hc, sx * sy); // [hc][x][y]
        lines(&self.axes[1].fwd, &mut buf.b);
        transpose::transpose(&buf.b, &mut buf.a, sy, hc * sx); // [y][hc][x]
        lines(&self.axes[0].fwd, &mut buf.a);
    }

    /// 3-D inverse FFT (unnormalised) of the half spectrum `buf.a` (layout `[y][hc][x]`,
    /// consumed) into the real `out` (layout `[x][y][h]`).
    fn inverse(&self, buf: &mut Buffers, out: &mut [F]) {
        let [sx, sy, _] = self.size;
        let hc = self.heading.half();
        lines(&self.axes[0].inv, &mut buf.a);
        transpose::transpose(&buf.a, &mut buf.b, hc * sx, sy); // [hc][x][y]
        lines(&self.axes[1].inv, &mut buf.b);
        transpose::transpose(&buf.b, &mut buf.a, sx * sy, hc); // [x][y][hc]
        self.heading.inverse(&mut buf.a, out);
    }

    /// `K * input` on the lattice (layout `[x][y][h]`), written to `out`.
    pub fn convolve(&self, input: &[f64], out: &mut [f64], buf: &mut Buffers) {
        let mut real = std::mem::take(&mut buf.r);
        real.clear();
        real.extend(input.iter().map(|&v| v as F));
        self.forward(&mut real, buf);
        buf.a
            .par_iter_mut()
            .zip(self.kernel_hat.par_iter())
            .for_each(|(c, &k)| *c *= k);
        self.inverse(buf, &mut real);
        out.par_iter_mut()
            .zip(real.par_iter())
            .for_each(|(o, &r)| *o = r as f64);
        buf.r = real;
    }
}

/// FFT scratch of one lattice: the half spectrum twice and the real values.
#[derive(Default)]
pub(crate) struct Buffers {
    a: Vec<Complex<F>>,
    b: Vec<Complex<F>>,
    r: Vec<F>,
}

/// Counts and gradient field of one level on its lattice.
pub(crate) struct GridCounts {
    lattice: Lattice,
    /// Accumulated deposit `D` (all batches of the level so far).
    deposit: Vec<f64>,
    /// Gradient field `F` of the last refresh.
    field: Vec<f64>,
    /// `S = K * sum_r delta_r` for [`Objective::Mass`] (empty otherwise).
    norm: Vec<f64>,
    /// Counts at the representatives as of the last refresh.
    pub counts: Counts,
    loss: f64,
    since: f64,
    total: f64,
    batches_since: usize,
    dirty: bool,
    schedule: Refresh,
    /// Number of refreshes so far.
    pub refreshes: usize,
    /// Seconds spent in refreshes so far.
    pub refresh_seconds: f64,
    buf: Buffers,
    scratch: Vec<f64>,
}

impl GridCounts {
    /// Empty counts on `lattice` with loss weight `weight`.
    pub fn new(lattice: Lattice, weight: f64, objective: Objective, schedule: Refresh) -> Self {
        let total = lattice.total();
        let mut g = Self {
            counts: Counts::new(lattice.reps(), weight, objective),
            deposit: vec![0.0; total],
            field: vec![0.0; total],
            norm: Vec::new(),
            loss: 0.0,
            since: 0.0,
            total: 0.0,
            batches_since: 0,
            dirty: false,
            schedule,
            refreshes: 0,
            refresh_seconds: 0.0,
            buf: Buffers::default(),
            scratch: vec![0.0; total],
            lattice,
        };
        if objective == Objective::Mass {
            let mut ind = vec![0.0; total];
            for &r in &g.lattice.reps {
                ind[r as usize] = 1.0;
            }
            let mut norm = vec![0.0; total];
            g.lattice.convolve(&ind, &mut norm, &mut g.buf);
            g.norm = norm;
        }
        g
    }

    /// The lattice.
    pub fn lattice(&self) -> &Lattice {
        &self.lattice
    }

    #[inline]
    fn interp(field: &[f64], st: &([u32; 8], [f32; 8])) -> f64 {
        st.0.iter()
            .zip(&st.1)
            .map(|(&i, &w)| w as f64 * field[i as usize])
            .sum()
    }

    /// Per-row scale of the deposit: 1 for the paper objective; `1 / S(y)` for rows inside
    /// L_{k+1} under [`Objective::Mass`], 0 outside.
    pub fn row_scales(&self, stencils: &[Stencil], inside: &[bool]) -> Vec<f64> {
        stencils
            .iter()
            .enumerate()
            .map(|(j, st)| match st {
                None => 0.0,
                Some(st) if self.counts.objective == Objective::Mass => {
                    let s = Self::interp(&self.norm, st);
                    if inside.get(j).copied().unwrap_or(false) && s > 0.0 {
                        1.0 / s
                    } else {
                        0.0
                    }
                }
                Some(_) => 1.0,
            })
            .collect()
    }

    /// Deposit the batch (`pi` per row, `stencils` and `scales` from [`Self::row_scales`]),
    /// refresh if the schedule says so, and return the loss (as of the last refresh) and
    /// dLoss/dpi per row.
    pub fn accumulate(
        &mut self,
        pi: &[f32],
        stencils: &[Stencil],
        scales: &[f64],
        states: usize,
    ) -> (f64, Vec<f32>) {
        self.counts.states += states as f64;
        let mut mass = 0.0;
        for ((&p, st), &sc) in pi.iter().zip(stencils).zip(scales) {
            if let Some((idx, w)) = st {
                let m = p as f64 * sc;
                if m == 0.0 {
                    continue;
                }
                mass += m;
                for (&i, &w) in idx.iter().zip(w) {
                    self.deposit[i as usize] += m * w as f64;
                }
            }
        }
        self.since += mass;
        self.total += mass;
        self.batches_since += 1;
        self.dirty = true;
        let due = self.refreshes == 0
            || self.since > self.schedule.fraction * self.total
            || (self.schedule.every > 0 && self.batches_since >= self.schedule.every);
        if due {
            self.refresh();
        }
        let g = stencils
            .iter()
            .zip(scales)
            .map(|(st, &sc)| match st {
                Some(st) if sc != 0.0 => (sc * Self::interp(&self.field, st)) as f32,
                _ => 0.0,
            })
            .collect();
        (self.loss, g)
    }

    /// Recompute the counts, the loss and the gradient field from the deposit.
    pub fn refresh(&mut self) {
        let t0 = std::time::Instant::now();
        self.lattice
            .convolve(&self.deposit, &mut self.scratch, &mut self.buf);
        for (c, &r) in self.counts.c.iter_mut().zip(&self.lattice.reps) {
            *c = self.scratch[r as usize].max(0.0);
        }
        let (loss, g) = self.counts.loss_and_grad();
        self.loss = loss;
        self.scratch.iter_mut().for_each(|v| *v = 0.0);
        for (&gr, &r) in g.iter().zip(&self.lattice.reps) {
            self.scratch[r as usize] = gr;
        }
        let mut field = std::mem::take(&mut self.field);
        self.lattice
            .convolve(&self.scratch, &mut field, &mut self.buf);
        self.field = field;
        self.since = 0.0;
        self.batches_since = 0;
        self.dirty = false;
        self.refreshes += 1;
        self.refresh_seconds += t0.elapsed().as_secs_f64();
    }

    /// Refresh if anything was deposited since the last refresh, and return the loss.
    pub fn finish(&mut self) -> f64 {
        if self.dirty {
            self.refresh();
        }
        self.loss
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::pack;

    #[test]
    fn smooth_lengths() {
        assert_eq!(smooth_len(7), 8);
        assert_eq!(smooth_len(61), 64);
        assert_eq!(smooth_len(91), 96);
        assert_eq!(smooth_len(1), 1);
    }

    /// A state on a node deposits on that node only, and the lattice counts are the kernel
    /// between nodes (exact up to the single-precision FFT's rounding, about 1e-7 of the peak).
    #[test]
    fn on_node_counts_are_exact() {
        let grid = Grid::new(0.1, 0.1, Some(40)).unwrap();
        let keys: Vec<CellKey> = {
            let mut k: Vec<CellKey> = (0..5)
                .flat_map(|x| (-2..3).flat_map(move |y| (-3..4).map(move |h| pack([x, y, h]))))
                .collect();
            k.sort();
            k
        };
        let lat = Lattice::new(&grid, &keys, 1, 1, 20.0, 0.5).unwrap();
        let mut gc = GridCounts::new(
            lat,
            1.0,
            Objective::Paper,
            Refresh {
                fraction: 0.0,
                every: 0,
            },
        );
        let y: State = [0.2, 0.1, 2.0 * std::f64::consts::PI / 40.0];
        let st = vec![gc.lattice().stencil(&y)];
        let sc = gc.row_scales(&st, &[]);
        gc.accumulate(&[1.0], &st, &sc, 1);
        for (i, &k) in keys.iter().enumerate() {
            let c = grid.center(k);
            let dh = c[2] - y[2];
            let d =
                ((c[0] - y[0]).powi(2) + (c[1] - y[1]).powi(2) + (2.0 * (dh / 2.0).sin()).powi(2))
                    .sqrt();
            let want = if d < 0.5 { (-20.0 * d).exp() } else { 0.0 };
            assert!(
                (gc.counts.c[i] - want).abs() < 1e-6,
                "{i}: {} vs {want}",
                gc.counts.c[i]
            );
        }
    }

    /// The FFT convolution (real heading transform, f32) equals the direct sum over kernel
    /// offsets on the nodes in use, for odd and even heading counts.
    #[test]
    fn convolution_matches_the_direct_sum() {
        for bins in [9u32, 8] {
            let grid = Grid::new(0.1, 0.1, Some(bins)).unwrap();
            let keys: Vec<CellKey> = {
                let mut k: Vec<CellKey> = (0..3)
                    .flat_map(|x| (0..3).flat_map(move |y| (0..2).map(move |h| pack([x, y, h]))))
                    .collect();
                k.sort();
                k
            };
            let lat = Lattice::new(&grid, &keys, 1, 1, 20.0, 0.5).unwrap();
            let [_, sy, sh] = lat.size;
            let [nx, ny, nh] = lat.n;
            let flat = |x: usize, y: usize, t: usize| (x * sy + y) * sh + t;
            let mut input = vec![0.0; lat.total()];
            for x in 0..nx {
                for y in 0..ny {
                    for t in 0..nh {
                        input[flat(x, y, t)] = ((x * 7 + y * 13 + t * 3) % 11) as f64 / 11.0;
                    }
                }
            }
            let mut out = vec![0.0; lat.total()];
            lat.convolve(&input, &mut out, &mut Buffers::default());
            let [rx, ry] = lat_reach(&lat);
            let kernel = |ox: i64, oy: i64, ot: usize| {
                let dx = ox as f64 * lat.h[0];
                let dy = oy as f64 * lat.h[1];
                let chord = 2.0 * (0.5 * ot as f64 * lat.h[2]).sin();
                let d = (dx * dx + dy * dy + chord * chord).sqrt();
                if d < 0.5 {
                    (-20.0 * d).exp()
                } else {
                    0.0
                }
            };
            let mut worst: f64 = 0.0;
            for x in 0..nx {
                for y in 0..ny {
                    for t in 0..nh {
                        let mut want = 0.0;
                        for ox in -rx..=rx {
                            for oy in -ry..=ry {
                                let (xi, yi) = (x as i64 - ox, y as i64 - oy);
                                if xi < 0 || yi < 0 || xi >= nx as i64 || yi >= ny as i64 {
                                    continue;
                                }
                                for ot in 0..nh {
                                    let ti = (t + nh - ot) % nh;
                                    want += kernel(ox, oy, ot)
                                        * input[flat(xi as usize, yi as usize, ti)];
                                }
                            }
                        }
                        worst = worst.max((out[flat(x, y, t)] - want).abs() / want.max(1.0));
                    }
                }
            }
            assert!(worst < 1e-5, "{bins} bins: worst error {worst}");
        }
    }

    /// Kernel reach in nodes (x, y) of `lat`, as [`Shape::new`] sets it.
    fn lat_reach(lat: &Lattice) -> [i64; 2] {
        [
            (0.5 / lat.h[0]).floor() as i64,
            (0.5 / lat.h[1]).floor() as i64,
        ]
    }

    #[test]
    fn adaptive_refine_fills_the_budget() {
        let grid = Grid::new(0.1, 0.1, Some(40)).unwrap();
        let keys = vec![pack([0, 0, 0]), pack([3, 2, 1])];
        let nodes = |r: (usize, usize)| {
            Lattice::new(&grid, &keys, r.0, r.1, 20.0, 0.5)
                .unwrap()
                .total()
        };
        assert_eq!(adaptive_refine(&grid, &keys, 1, 2, 0.5, 0), (1, 2));
        let one = nodes((1, 2));
        assert_eq!(adaptive_refine(&grid, &keys, 1, 2, 0.5, one), (1, 2));
        // Heading (0.157 rad bins) is refined before x/y (0.1 m cells).
        let r = adaptive_refine(&grid, &keys, 1, 1, 0.5, 200_000);
        assert!(r.1 >= 2 && r.1 >= r.0, "{r:?}");
        assert!(nodes(r) <= 200_000);
        assert!(nodes((r.0 + 1, r.1)) > 200_000 || nodes((r.0, r.1 + 1)) > 200_000);
    }

    #[test]
    fn bad_refine_is_a_config_error() {
        let grid = Grid::new(0.1, 0.1, None).unwrap();
        assert!(matches!(
            Lattice::new(&grid, &[pack([0, 0, 0])], 0, 1, 20.0, 0.5),
            Err(Error::Config { .. })
        ));
    }
}
