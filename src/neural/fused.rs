//! The policy network of [`super::net`] in plain Rust: one fused forward and backward pass of
//! the `in -> H -> H -> A` MLP and the Adam update, on flat `f32` buffers that are allocated
//! once and reused from batch to batch. Same function, same weight layout ([`Weights`]), same
//! Adam formula as the burn trainer, so a model trained here is saved in the same safetensors
//! format and sampled by the same [`super::net::Infer`].
//!
//! Why not burn: on a batch of 64 states burn's autodiff graph, its per-operation tensor
//! allocations and its per-tensor Adam cost about 2-3 ms per step, several times the arithmetic
//! (about 15 M multiply-adds). The nine matrix products of a step use [`kernel`] (AVX2 + FMA
//! chosen at run time, plain-loop fallback; see there why it is hand-written); the few
//! element-wise passes around them (bias, ReLU, normalisation, softmax and their derivatives) are
//! plain loops that the compiler vectorises.
//!
//! Determinism: everything runs single-threaded in a fixed order, so a run is reproducible bit
//! for bit on the same CPU path; the AVX2 and the fallback kernels round differently and may
//! differ in the last bits.

use super::net::{NetSpec, Norm, Weights, BN_MOMENTUM, NORM_EPS};

/// The ten trained tensors in [`Weights::expected`] order, as ranges of the flat vector.
const W1: usize = 0;
const B1: usize = 1;
const G1: usize = 2;
const E1: usize = 3;
const W2: usize = 4;
const B2: usize = 5;
const G2: usize = 6;
const E2: usize = 7;
const W3: usize = 8;
const B3: usize = 9;

/// Offsets of the trained tensors in the flat parameter vector (one past the last at the end).
fn offsets(spec: &NetSpec) -> [usize; 11] {
    let (i, h, a) = (spec.inputs, spec.hidden, spec.outputs);
    let lens = [i * h, h, h, h, h * h, h, h, h, h * a, a];
    let mut o = [0; 11];
    for (k, l) in lens.iter().enumerate() {
        o[k + 1] = o[k] + l;
    }
    o
}

/// `dst[m x n] (+)= lhs[m x k] * rhs[k x n]`, with `dst` row-major and the operands given by
/// their row and column strides (a transposed operand is a stride swap; it is copied into
/// `tmp` as a contiguous row-major matrix first). Accumulates into `dst` when `acc`, else
/// overwrites it.
#[allow(clippy::too_many_arguments)]
fn matmul(
    (m, n, k): (usize, usize, usize),
    dst: &mut [f32],
    acc: bool,
    lhs: &[f32],
    (lhs_rs, lhs_cs): (usize, usize),
    rhs: &[f32],
    (rhs_rs, rhs_cs): (usize, usize),
    tmp: &mut Vec<f32>,
) {
    let dst = &mut dst[..m * n];
    if !acc {
        dst.fill(0.0);
    }
    if m == 0 || n == 0 || k == 0 {
        return;
    }
    let gather =
        |src: &[f32], rows: usize, cols: usize, rs: usize, cs: usize, out: &mut Vec<f32>| {
            out.clear();
            out.extend((0..rows).flat_map(|r| (0..cols).map(move |c| src[r * rs + c * cs])));
        };
    if lhs_cs == 1 && lhs_rs == k {
        if rhs_cs == 1 && rhs_rs == n {
            kernel::matmul(m, n, k, &lhs[..m * k], &rhs[..k * n], dst);
        } else {
            gather(rhs, k, n, rhs_rs, rhs_cs, tmp);
            kernel::matmul(m, n, k, &lhs[..m * k], tmp, dst);
        }
    } else {
        assert!(rhs_cs == 1 && rhs_rs == n, "at most one strided operand");
        gather(lhs, m, k, lhs_rs, lhs_cs, tmp);
        kernel::matmul(m, n, k, tmp, &rhs[..k * n], dst);
    }
}

/// The matrix product `c += a * b` of contiguous row-major matrices: a hand-written AVX2 + FMA
/// kernel chosen at run time (`std::arch` under `#[target_feature]`, so a default-target build
/// uses it on any CPU that has it), and a plain-loop fallback.
///
/// Why hand-written: the well-kept matmul crates that would do this (`gemm`, which burn-flex
/// uses, or `matrixmultiply`) cannot be added as direct dependencies here without changing
/// the feature set they are built with, which rebuilds burn-flex and its dependants (measured:
/// 25+ minutes on this shared 2-core machine); the shapes are fixed and small (B = 64 rows,
/// 256-wide), so a 4 x 16 register-blocked kernel is about 60 lines.
///
/// Each element of `c` is one chain of multiply-adds over `p = 0..k` in order (fused on the
/// AVX2 path, for every column block and the masked tail alike), so rows never depend on how
/// many rows are computed together; the fallback rounds separately and may differ in the last
/// bits.
pub(crate) mod kernel {
    /// `c[m x n] += a[m x k] * b[k x n]`.
    pub fn matmul(m: usize, n: usize, k: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
        assert!(
            a.len() >= m * k && b.len() >= k * n && c.len() >= m * n,
            "matmul shapes"
        );
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA (checked above) and the slices cover the
            // shapes (asserted above).
            unsafe { avx2::matmul(m, n, k, a, b, c) };
            return;
        }
        scalar(m, n, k, a, b, c);
    }

    /// The portable fallback (the compiler vectorises the inner loop with SSE2).
    pub fn scalar(m: usize, n: usize, k: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
        for i in 0..m {
            let row = &mut c[i * n..(i + 1) * n];
            for p in 0..k {
                let aip = a[i * k + p];
                for (o, &bv) in row.iter_mut().zip(&b[p * n..(p + 1) * n]) {
                    *o += aip * bv;
                }
            }
        }
    }

    /// The AVX2 + FMA kernel.
    #[cfg(target_arch = "x86_64")]
    pub mod avx2 {
        use std::arch::x86_64::*;

        /// `c += a * b` in tiles of up to 4 rows by 16, 8 or (masked) fewer columns.
        ///
        /// # Safety
        /// The CPU must have AVX2 and FMA; `a`, `b`, `c` must hold `m * k`, `k * n`, `m * n`
        /// values.
        #[target_feature(enable = "avx2,fma")]
        pub unsafe fn matmul(m: usize, n: usize, k: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
            let (a, b, c) = (a.as_ptr(), b.as_ptr(), c.as_mut_ptr());
            let mut i = 0;
            while i < m {
                let rows = (m - i).min(4);
                let (ai, ci) = (a.add(i * k), c.add(i * n));
                match rows {
                    4 => row_block::<4>(n, k, ai, b, ci),
                    3 => row_block::<3>(n, k, ai, b, ci),
                    2 => row_block::<2>(n, k, ai, b, ci),
                    _ => row_block::<1>(n, k, ai, b, ci),
                }
                i += rows;
            }
        }

        #[target_feature(enable = "avx2,fma")]
        #[inline]
        unsafe fn row_block<const R: usize>(
            n: usize,
            k: usize,
            a: *const f32,
            b: *const f32,
            c: *mut f32,
        ) {
            let zero = _mm256_setzero_si256();
            let mut j = 0;
            while j + 16 <= n {
                tile::<R, 2, false>(n, k, a, b.add(j), c.add(j), zero);
                j += 16;
            }
            if j + 8 <= n {
                tile::<R, 1, false>(n, k, a, b.add(j), c.add(j), zero);
                j += 8;
            }
            if j < n {
                let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
                let mask = _mm256_cmpgt_epi32(_mm256_set1_epi32((n - j) as i32), lanes);
                tile::<R, 1, true>(n, k, a, b.add(j), c.add(j), mask);
            }
        }

        /// Eight values at `p`, only the lanes of `mask` when `MASKED && last`.
        #[target_feature(enable = "avx2,fma")]
        #[inline]
        unsafe fn load<const MASKED: bool>(p: *const f32, last: bool, mask: __m256i) -> __m256 {
            if MASKED && last {
                _mm256_maskload_ps(p, mask)
            } else {
                _mm256_loadu_ps(p)
            }
        }

        /// `R` rows times `V` vectors of 8 columns at `c` (row stride `n`), the last vector
        /// masked when `MASKED`.
        #[target_feature(enable = "avx2,fma")]
        #[inline]
        unsafe fn tile<const R: usize, const V: usize, const MASKED: bool>(
            n: usize,
            k: usize,
            a: *const f32,
            b: *const f32,
            c: *mut f32,
            mask: __m256i,
        ) {
            let mut acc = [[_mm256_setzero_ps(); V]; R];
            for (r, row) in acc.iter_mut().enumerate() {
                for (v, x) in row.iter_mut().enumerate() {
                    *x = load::<MASKED>(c.add(r * n + 8 * v), v == V - 1, mask);
                }
            }
            for p in 0..k {
                let mut bv = [_mm256_setzero_ps(); V];
                for (v, x) in bv.iter_mut().enumerate() {
                    *x = load::<MASKED>(b.add(p * n + 8 * v), v == V - 1, mask);
                }
                for (r, row) in acc.iter_mut().enumerate() {
                    let av = _mm256_broadcast_ss(&*a.add(r * k + p));
                    for (x, &bx) in row.iter_mut().zip(&bv) {
                        *x = _mm256_fmadd_ps(av, bx, *x);
                    }
                }
            }
            for (r, row) in acc.iter().enumerate() {
                for (v, &x) in row.iter().enumerate() {
                    let p = c.add(r * n + 8 * v);
                    if MASKED && v == V - 1 {
                        _mm256_maskstore_ps(p, mask, x);
                    } else {
                        _mm256_storeu_ps(p, x);
                    }
                }
            }
        }
    }
}

/// How a normalisation layer evaluates.
#[derive(Clone, Copy)]
enum Mode<'a> {
    /// Per-sample LayerNorm.
    Layer,
    /// BatchNorm on the batch's own statistics (training).
    BatchTrain,
    /// BatchNorm on running statistics `(mean, var)` (inference).
    BatchEval(&'a (Vec<f32>, Vec<f32>)),
}

/// Activations of one layer kept for the backward pass.
#[derive(Default, Debug, Clone)]
struct Layer {
    /// Pre-activation `z = x W + b` (`n x H`); its sign is the ReLU mask.
    z: Vec<f32>,
    /// Normalised ReLU output `y` (before the affine `gamma`, `beta`).
    y: Vec<f32>,
    /// `y * gamma + beta`: the next layer's input.
    out: Vec<f32>,
    /// `1 / sqrt(var + eps)`: per row (LayerNorm) or per column (BatchNorm).
    inv: Vec<f32>,
    /// Batch means and biased variances (BatchNorm training only), for the running statistics.
    stats: (Vec<f32>, Vec<f32>),
}

/// Every buffer of one forward and backward pass.
#[derive(Default, Debug, Clone)]
struct Scratch {
    l1: Layer,
    l2: Layer,
    /// Logits, then probabilities (`n x A`).
    p: Vec<f32>,
    /// Gradient buffers of the backward pass.
    dz3: Vec<f32>,
    dh: Vec<f32>,
    dz: Vec<f32>,
    /// A transposed operand.
    tmp: Vec<f32>,
}

/// `z = x W + b`, `x` being `n x fan_in`, into `z` (`n x fan_out`).
fn linear(
    x: &[f32],
    n: usize,
    fan_in: usize,
    (w, b): (&[f32], &[f32]),
    z: &mut Vec<f32>,
    tmp: &mut Vec<f32>,
) {
    let fan_out = b.len();
    z.clear();
    for _ in 0..n {
        z.extend_from_slice(b);
    }
    matmul(
        (n, fan_out, fan_in),
        z,
        true,
        x,
        (fan_in, 1),
        w,
        (fan_out, 1),
        tmp,
    );
}

/// ReLU of `l.z`, normalised (`mode`) into `l.y`, and `l.out = l.y * gamma + beta`.
fn relu_norm(l: &mut Layer, n: usize, gamma: &[f32], beta: &[f32], mode: Mode) {
    let h = gamma.len();
    let eps = NORM_EPS as f32;
    l.y.clear();
    l.y.extend(l.z.iter().map(|&z| z.max(0.0)));
    match mode {
        Mode::Layer => {
            l.inv.clear();
            for row in l.y.chunks_exact_mut(h) {
                let mean = row.iter().sum::<f32>() / h as f32;
                let var = row.iter().map(|&a| (a - mean) * (a - mean)).sum::<f32>() / h as f32;
                let sd = (var + eps).sqrt();
                for a in row.iter_mut() {
                    *a = (*a - mean) / sd;
                }
                l.inv.push(1.0 / sd);
            }
        }
        Mode::BatchTrain | Mode::BatchEval(_) => {
            let (mean, var) = match mode {
                Mode::BatchEval(rs) => (rs.0.clone(), rs.1.clone()),
                _ => {
                    let mut mean = vec![0.0f32; h];
                    for row in l.y.chunks_exact(h) {
                        for (m, &a) in mean.iter_mut().zip(row) {
                            *m += a;
                        }
                    }
                    mean.iter_mut().for_each(|m| *m /= n as f32);
                    let mut var = vec![0.0f32; h];
                    for row in l.y.chunks_exact(h) {
                        for ((v, &a), &m) in var.iter_mut().zip(row).zip(&mean) {
                            *v += (a - m) * (a - m);
                        }
                    }
                    var.iter_mut().for_each(|v| *v /= n as f32);
                    (mean, var)
                }
            };
            let sd: Vec<f32> = var.iter().map(|&v| (v + eps).sqrt()).collect();
            for row in l.y.chunks_exact_mut(h) {
                for ((a, &m), &s) in row.iter_mut().zip(&mean).zip(&sd) {
                    *a = (*a - m) / s;
                }
            }
            l.inv.clear();
            l.inv.extend(sd.iter().map(|&s| 1.0 / s));
            l.stats = (mean, var);
        }
    }
    l.out.clear();
    for row in l.y.chunks_exact(h) {
        l.out.extend(
            row.iter()
                .zip(gamma)
                .zip(beta)
                .map(|((&y, &g), &e)| y * g + e),
        );
    }
}

/// Row-wise softmax in place.
fn softmax_rows(p: &mut [f32], a: usize) {
    for row in p.chunks_exact_mut(a) {
        let max = row.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
        let mut s = 0.0f32;
        for v in row.iter_mut() {
            *v = (*v - max).exp();
            s += *v;
        }
        for v in row.iter_mut() {
            *v /= s;
        }
    }
}

/// The MLP on flat parameters (the trained tensors of [`Weights`] in their order), plus the
/// BatchNorm running statistics.
#[derive(Debug, Clone)]
pub(crate) struct FusedNet {
    spec: NetSpec,
    params: Vec<f32>,
    off: [usize; 11],
    running: Option<[(Vec<f32>, Vec<f32>); 2]>,
}

impl FusedNet {
    /// The network of `w` (which must pass [`Weights::check`] for `spec`).
    pub fn new(spec: &NetSpec, w: &Weights) -> Self {
        let off = offsets(spec);
        let mut params = Vec::with_capacity(off[10]);
        for (name, _) in Weights::expected(spec).iter().take(10) {
            params.extend_from_slice(w.get(name));
        }
        assert_eq!(params.len(), off[10], "weights checked against the spec");
        let running = (spec.norm == Norm::Batch).then(|| {
            [1, 2].map(|i| {
                (
                    w.get(&format!("n{i}.running_mean")).to_vec(),
                    w.get(&format!("n{i}.running_var")).to_vec(),
                )
            })
        });
        Self {
            spec: *spec,
            params,
            off,
            running,
        }
    }

    fn t(&self, i: usize) -> &[f32] {
        &self.params[self.off[i]..self.off[i + 1]]
    }

    /// The parameters and running statistics as named tensors ([`Weights::expected`] order).
    pub fn weights(&self) -> Weights {
        let mut out: Vec<(String, Vec<usize>, Vec<f32>)> = Weights::expected(&self.spec)
            .into_iter()
            .take(10)
            .enumerate()
            .map(|(i, (name, shape))| (name, shape, self.t(i).to_vec()))
            .collect();
        if let Some(rs) = &self.running {
            let h = self.spec.hidden;
            for (i, (m, v)) in rs.iter().enumerate() {
                out.push((format!("n{}.running_mean", i + 1), vec![h], m.clone()));
                out.push((format!("n{}.running_var", i + 1), vec![h], v.clone()));
            }
        }
        Weights(out)
    }

    /// Forward pass of `n` rows of `x` into `s` (probabilities in `s.p`).
    fn forward(&self, x: &[f32], n: usize, s: &mut Scratch, train: bool) {
        let (i, h, a) = (self.spec.inputs, self.spec.hidden, self.spec.outputs);
        let mode = |l: usize| match (&self.running, train) {
            (None, _) => Mode::Layer,
            (Some(_), true) => Mode::BatchTrain,
            (Some(rs), false) => Mode::BatchEval(&rs[l]),
        };
        linear(x, n, i, (self.t(W1), self.t(B1)), &mut s.l1.z, &mut s.tmp);
        relu_norm(&mut s.l1, n, self.t(G1), self.t(E1), mode(0));
        linear(
            &s.l1.out,
            n,
            h,
            (self.t(W2), self.t(B2)),
            &mut s.l2.z,
            &mut s.tmp,
        );
        relu_norm(&mut s.l2, n, self.t(G2), self.t(E2), mode(1));
        linear(
            &s.l2.out,
            n,
            h,
            (self.t(W3), self.t(B3)),
            &mut s.p,
            &mut s.tmp,
        );
        softmax_rows(&mut s.p, a);
    }

    /// Probabilities for `n` rows of `x` (inference: BatchNorm on running statistics), `n * A`
    /// values. Rows are independent, so they are evaluated in parallel chunks.
    pub fn probs(&self, x: &[f32], n: usize) -> Vec<f32> {
        use rayon::prelude::*;
        const CHUNK: usize = 512;
        let (i, a) = (self.spec.inputs, self.spec.outputs);
        assert_eq!(x.len(), n * i, "feature rows");
        let mut out = vec![0.0f32; n * a];
        out.par_chunks_mut(CHUNK * a)
            .zip(x.par_chunks(CHUNK * i))
            .for_each_init(Scratch::default, |s, (o, x)| {
                self.forward(x, x.len() / i, s, false);
                o.copy_from_slice(&s.p);
            });
        out
    }

    /// Gradient of `sum(pi * g)` with respect to the parameters into `grad`, after
    /// [`Self::forward`] in training mode filled `s`.
    fn backward(&self, x: &[f32], n: usize, g: &[f32], s: &mut Scratch, grad: &mut [f32]) {
        let (inp, h, a) = (self.spec.inputs, self.spec.hidden, self.spec.outputs);
        let off = self.off;
        grad.iter_mut().for_each(|v| *v = 0.0);
        // Softmax: dz3 = p * (g - sum_j p_j g_j) per row.
        s.dz3.clear();
        for (p, g) in s.p.chunks_exact(a).zip(g.chunks_exact(a)) {
            let dot: f32 = p.iter().zip(g).map(|(&p, &g)| p * g).sum();
            s.dz3.extend(p.iter().zip(g).map(|(&p, &g)| p * (g - dot)));
        }
        // Layer 3: dW3 = out2^T dz3, db3 = colsum dz3, d(out2) = dz3 W3^T.
        let (gw, rest) = grad[off[W3]..off[B3 + 1]].split_at_mut(h * a);
        matmul(
            (h, a, n),
            gw,
            false,
            &s.l2.out,
            (1, h),
            &s.dz3,
            (a, 1),
            &mut s.tmp,
        );
        col_sum(&s.dz3, a, rest);
        s.dh.resize(n * h, 0.0);
        matmul(
            (n, h, a),
            &mut s.dh,
            false,
            &s.dz3,
            (a, 1),
            self.t(W3),
            (1, a),
            &mut s.tmp,
        );
        // Norm 2 and ReLU 2 back to dz2.
        let (gg, ge) = grad[off[G2]..off[E2 + 1]].split_at_mut(h);
        self.norm_backward(&s.l2, n, self.t(G2), &s.dh, gg, ge, &mut s.dz);
        // Layer 2.
        let (gw, gb) = grad[off[W2]..off[B2 + 1]].split_at_mut(h * h);
        matmul(
            (h, h, n),
            gw,
            false,
            &s.l1.out,
            (1, h),
            &s.dz,
            (h, 1),
            &mut s.tmp,
        );
        col_sum(&s.dz, h, gb);
        matmul(
            (n, h, h),
            &mut s.dh,
            false,
            &s.dz,
            (h, 1),
            self.t(W2),
            (1, h),
            &mut s.tmp,
        );
        // Norm 1 and ReLU 1.
        let (gg, ge) = grad[off[G1]..off[E1 + 1]].split_at_mut(h);
        self.norm_backward(&s.l1, n, self.t(G1), &s.dh, gg, ge, &mut s.dz);
        // Layer 1 (its input gradient is not needed).
        let (gw, gb) = grad[off[W1]..off[B1 + 1]].split_at_mut(inp * h);
        matmul(
            (inp, h, n),
            gw,
            false,
            x,
            (1, inp),
            &s.dz,
            (h, 1),
            &mut s.tmp,
        );
        col_sum(&s.dz, h, gb);
    }

    /// Back through `out = y * gamma + beta`, the normalisation and the ReLU: gradients of
    /// gamma and beta into `gg` / `ge`, and dLoss/dz into `dz`, from `dout` = dLoss/d(out).
    #[allow(clippy::too_many_arguments)]
    fn norm_backward(
        &self,
        l: &Layer,
        n: usize,
        gamma: &[f32],
        dout: &[f32],
        gg: &mut [f32],
        ge: &mut [f32],
        dz: &mut Vec<f32>,
    ) {
        let h = gamma.len();
        for (d, y) in dout.chunks_exact(h).zip(l.y.chunks_exact(h)) {
            for j in 0..h {
                gg[j] += d[j] * y[j];
                ge[j] += d[j];
            }
        }
        // dy = dout * gamma; dx = inv * (dy - mean(dy) - y * mean(dy * y)) over the normalised
        // axis (the row for LayerNorm, the batch for BatchNorm).
        dz.clear();
        dz.extend(
            dout.chunks_exact(h)
                .flat_map(|d| d.iter().zip(gamma).map(|(&d, &g)| d * g)),
        );
        if self.running.is_none() {
            for ((dy, y), &inv) in dz.chunks_exact_mut(h).zip(l.y.chunks_exact(h)).zip(&l.inv) {
                let m1 = dy.iter().sum::<f32>() / h as f32;
                let m2 = dy.iter().zip(y).map(|(&d, &y)| d * y).sum::<f32>() / h as f32;
                for (d, &y) in dy.iter_mut().zip(y) {
                    *d = inv * (*d - m1 - y * m2);
                }
            }
        } else {
            let mut m1 = vec![0.0f32; h];
            let mut m2 = vec![0.0f32; h];
            for (dy, y) in dz.chunks_exact(h).zip(l.y.chunks_exact(h)) {
                for j in 0..h {
                    m1[j] += dy[j];
                    m2[j] += dy[j] * y[j];
                }
            }
            let nf = n as f32;
            for (dy, y) in dz.chunks_exact_mut(h).zip(l.y.chunks_exact(h)) {
                for j in 0..h {
                    dy[j] = l.inv[j] * (dy[j] - m1[j] / nf - y[j] * m2[j] / nf);
                }
            }
        }
        // ReLU: no gradient where z <= 0.
        for (d, &z) in dz.iter_mut().zip(&l.z) {
            if z <= 0.0 {
                *d = 0.0;
            }
        }
    }
}

/// Column sums of a row-major `rows x cols` matrix into `out` (overwritten).
fn col_sum(m: &[f32], cols: usize, out: &mut [f32]) {
    out.iter_mut().for_each(|v| *v = 0.0);
    for row in m.chunks_exact(cols) {
        for (o, &v) in out.iter_mut().zip(row) {
            *o += v;
        }
    }
}

/// [`FusedNet`] under training with Adam (burn's formula: default betas 0.9 / 0.999, the
/// epsilon scaled by the second bias correction), driven by an externally computed dLoss/dpi.
#[derive(Debug, Clone)]
pub(crate) struct FusedTrainer {
    net: FusedNet,
    scratch: Scratch,
    grad: Vec<f32>,
    m: Vec<f32>,
    v: Vec<f32>,
    time: i32,
    lr: f32,
    epsilon: f32,
}

impl FusedTrainer {
    /// Start from `w` with Adam (`lr`, `epsilon`).
    pub fn new(spec: &NetSpec, w: &Weights, lr: f64, epsilon: f64) -> Self {
        let net = FusedNet::new(spec, w);
        let n = net.params.len();
        Self {
            net,
            scratch: Scratch::default(),
            grad: vec![0.0; n],
            m: vec![0.0; n],
            v: vec![0.0; n],
            time: 0,
            lr: lr as f32,
            epsilon: epsilon as f32,
        }
    }

    /// Forward pass in training mode, `pi = probs`, then the parameter gradient of
    /// `sum(pi * grad(pi))` into `self.grad` (no update). Returns `pi`.
    fn gradient(&mut self, x: &[f32], n: usize, grad: impl FnOnce(&[f32]) -> Vec<f32>) -> Vec<f32> {
        assert_eq!(x.len(), n * self.net.spec.inputs, "feature rows");
        self.net.forward(x, n, &mut self.scratch, true);
        let pv = self.scratch.p.clone();
        let g = grad(&pv);
        assert_eq!(g.len(), pv.len(), "gradient shape");
        self.net
            .backward(x, n, &g, &mut self.scratch, &mut self.grad);
        pv
    }

    /// One optimisation step on a batch of `n` rows, as [`super::net::Trainer::step`]: the
    /// forward pass gives `pi`, `grad(pi)` returns dLoss/dpi, the backward pass and Adam update
    /// the parameters (and the BatchNorm running statistics). Returns `pi`.
    pub fn step(&mut self, x: &[f32], n: usize, grad: impl FnOnce(&[f32]) -> Vec<f32>) -> Vec<f32> {
        let pv = self.gradient(x, n, grad);
        self.time += 1;
        let (b1, b2) = (0.9f32, 0.999f32);
        let bc2 = (1.0 - b2.powi(self.time)).sqrt();
        let factor = bc2 / (1.0 - b1.powi(self.time));
        let eps = self.epsilon * bc2;
        let lr = self.lr;
        for (((p, &g), m), v) in self
            .net
            .params
            .iter_mut()
            .zip(&self.grad)
            .zip(self.m.iter_mut())
            .zip(self.v.iter_mut())
        {
            *m = *m * b1 + g * (1.0 - b1);
            *v = *v * b2 + g * g * (1.0 - b2);
            *p -= *m * factor / (v.sqrt() + eps) * lr;
        }
        if let Some(running) = self.net.running.as_mut() {
            let unbias = if n > 1 {
                n as f32 / (n - 1) as f32
            } else {
                1.0
            };
            for (l, (rm, rv)) in [&self.scratch.l1, &self.scratch.l2]
                .into_iter()
                .zip(running.iter_mut())
            {
                let (mean, var) = &l.stats;
                for j in 0..rm.len() {
                    rm[j] = (1.0 - BN_MOMENTUM) * rm[j] + BN_MOMENTUM * mean[j];
                    rv[j] = (1.0 - BN_MOMENTUM) * rv[j] + BN_MOMENTUM * var[j] * unbias;
                }
            }
        }
        pv
    }

    /// The network as trained so far.
    pub fn net(&self) -> &FusedNet {
        &self.net
    }
}

#[cfg(test)]
mod tests {
    use super::super::net::{BurnTrainer, Infer};
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn spec(norm: Norm, hidden: usize, outputs: usize) -> NetSpec {
        NetSpec {
            inputs: 4,
            hidden,
            outputs,
            norm,
        }
    }

    fn batch(n: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
        (0..n * 4).map(|_| rng.random_range(-1.5f32..1.5)).collect()
    }

    /// A fixed dLoss/dpi that depends on pi (as the entropy gradient does).
    fn upstream(pi: &[f32]) -> Vec<f32> {
        pi.iter()
            .enumerate()
            .map(|(j, &p)| ((j % 7) as f32 - 3.0) * 0.3 + (p + 1e-3).ln() * 0.1)
            .collect()
    }

    /// The analytic gradient against central differences of `sum(pi * G)` (G held fixed), in
    /// f64 from the f32 forward pass, for every tensor of both norms.
    #[test]
    fn gradient_matches_finite_differences() {
        for norm in [Norm::Layer, Norm::Batch] {
            let sp = spec(norm, 12, 5);
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            let mut w = Weights::init(&sp, &mut rng);
            // Non-trivial gamma and beta.
            for (name, _, d) in w.0.iter_mut() {
                if name.ends_with("gamma") || name.ends_with("beta") {
                    d.iter_mut()
                        .for_each(|v| *v += rng.random_range(-0.3f32..0.3));
                }
            }
            let n = 6;
            let x = batch(n, &mut rng);
            let mut t = FusedTrainer::new(&sp, &w, 1e-3, 1e-8);
            let pi = t.gradient(&x, n, upstream);
            let g = upstream(&pi);
            let analytic = t.grad.clone();
            let loss = |params: &[f32]| {
                let mut net = t.net.clone();
                net.params.copy_from_slice(params);
                let mut s = Scratch::default();
                net.forward(&x, n, &mut s, true);
                s.p.iter()
                    .zip(&g)
                    .map(|(&p, &g)| p as f64 * g as f64)
                    .sum::<f64>()
            };
            let base = t.net.params.clone();
            let scale = analytic.iter().fold(0.0f32, |m, v| m.max(v.abs())) as f64;
            let mut checked = 0;
            for tensor in 0..10 {
                let (lo, hi) = (t.net.off[tensor], t.net.off[tensor + 1]);
                for idx in (lo..hi).step_by(((hi - lo) / 6).max(1)) {
                    // Central differences at two step sizes: a ReLU kink inside one of them
                    // spoils only that one.
                    let fd = |h: f32| {
                        let mut up = base.clone();
                        up[idx] += h;
                        let mut dn = base.clone();
                        dn[idx] -= h;
                        (loss(&up) - loss(&dn)) / (2.0 * h as f64)
                    };
                    let an = analytic[idx] as f64;
                    let ok = |fd: f64| (fd - an).abs() <= 2e-3 * scale + 2e-2 * an.abs();
                    let (f1, f2) = (fd(1e-2), fd(2e-3));
                    assert!(
                        ok(f1) || ok(f2),
                        "{norm:?} tensor {tensor} index {idx}: fd {f1} / {f2} analytic {an}"
                    );
                    checked += 1;
                }
            }
            assert!(checked > 50);
        }
    }

    /// Same start, same batches: the fused trainer follows burn's. With `lr = epsilon = 1e4`
    /// Adam's first step moves each weight by `g / (1 + |g| / 1e4)`, so the update exposes the
    /// gradient itself; with the paper's Adam the weights and probabilities stay together over
    /// many steps.
    #[test]
    fn follows_the_burn_trainer() {
        for norm in [Norm::Layer, Norm::Batch] {
            let sp = spec(norm, 32, 9);
            let mut rng = ChaCha8Rng::seed_from_u64(11);
            let w0 = Weights::init(&sp, &mut rng);
            let batches: Vec<Vec<f32>> = (0..30).map(|_| batch(16, &mut rng)).collect();
            // Gradient, through one big step.
            let mut burn = BurnTrainer::new(&sp, &w0, 1e4, 1e4);
            let mut fused = FusedTrainer::new(&sp, &w0, 1e4, 1e4);
            let pb = burn.step(&batches[0], 16, upstream);
            let pf = fused.step(&batches[0], 16, upstream);
            let dp = pb
                .iter()
                .zip(&pf)
                .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
            assert!(dp < 1e-6, "{norm:?} first probabilities differ by {dp}");
            let (wb, wf) = (burn.weights(), fused.net().weights());
            for ((name, _, b), (_, _, f)) in wb.0.iter().zip(&wf.0) {
                let start = w0.get(name);
                let scale = b
                    .iter()
                    .zip(start)
                    .fold(0.0f32, |m, (b, s)| m.max((b - s).abs()));
                let d = b
                    .iter()
                    .zip(f)
                    .fold(0.0f32, |m, (a, c)| m.max((a - c).abs()));
                assert!(
                    d <= 1e-3 * scale + 1e-6,
                    "{norm:?} {name}: update differs by {d} (update size {scale})"
                );
            }
            // Many ordinary Adam steps.
            let mut burn = BurnTrainer::new(&sp, &w0, 1e-3, 1e-8);
            let mut fused = FusedTrainer::new(&sp, &w0, 1e-3, 1e-8);
            for b in &batches {
                burn.step(b, 16, upstream);
                fused.step(b, 16, upstream);
            }
            let (wb, wf) = (burn.weights(), fused.net().weights());
            for ((name, _, b), (_, _, f)) in wb.0.iter().zip(&wf.0) {
                // Under BatchNorm a hidden bias feeds units whose ReLU is open for the whole
                // batch, and BatchNorm removes any shift of them: their gradient is rounding
                // noise, which Adam scales up to steps of about lr in either direction. Those
                // biases (and the running means they shift) may drift apart by about lr per
                // step; the function they compute must not, which the check below tests.
                // The running means follow those biases.
                let drifts = (name.ends_with(".bias") && name != "l3.bias")
                    || name.ends_with(".running_mean");
                let tol = if norm == Norm::Batch && drifts {
                    1e-3 * 30.0
                } else {
                    2e-4
                };
                let d = b
                    .iter()
                    .zip(f)
                    .fold(0.0f32, |m, (a, c)| m.max((a - c).abs()));
                assert!(
                    d < tol,
                    "{norm:?} {name}: weights differ by {d} after 30 steps"
                );
            }
            let probe = batch(40, &mut rng);
            let pb = Infer::new(&sp, &wb).probs(&probe, 40);
            let pf = FusedNet::new(&sp, &wf).probs(&probe, 40);
            let pf_burn = Infer::new(&sp, &wf).probs(&probe, 40);
            // BatchNorm evaluates with the running statistics, which carry the drift above.
            let tol = if norm == Norm::Batch { 1e-3 } else { 1e-4 };
            for (name, other) in [("fused net", &pf), ("burn on fused weights", &pf_burn)] {
                let d = pb
                    .iter()
                    .zip(other)
                    .fold(0.0f32, |m, (a, c)| m.max((a - c).abs()));
                assert!(d < tol, "{norm:?} {name}: probabilities differ by {d}");
            }
        }
    }

    /// The AVX2 kernel (where the CPU has it) and the fallback against an f64 reference, on
    /// shapes with every kind of row and column remainder.
    #[test]
    fn matmul_kernels_match_a_reference() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for &(m, n, k) in &[
            (1, 1, 1),
            (3, 5, 2),
            (4, 16, 7),
            (7, 45, 13),
            (64, 256, 4),
            (9, 23, 64),
        ] {
            let a: Vec<f32> = (0..m * k).map(|_| rng.random_range(-1.0f32..1.0)).collect();
            let b: Vec<f32> = (0..k * n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
            let c0: Vec<f32> = (0..m * n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
            let want: Vec<f64> = (0..m * n)
                .map(|ij| {
                    let (i, j) = (ij / n, ij % n);
                    c0[ij] as f64
                        + (0..k)
                            .map(|p| a[i * k + p] as f64 * b[p * n + j] as f64)
                            .sum::<f64>()
                })
                .collect();
            let mut fast = c0.clone();
            kernel::matmul(m, n, k, &a, &b, &mut fast);
            let mut slow = c0.clone();
            kernel::scalar(m, n, k, &a, &b, &mut slow);
            for (name, got) in [("dispatched", &fast), ("scalar", &slow)] {
                let err = got
                    .iter()
                    .zip(&want)
                    .fold(0.0f64, |e, (&g, &w)| e.max((g as f64 - w).abs()));
                assert!(err < 1e-5 * k as f64, "{name} {m}x{n}x{k}: error {err}");
            }
            // Rows do not depend on their neighbours: the last row alone gives the same bits.
            let mut last = c0[(m - 1) * n..].to_vec();
            kernel::matmul(1, n, k, &a[(m - 1) * k..], &b, &mut last);
            assert_eq!(&fast[(m - 1) * n..], &last[..]);
        }
    }

    /// Training is deterministic, and chunked parallel inference equals one whole-batch pass.
    #[test]
    fn deterministic_and_chunk_independent() {
        let sp = spec(Norm::Layer, 16, 5);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let w0 = Weights::init(&sp, &mut rng);
        let xs: Vec<Vec<f32>> = (0..5).map(|_| batch(8, &mut rng)).collect();
        let run = || {
            let mut t = FusedTrainer::new(&sp, &w0, 1e-3, 1e-8);
            for x in &xs {
                t.step(x, 8, upstream);
            }
            t.net().weights()
        };
        assert_eq!(run(), run());
        let net = FusedNet::new(&sp, &run());
        let n = 1500;
        let x = batch(n, &mut rng);
        let all = net.probs(&x, n);
        let mut s = Scratch::default();
        net.forward(&x[..4 * 700], 700, &mut s, false);
        let d = all[..700 * 5]
            .iter()
            .zip(&s.p)
            .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(d < 1e-6, "chunked inference differs by {d}");
        assert_eq!(all, net.probs(&x, n));
        for row in all.chunks(5) {
            assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        }
    }
}
