//! A trained policy: weights plus everything needed to use them, stored as safetensors.
//!
//! File layout: a standard safetensors file of `f32` tensors (names and shapes in
//! [`super::net`]'s module docs) whose `__metadata__` string map holds
//!
//! | key | value |
//! |---|---|
//! | `format` | `cuniform-neural-policy` |
//! | `format_version` | [`MODEL_FORMAT_VERSION`] as decimal text |
//! | `system` | the system config (dynamics, level-set actions, dt, horizon, grid) as TOML |
//! | `meta` | [`ModelMeta`] as JSON (policy actions, trained horizon, beta, seed, ...) |
//! | `content_hash` | FNV-1a 64 of `system`, `meta` and every tensor (see [`content_hash`]) |
//!
//! Any tool that reads safetensors can read the weights; loading through [`Model::load`] checks
//! the format, the version, the metadata, every tensor's name and shape, that every weight is
//! finite, that the policy's actions lie within the system's action bounds and that the content
//! hash matches (a file without one is refused: re-save it with [`Model::save`]), and
//! [`Model::load_for`] also checks that the model was trained for the requested dynamics.

use super::net::{NetSpec, Norm, Weights};
use super::TrainConfig;
use crate::config::{System, SystemConfig};
use crate::error::{Error, Result};
use crate::fileio::write_atomic;
use safetensors::tensor::{Dtype, TensorView};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;

/// Version of the model file layout; files of another version are rejected.
pub const MODEL_FORMAT_VERSION: u32 = 1;
const FORMAT: &str = "cuniform-neural-policy";

/// Everything about a model except its weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelMeta {
    /// The policy's angles in internal units (radians for steering).
    pub actions: Vec<f64>,
    /// The speeds (m/s) when speed is a control: the policy's `A` actions are then
    /// `actions x speeds`, angle-major. Empty (and absent from the file) at constant speed.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub speeds: Vec<f64>,
    /// Step length the policy was trained for (s).
    pub dt: f64,
    /// Number of level-set transitions the training data covered (T of L_0..L_T).
    pub trained_steps: usize,
    /// Hidden width.
    pub hidden: usize,
    /// Input features (4: `[x, y, cos, sin]`; 2: `[x, y]`).
    pub inputs: usize,
    /// Normalisation layers.
    pub norm: Norm,
    /// Whether the first action is drawn uniformly (L_0 -> L_1 was not trained, as in the
    /// reference).
    pub uniform_first: bool,
    /// The training configuration (beta, cutoff, seed, epochs, ...).
    pub train: TrainConfig,
    /// Epoch whose weights were kept (best total loss).
    pub best_epoch: usize,
}

/// A trained Neural C-Uniform policy.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// The system the model was trained on (dynamics, grid, level-set actions, dt).
    pub system: SystemConfig,
    /// Policy metadata.
    pub meta: ModelMeta,
    pub(crate) weights: Weights,
}

impl Model {
    pub(crate) fn spec(&self) -> NetSpec {
        NetSpec {
            inputs: self.meta.inputs,
            hidden: self.meta.hidden,
            outputs: self.action_count(),
            norm: self.meta.norm,
        }
    }

    /// Number of actions A (angles times speeds when speed is a control).
    pub fn action_count(&self) -> usize {
        self.meta.actions.len() * self.meta.speeds.len().max(1)
    }

    /// The weights as `(name, shape, row-major values)`.
    pub fn tensors(&self) -> &[(String, Vec<usize>, Vec<f32>)] {
        &self.weights.0
    }

    /// Serialise to safetensors bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut meta = HashMap::new();
        meta.insert("format".to_string(), FORMAT.to_string());
        meta.insert(
            "format_version".to_string(),
            MODEL_FORMAT_VERSION.to_string(),
        );
        let meta_json = serde_json::to_string(&self.meta).expect("metadata serialises");
        let system_toml = self.system.to_toml();
        let hash = content_hash(
            &system_toml,
            &meta_json,
            self.weights
                .0
                .iter()
                .map(|(n, s, d)| (n.as_str(), s.as_slice(), d.as_slice())),
        );
        meta.insert("system".to_string(), system_toml);
        meta.insert("meta".to_string(), meta_json);
        meta.insert("content_hash".to_string(), hash);
        let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = self
            .weights
            .0
            .iter()
            .map(|(n, s, d)| {
                let b: Vec<u8> = d.iter().flat_map(|v| v.to_le_bytes()).collect();
                (n.clone(), s.clone(), b)
            })
            .collect();
        let views = bytes
            .iter()
            .map(|(n, s, b)| {
                TensorView::new(Dtype::F32, s.clone(), b)
                    .map(|v| (n.clone(), v))
                    .map_err(|e| Error::Input(format!("tensor {n}: {e}")))
            })
            .collect::<Result<Vec<_>>>()?;
        safetensors::serialize(views, Some(meta))
            .map_err(|e| Error::Input(format!("cannot serialise model: {e}")))
    }

    /// Write the model to `path` (atomically).
    pub fn save(&self, path: &Path) -> Result<()> {
        write_atomic(path, &self.to_bytes()?)
    }

    /// Parse a model from safetensors bytes; `path` names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let bad = |m: String| Error::format(path, m);
        let st = safetensors::SafeTensors::deserialize(bytes)
            .map_err(|e| bad(format!("not a safetensors file: {e}")))?;
        let (_, header) = safetensors::SafeTensors::read_metadata(bytes)
            .map_err(|e| bad(format!("not a safetensors file: {e}")))?;
        let md = header
            .metadata()
            .as_ref()
            .ok_or_else(|| bad("no __metadata__: not a cuniform model".into()))?;
        if md.get("format").map(String::as_str) != Some(FORMAT) {
            return Err(bad(
                "not a cuniform neural policy (metadata `format`)".into()
            ));
        }
        let version = md.get("format_version").map(String::as_str).unwrap_or("?");
        if version != MODEL_FORMAT_VERSION.to_string() {
            return Err(bad(format!(
                "model format version {version}, this build reads version {MODEL_FORMAT_VERSION}"
            )));
        }
        let system_text = md
            .get("system")
            .ok_or_else(|| bad("metadata has no `system`".into()))?;
        let system = SystemConfig::from_toml(system_text, path)?;
        let meta: ModelMeta = serde_json::from_str(
            md.get("meta")
                .ok_or_else(|| bad("metadata has no `meta`".into()))?,
        )
        .map_err(|e| bad(format!("bad `meta`: {e}")))?;
        if meta.actions.is_empty() || meta.hidden == 0 || !matches!(meta.inputs, 2 | 4) {
            return Err(bad("`meta` has an impossible network shape".into()));
        }
        let mut tensors = Vec::new();
        for (name, view) in st.tensors() {
            if view.dtype() != Dtype::F32 {
                return Err(bad(format!("tensor `{name}` is not f32")));
            }
            let data: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes")))
                .collect();
            tensors.push((name, view.shape().to_vec(), data));
        }
        let model = Model {
            system,
            meta,
            weights: Weights(tensors),
        };
        let spec = model.spec();
        model.weights.check(&spec).map_err(bad)?;
        check_content(&model, md, system_text).map_err(bad)?;
        // Canonical order, so equality does not depend on the file's tensor order.
        let mut ordered = Vec::new();
        for (name, _) in Weights::expected(&spec) {
            let i = model
                .weights
                .0
                .iter()
                .position(|t| t.0 == name)
                .expect("checked");
            ordered.push(model.weights.0[i].clone());
        }
        Ok(Model {
            weights: Weights(ordered),
            ..model
        })
    }

    /// Read a model file, checking its format, version, metadata and tensor shapes.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::from_bytes(&bytes, path)
    }

    /// Read a model file and check it was trained for `system`'s dynamics and time step.
    pub fn load_for(path: &Path, system: &System) -> Result<Self> {
        let m = Self::load(path)?;
        m.check_system(system).map_err(|msg| {
            Error::Mismatch(format!("{}: {msg} ({})", path.display(), system.describe()))
        })?;
        Ok(m)
    }

    /// Error message unless the model's dynamics and dt are `system`'s.
    pub fn check_system(&self, system: &System) -> std::result::Result<(), String> {
        let own = self.system.build().map_err(|e| e.to_string())?;
        if own.model != system.model {
            return Err(format!(
                "model trained for dynamics {:?}, requested {:?}",
                own.model, system.model
            ));
        }
        if self.meta.speeds != system.speeds || own.speeds != system.speeds {
            return Err(format!(
                "model trained for speeds {:?} m/s, requested {:?}",
                self.meta.speeds, system.speeds
            ));
        }
        if let (Some(a), Some(b)) = (&own.vehicle, &system.vehicle) {
            if !system.speeds.is_empty() && !a.same_as(b) {
                return Err(format!(
                    "model trained for a {}, requested a {}",
                    a.describe(),
                    b.describe()
                ));
            }
        }
        if (self.meta.dt - system.dt).abs() > 1e-12 {
            return Err(format!(
                "model trained with dt = {} s, requested dt = {} s",
                self.meta.dt, system.dt
            ));
        }
        Ok(())
    }

    /// The validated system the model was trained on.
    pub fn build_system(&self) -> Result<System> {
        self.system.build()
    }
}

/// The content hash of a model file: FNV-1a 64 (as 16 hex digits) over the `system` and `meta`
/// metadata strings exactly as stored and every tensor, in name order, as its name, shape and
/// little-endian `f32` values, each part length-prefixed.
pub fn content_hash<'a>(
    system: &str,
    meta: &str,
    tensors: impl Iterator<Item = (&'a str, &'a [usize], &'a [f32])>,
) -> String {
    let mut sorted: Vec<_> = tensors.collect();
    sorted.sort_by(|a, b| a.0.cmp(b.0));
    let mut buf = Vec::new();
    let part = |b: &[u8], buf: &mut Vec<u8>| {
        buf.extend_from_slice(&(b.len() as u64).to_le_bytes());
        buf.extend_from_slice(b);
    };
    part(system.as_bytes(), &mut buf);
    part(meta.as_bytes(), &mut buf);
    for (name, shape, data) in sorted {
        part(name.as_bytes(), &mut buf);
        let dims: Vec<u8> = shape
            .iter()
            .flat_map(|&d| (d as u64).to_le_bytes())
            .collect();
        part(&dims, &mut buf);
        let values: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        part(&values, &mut buf);
    }
    format!("{:016x}", crate::fileio::fnv1a(&buf))
}

/// The content checks of a parsed model: finite weights and metadata, policy actions within
/// the system's action bounds, and the stored content hash.
fn check_content(
    model: &Model,
    md: &HashMap<String, String>,
    system_text: &str,
) -> std::result::Result<(), String> {
    let m = &model.meta;
    if let Some((name, _, _)) = model
        .weights
        .0
        .iter()
        .find(|(_, _, d)| d.iter().any(|v| !v.is_finite()))
    {
        return Err(format!("tensor `{name}` holds a non-finite weight"));
    }
    if !(m.dt.is_finite() && m.dt > 0.0) {
        return Err(format!("`meta.dt` must be finite and > 0, got {}", m.dt));
    }
    let system = model.system.build().map_err(|e| e.to_string())?;
    let bound = system.actions.iter().fold(0.0f64, |b, a| b.max(a.abs()));
    if let Some(a) = m
        .actions
        .iter()
        .find(|a| !(a.is_finite() && a.abs() <= bound * (1.0 + 1e-6) + 1e-12))
    {
        return Err(format!(
            "`meta.actions` holds {a}, outside the system's action bounds +-{bound}"
        ));
    }
    let stored = md.get("content_hash").ok_or_else(|| {
        "metadata has no `content_hash` (a model saved before hashes; load and save it again \
         with this build to add one)"
            .to_string()
    })?;
    let meta_text = md.get("meta").map(String::as_str).unwrap_or_default();
    let want = content_hash(
        system_text,
        meta_text,
        model
            .weights
            .0
            .iter()
            .map(|(n, s, d)| (n.as_str(), s.as_slice(), d.as_slice())),
    );
    if *stored != want {
        return Err(format!(
            "content hash {stored} does not match the content ({want}): the file was altered"
        ));
    }
    Ok(())
}
