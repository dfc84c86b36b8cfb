//! The policy network, and the only place in the crate that sees burn (the `fused` module holds
//! the plain-Rust implementation of the same network; `engine` picks one for training).
//!
//! `features -> Linear(hidden) -> ReLU -> Norm -> Linear(hidden) -> ReLU -> Norm -> Linear(A) ->
//! softmax`, with `Norm` either BatchNorm (the paper) or a per-sample LayerNorm (no running
//! statistics, so training and inference compute the same function). Everything crossing this
//! module's boundary is plain Rust: row-major `f32` slices in, row-major probabilities out, and
//! weights as named tensors ([`Weights`]).
//!
//! Weight layout: `l{i}.weight` is `[in, out]` (so a row of inputs times the matrix), `l{i}.bias`
//! `[out]`, `n{i}.gamma` / `n{i}.beta` `[hidden]`, and for BatchNorm the eval-mode statistics
//! `n{i}.running_mean` / `n{i}.running_var` `[hidden]` (PyTorch semantics: momentum 0.1, biased
//! batch variance to normalise, unbiased variance in the running estimate).

use burn::module::{Module, Param};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::activation::{relu, softmax};
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Normalisation after each hidden ReLU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Norm {
    /// BatchNorm as in the paper and the reference: batch statistics while training, running
    /// statistics at inference (the reference's train/inference mismatch, kept for fidelity).
    Batch,
    /// LayerNorm over the hidden features of each sample: no running statistics, so the trained
    /// function is exactly the deployed one.
    #[default]
    Layer,
}

pub(crate) const NORM_EPS: f64 = 1e-5;
pub(crate) const BN_MOMENTUM: f32 = 0.1;

/// Shape of the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct NetSpec {
    /// Input features (4 for cars, 2 for planar systems).
    pub inputs: usize,
    /// Hidden width (paper: 256).
    pub hidden: usize,
    /// Number of actions A.
    pub outputs: usize,
    /// Normalisation.
    pub norm: Norm,
}

/// Named plain tensors: `(name, shape, row-major data)`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Weights(pub Vec<(String, Vec<usize>, Vec<f32>)>);

impl Weights {
    /// The tensors a network of `spec` must have, with their shapes, in a fixed order.
    pub fn expected(spec: &NetSpec) -> Vec<(String, Vec<usize>)> {
        let h = spec.hidden;
        let mut v = vec![
            ("l1.weight".to_string(), vec![spec.inputs, h]),
            ("l1.bias".to_string(), vec![h]),
            ("n1.gamma".to_string(), vec![h]),
            ("n1.beta".to_string(), vec![h]),
            ("l2.weight".to_string(), vec![h, h]),
            ("l2.bias".to_string(), vec![h]),
            ("n2.gamma".to_string(), vec![h]),
            ("n2.beta".to_string(), vec![h]),
            ("l3.weight".to_string(), vec![h, spec.outputs]),
            ("l3.bias".to_string(), vec![spec.outputs]),
        ];
        if spec.norm == Norm::Batch {
            for i in 1..=2 {
                v.push((format!("n{i}.running_mean"), vec![h]));
                v.push((format!("n{i}.running_var"), vec![h]));
            }
        }
        v
    }

    /// PyTorch-style initialisation from `rng`: Linear weights and biases uniform in
    /// `+-1/sqrt(fan_in)` (Kaiming-uniform with a = sqrt 5), norm gamma 1, beta 0, running
    /// mean 0 and variance 1.
    pub fn init(spec: &NetSpec, rng: &mut impl Rng) -> Self {
        let mut out = Vec::new();
        for (name, shape) in Self::expected(spec) {
            let n: usize = shape.iter().product();
            let data = if name.starts_with('l') {
                let fan_in = if name == "l1.weight" || name == "l1.bias" {
                    spec.inputs
                } else {
                    spec.hidden
                };
                let b = 1.0 / (fan_in as f32).sqrt();
                (0..n).map(|_| rng.random_range(-b..b)).collect()
            } else if name.ends_with("gamma") || name.ends_with("running_var") {
                vec![1.0; n]
            } else {
                vec![0.0; n]
            };
            out.push((name, shape, data));
        }
        Weights(out)
    }

    /// Check names and shapes against `spec`; the message names the first mismatch.
    pub fn check(&self, spec: &NetSpec) -> std::result::Result<(), String> {
        let expected = Self::expected(spec);
        for (name, shape) in &expected {
            match self.0.iter().find(|(n, _, _)| n == name) {
                None => return Err(format!("tensor `{name}` is missing")),
                Some((_, s, d)) => {
                    if s != shape {
                        return Err(format!(
                            "tensor `{name}` has shape {s:?}, expected {shape:?}"
                        ));
                    }
                    if d.len() != shape.iter().product::<usize>() {
                        return Err(format!("tensor `{name}` has the wrong number of values"));
                    }
                }
            }
        }
        if self.0.len() != expected.len() {
            return Err(format!(
                "{} tensors, expected {}",
                self.0.len(),
                expected.len()
            ));
        }
        Ok(())
    }

    /// The data of tensor `name` (which [`Weights::check`] guaranteed).
    pub(crate) fn get(&self, name: &str) -> &[f32] {
        &self
            .0
            .iter()
            .find(|(n, _, _)| n == name)
            .unwrap_or_else(|| panic!("weights checked: {name} present"))
            .2
    }
}

#[derive(Module, Debug)]
struct Mlp {
    w1: Param<Tensor<2>>,
    b1: Param<Tensor<1>>,
    g1: Param<Tensor<1>>,
    e1: Param<Tensor<1>>,
    w2: Param<Tensor<2>>,
    b2: Param<Tensor<1>>,
    g2: Param<Tensor<1>>,
    e2: Param<Tensor<1>>,
    w3: Param<Tensor<2>>,
    b3: Param<Tensor<1>>,
}

/// How the normalisation layers evaluate.
enum Mode<'a> {
    /// LayerNorm (identical in training and inference).
    Layer,
    /// BatchNorm with the batch's statistics (training).
    BatchTrain,
    /// BatchNorm with running statistics `[(mean, var); 2]` (inference).
    BatchEval(&'a [(Vec<f32>, Vec<f32>); 2]),
}

fn t1(v: &[f32], device: &Device) -> Tensor<1> {
    Tensor::from_data(TensorData::new(v.to_vec(), [v.len()]), device)
}

fn t2(v: &[f32], rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v.to_vec(), [rows, cols]), device)
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().expect("f32 tensor")
}

impl Mlp {
    fn from_weights(spec: &NetSpec, w: &Weights, device: &Device) -> Self {
        let h = spec.hidden;
        let p1 = |name: &str| Param::from_tensor(t1(w.get(name), device));
        let p2 = |name: &str, r: usize, c: usize| Param::from_tensor(t2(w.get(name), r, c, device));
        Mlp {
            w1: p2("l1.weight", spec.inputs, h),
            b1: p1("l1.bias"),
            g1: p1("n1.gamma"),
            e1: p1("n1.beta"),
            w2: p2("l2.weight", h, h),
            b2: p1("l2.bias"),
            g2: p1("n2.gamma"),
            e2: p1("n2.beta"),
            w3: p2("l3.weight", h, spec.outputs),
            b3: p1("l3.bias"),
        }
    }

    /// Append this module's parameters to `out` (in [`Weights::expected`] order).
    fn weights(&self, spec: &NetSpec) -> Vec<(String, Vec<usize>, Vec<f32>)> {
        let h = spec.hidden;
        let a = spec.outputs;
        vec![
            (
                "l1.weight".into(),
                vec![spec.inputs, h],
                to_vec(self.w1.val()),
            ),
            ("l1.bias".into(), vec![h], to_vec(self.b1.val())),
            ("n1.gamma".into(), vec![h], to_vec(self.g1.val())),
            ("n1.beta".into(), vec![h], to_vec(self.e1.val())),
            ("l2.weight".into(), vec![h, h], to_vec(self.w2.val())),
            ("l2.bias".into(), vec![h], to_vec(self.b2.val())),
            ("n2.gamma".into(), vec![h], to_vec(self.g2.val())),
            ("n2.beta".into(), vec![h], to_vec(self.e2.val())),
            ("l3.weight".into(), vec![h, a], to_vec(self.w3.val())),
            ("l3.bias".into(), vec![a], to_vec(self.b3.val())),
        ]
    }

    /// Probabilities `[n, A]`, plus the batch statistics in `BatchTrain` mode.
    fn forward(
        &self,
        x: Tensor<2>,
        mode: &Mode,
    ) -> (Tensor<2>, Option<[(Tensor<2>, Tensor<2>); 2]>) {
        let device = x.device();
        let lin = |x: Tensor<2>, w: &Param<Tensor<2>>, b: &Param<Tensor<1>>| {
            x.matmul(w.val()) + b.val().unsqueeze_dim::<2>(0)
        };
        let mut stats = Vec::new();
        let mut norm = |h: Tensor<2>, g: &Param<Tensor<1>>, e: &Param<Tensor<1>>, i: usize| {
            let g = g.val().unsqueeze_dim::<2>(0);
            let e = e.val().unsqueeze_dim::<2>(0);
            let (mean, var) = match mode {
                Mode::Layer => {
                    let (var, mean) = h.clone().var_mean_bias(1);
                    (mean, var)
                }
                Mode::BatchTrain => {
                    let (var, mean) = h.clone().var_mean_bias(0);
                    stats.push((mean.clone().detach(), var.clone().detach()));
                    (mean, var)
                }
                Mode::BatchEval(rs) => (
                    t1(&rs[i].0, &device).unsqueeze_dim::<2>(0),
                    t1(&rs[i].1, &device).unsqueeze_dim::<2>(0),
                ),
            };
            (h - mean) / (var + NORM_EPS).sqrt() * g + e
        };
        let h = norm(relu(lin(x, &self.w1, &self.b1)), &self.g1, &self.e1, 0);
        let h = norm(relu(lin(h, &self.w2, &self.b2)), &self.g2, &self.e2, 1);
        let p = softmax(lin(h, &self.w3, &self.b3), 1);
        let stats = if stats.len() == 2 {
            let mut it = stats.into_iter();
            Some([it.next().expect("two"), it.next().expect("two")])
        } else {
            None
        };
        (p, stats)
    }
}

/// Run `f` on a dedicated one-thread rayon pool, so burn-flex's kernels stay single-threaded
/// (the rest of the crate parallelises around the network instead).
fn single_threaded<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    static POOL: std::sync::OnceLock<rayon::ThreadPool> = std::sync::OnceLock::new();
    POOL.get_or_init(|| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("a one-thread pool")
    })
    .install(f)
}

/// Inference-only network on the (single-threaded use of the) flex CPU backend.
pub(crate) struct Infer {
    spec: NetSpec,
    mlp: Mlp,
    running: Option<[(Vec<f32>, Vec<f32>); 2]>,
    device: Device,
}

impl std::fmt::Debug for Infer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Infer").field("spec", &self.spec).finish()
    }
}

fn running_of(spec: &NetSpec, w: &Weights) -> Option<[(Vec<f32>, Vec<f32>); 2]> {
    (spec.norm == Norm::Batch).then(|| {
        [1, 2].map(|i| {
            (
                w.get(&format!("n{i}.running_mean")).to_vec(),
                w.get(&format!("n{i}.running_var")).to_vec(),
            )
        })
    })
}

impl Infer {
    /// A network evaluating `w` (which must pass [`Weights::check`] for `spec`).
    pub fn new(spec: &NetSpec, w: &Weights) -> Self {
        let device = Device::flex();
        Self {
            spec: *spec,
            mlp: Mlp::from_weights(spec, w, &device),
            running: running_of(spec, w),
            device,
        }
    }

    /// Probabilities for `n` rows of `inputs` features (row-major), `n * A` values.
    pub fn probs(&self, x: &[f32], n: usize) -> Vec<f32> {
        if n == 0 {
            return Vec::new();
        }
        single_threaded(|| {
            let x = t2(x, n, self.spec.inputs, &self.device);
            let mode = match &self.running {
                Some(rs) => Mode::BatchEval(rs),
                None => Mode::Layer,
            };
            to_vec(self.mlp.forward(x, &mode).0)
        })
    }
}

/// A network under training with Adam on burn, driven by an externally computed gradient.
pub(crate) struct BurnTrainer {
    spec: NetSpec,
    mlp: Option<Mlp>,
    optim: ModuleOptimizer,
    lr: f64,
    running: Option<[(Vec<f32>, Vec<f32>); 2]>,
    device: Device,
}

impl BurnTrainer {
    /// Start from `w` with Adam (`lr`, `epsilon`, default betas, no weight decay).
    pub fn new(spec: &NetSpec, w: &Weights, lr: f64, epsilon: f64) -> Self {
        let device = Device::flex().autodiff();
        Self {
            spec: *spec,
            mlp: Some(Mlp::from_weights(spec, w, &device)),
            optim: AdamConfig::new().with_epsilon(epsilon as f32).init(),
            lr,
            running: running_of(spec, w),
            device,
        }
    }

    /// One optimisation step on a batch of `n` rows: the forward pass (training mode) gives the
    /// probabilities `pi` (`n * A`, row-major), `grad(pi)` returns dLoss/dpi of the same shape,
    /// and the backward pass runs on the surrogate `sum(pi * G)`, whose gradient with respect to
    /// the parameters is exactly dLoss/dtheta. Returns `pi`.
    pub fn step(
        &mut self,
        x: &[f32],
        n: usize,
        grad: impl FnOnce(&[f32]) -> Vec<f32> + Send,
    ) -> Vec<f32> {
        single_threaded(|| self.step_inner(x, n, grad))
    }

    fn step_inner(
        &mut self,
        x: &[f32],
        n: usize,
        grad: impl FnOnce(&[f32]) -> Vec<f32>,
    ) -> Vec<f32> {
        let mlp = self.mlp.take().expect("trainer holds its module");
        let xt = t2(x, n, self.spec.inputs, &self.device);
        let mode = if self.spec.norm == Norm::Batch {
            Mode::BatchTrain
        } else {
            Mode::Layer
        };
        let (p, stats) = mlp.forward(xt, &mode);
        let pv = to_vec(p.clone());
        let g = grad(&pv);
        assert_eq!(g.len(), pv.len(), "gradient shape");
        let gt = t2(&g, n, self.spec.outputs, &self.device);
        let loss = (p * gt).sum();
        let grads = GradientsParams::from_grads(loss.backward(), &mlp);
        self.mlp = Some(self.optim.step(self.lr, mlp, grads));
        if let (Some(stats), Some(running)) = (stats, self.running.as_mut()) {
            let unbias = if n > 1 {
                n as f32 / (n - 1) as f32
            } else {
                1.0
            };
            for ((mean, var), (rm, rv)) in stats.into_iter().zip(running.iter_mut()) {
                let (mean, var) = (to_vec(mean), to_vec(var));
                for j in 0..rm.len() {
                    rm[j] = (1.0 - BN_MOMENTUM) * rm[j] + BN_MOMENTUM * mean[j];
                    rv[j] = (1.0 - BN_MOMENTUM) * rv[j] + BN_MOMENTUM * var[j] * unbias;
                }
            }
        }
        pv
    }

    /// The current parameters (and running statistics) as plain tensors.
    pub fn weights(&self) -> Weights {
        let mut w = self
            .mlp
            .as_ref()
            .expect("trainer holds its module")
            .weights(&self.spec);
        if let Some(rs) = &self.running {
            for (i, (m, v)) in rs.iter().enumerate() {
                let h = self.spec.hidden;
                w.push((format!("n{}.running_mean", i + 1), vec![h], m.clone()));
                w.push((format!("n{}.running_var", i + 1), vec![h], v.clone()));
            }
        }
        Weights(w)
    }
}
