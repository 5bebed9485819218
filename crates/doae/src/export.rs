//! A checkpoint's weights as a safetensors file under the `state_dict` names of the PyTorch
//! peer (`shared/peers/doae_peer.py`), so that PyTorch loads them with
//! `model.load_state_dict(safetensors.torch.load_file(path))` and numpy reads them with
//! `safetensors.numpy.load_file`.
//!
//! Every tensor is f32 in PyTorch's layout. The names map one to one, module by module
//! (docs/pytorch.md has the full table and what does not map):
//!
//! | hairtool (burn path) | peer (`state_dict` name) | how |
//! |---|---|---|
//! | `proj_uniform`, `proj_salient` | `proj_u`, `proj_s` | linear: weight transposed |
//! | `cross_uniform`, `cross_salient`, `encoder.i` | `cross_u`, `cross_s`, `enc.i` | block (below) |
//! | `ln_latent`, `pre_kl`, `post_kl` | `ln`, `pre_kl`, `post_kl` | |
//! | `sdf_head`, `orientation_head`, `class_head` | `heads.0`, `heads.1`, `heads.2` | head (below) |
//! | block `ln_query`, `ln_context`, `ln_mlp` | `ln1`, `lnkv`, `ln2` | LayerNorm: gamma → weight, beta → bias |
//! | block `attention.query` ⊕ `attention.key_value` | `attn.in_proj_weight` `[3W, W]` | both transposed, stacked q, k, v |
//! | block `attention.out`, `mlp_in`, `mlp_out` | `attn.out_proj`, `mlp.0`, `mlp.2` | linear |
//! | head `stack.i`, `query_proj`, `cross`, `ln_out`, `out` | `stack.i`, `qproj`, `cross`, `out.0`, `out.1` | |
//! | (configuration) | `emb.freqs` | the peer's buffer: `frequency_base·2^k` |
//!
//! burn stores a linear layer's weight as `[in, out]` (`y = x·W`), PyTorch as `[out, in]`
//! (`y = x·Wᵀ`): transposing is a copy, so every exported value is bit for bit a checkpoint
//! value. The model configuration travels as JSON in the file's metadata
//! ([`META_MODEL_CONFIG`]), with what the peer's classes cannot express (position
//! normalisation, frequency base, MLP ratio, LayerNorm epsilon, log-variance clamp).

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor};
use serde::Serialize;

use crate::checkpoint::{latest_checkpoint, load_checkpoint, STATE_FILE};
use crate::config::DoaeConfig;
use crate::error::DoaeError;
use crate::model::{tensor_vec, Doae};

/// Metadata key of the model configuration (JSON, the fields of [`DoaeConfig`]).
pub const META_MODEL_CONFIG: &str = "model_config";
/// Metadata key naming the name mapping (value [`NAMES`]).
pub const META_NAMES: &str = "names";
/// The name mapping written: the peer's `state_dict` names, first version of the table above.
pub const NAMES: &str = "doae_peer/1";
/// The name of the mean latent code when it is exported too (not a peer tensor).
pub const MEAN_LATENT_NAME: &str = "mean_latent";

/// What went wrong exporting a checkpoint; the file named is the one to look at.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The checkpoint path does not exist.
    #[error("no such checkpoint: {path} does not exist")]
    Missing { path: PathBuf },
    /// The path exists but is no checkpoint: a file, or a folder without `state.json` or a
    /// `latest` pointer to a folder with one.
    #[error(
        "not a checkpoint: {path} is neither a run folder of `hairtool train` nor one of its ckpt-* folders (no complete checkpoint with {STATE_FILE} there)"
    )]
    NotACheckpoint { path: PathBuf },
    /// The checkpoint could not be read (its configuration, state or weights).
    #[error("{0}")]
    Load(DoaeError),
    /// `--mean-latent` on a checkpoint without one (only the final checkpoint of a run has it).
    #[error("the checkpoint has no mean latent (only a finished run's last checkpoint has one), in {path}")]
    NoMeanLatent { path: PathBuf },
    /// A model parameter that the name mapping does not cover, or a peer tensor without its
    /// parameter: the model changed and this module was not updated.
    #[error("the name mapping does not match the model: {what}")]
    Mapping { what: String },
    /// The safetensors container could not be built.
    #[error("cannot serialise the safetensors file ({message}), for {path}")]
    Serialise { message: String, path: PathBuf },
    /// The output file could not be written.
    #[error("writing the safetensors file failed: {cause}, in {path}")]
    Write { cause: std::io::Error, path: PathBuf },
}

impl From<DoaeError> for ExportError {
    fn from(e: DoaeError) -> Self {
        Self::Load(e)
    }
}

/// How an exported tensor is made from the checkpoint's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Transform {
    /// The values as they are (biases, LayerNorm scales and shifts).
    Copy,
    /// A linear weight, `[in, out]` → `[out, in]`.
    Transpose,
    /// `attention.query` and `attention.key_value` transposed and stacked: `[3W, W]`, rows
    /// q, then k, then v (`nn.MultiheadAttention.in_proj_weight`).
    InProjection,
    /// Not a parameter: computed from the model configuration (`emb.freqs`).
    FromConfig,
}

/// One tensor of the exported file.
#[derive(Debug, Clone, PartialEq)]
pub struct PeerTensor {
    /// The peer's `state_dict` name.
    pub name: String,
    /// PyTorch's shape.
    pub shape: Vec<usize>,
    /// Row-major values.
    pub values: Vec<f32>,
    /// The burn parameter paths it is made from (empty for [`Transform::FromConfig`]).
    pub from: Vec<String>,
    pub transform: Transform,
}

/// One exported tensor in the `--json` listing: what a reader of the file can check.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TensorListing {
    pub name: String,
    pub shape: Vec<usize>,
    /// Always `F32` (the safetensors dtype name).
    pub dtype: &'static str,
    pub from: Vec<String>,
    pub transform: Transform,
    /// The sum and the sum of absolute values of the source values, in f64, taken from the
    /// checkpoint's parameters (not from the written tensor), for a value check by a reader.
    pub sum: f64,
    pub abs_sum: f64,
}

/// What [`export_safetensors`] wrote.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExportReport {
    /// The checkpoint folder read.
    pub checkpoint: PathBuf,
    pub out: PathBuf,
    /// Training iterations of the checkpoint.
    pub iteration: usize,
    /// The file's metadata (string to string, as safetensors stores it).
    pub metadata: BTreeMap<String, String>,
    /// Tensors in the peer's `state_dict` order (the mean latent last, when exported).
    pub tensors: Vec<TensorListing>,
    /// Model parameters exported (the configuration buffer and the mean latent not counted).
    pub parameters: usize,
    /// Size of the written file.
    pub bytes: u64,
}

/// What to export besides the weights.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ExportOptions {
    /// Also write the checkpoint's mean latent code as [`MEAN_LATENT_NAME`], `[1, 2T, latent]`
    /// (not a peer tensor: pop it before `load_state_dict`).
    pub mean_latent: bool,
}

/// One burn parameter: its shape and values.
#[derive(Debug, Clone)]
struct BurnParam {
    shape: Vec<usize>,
    values: Vec<f32>,
}

/// Collects every float parameter of a module under its dotted burn path.
#[derive(Default)]
struct Collect {
    path: Vec<String>,
    params: BTreeMap<String, BurnParam>,
}

impl ModuleVisitor for Collect {
    fn enter_module(&mut self, name: &str, _container: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val();
        let shape = t.dims().to_vec();
        self.params.insert(self.path.join("."), BurnParam { shape, values: tensor_vec(t) });
    }
}

/// Every float parameter of `model` under its dotted burn path (`encoder.0.ln_query.gamma`).
fn burn_params(model: &Doae) -> BTreeMap<String, BurnParam> {
    let mut collect = Collect::default();
    model.visit(&mut collect);
    collect.params
}

/// Builds the peer's tensors from the burn parameters, taking each parameter once.
struct Builder<'a> {
    params: &'a BTreeMap<String, BurnParam>,
    used: BTreeSet<String>,
    out: Vec<PeerTensor>,
}

/// `[rows, cols]` row-major → `[cols, rows]`.
fn transpose(values: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0.0; values.len()];
    for r in 0..rows {
        for c in 0..cols {
            out[c * rows + r] = values[r * cols + c];
        }
    }
    out
}

impl Builder<'_> {
    fn take(&mut self, path: &str) -> Result<BurnParam, ExportError> {
        let p = self
            .params
            .get(path)
            .cloned()
            .ok_or_else(|| ExportError::Mapping { what: format!("the model has no parameter `{path}`") })?;
        self.used.insert(path.to_string());
        Ok(p)
    }

    fn push(&mut self, name: String, shape: Vec<usize>, values: Vec<f32>, from: Vec<String>, transform: Transform) {
        self.out.push(PeerTensor { name, shape, values, from, transform });
    }

    /// A burn `Linear` (weight `[in, out]`, optional bias) as `nn.Linear` (`[out, in]`).
    fn linear(&mut self, peer: &str, burn: &str, bias: bool) -> Result<(), ExportError> {
        let w = self.take(&format!("{burn}.weight"))?;
        let [rows, cols] = two_dims(&w, burn)?;
        self.push(
            format!("{peer}.weight"),
            vec![cols, rows],
            transpose(&w.values, rows, cols),
            vec![format!("{burn}.weight")],
            Transform::Transpose,
        );
        if bias {
            let b = self.take(&format!("{burn}.bias"))?;
            self.push(format!("{peer}.bias"), b.shape, b.values, vec![format!("{burn}.bias")], Transform::Copy);
        }
        Ok(())
    }

    /// A burn `LayerNorm` (gamma, beta) as `nn.LayerNorm` (weight, bias).
    fn layer_norm(&mut self, peer: &str, burn: &str) -> Result<(), ExportError> {
        for (theirs, ours) in [("weight", "gamma"), ("bias", "beta")] {
            let p = self.take(&format!("{burn}.{ours}"))?;
            self.push(format!("{peer}.{theirs}"), p.shape, p.values, vec![format!("{burn}.{ours}")], Transform::Copy);
        }
        Ok(())
    }

    /// A pre-LayerNorm block (`Block` in both): self-attention, or cross-attention with the
    /// context LayerNorm.
    fn block(&mut self, peer: &str, burn: &str, cross: bool) -> Result<(), ExportError> {
        self.layer_norm(&format!("{peer}.ln1"), &format!("{burn}.ln_query"))?;
        if cross {
            self.layer_norm(&format!("{peer}.lnkv"), &format!("{burn}.ln_context"))?;
        }
        let (q_path, kv_path) =
            (format!("{burn}.attention.query.weight"), format!("{burn}.attention.key_value.weight"));
        let q = self.take(&q_path)?;
        let kv = self.take(&kv_path)?;
        let [w_in, w] = two_dims(&q, &q_path)?;
        let [kv_in, kv_out] = two_dims(&kv, &kv_path)?;
        if w_in != w || kv_in != w || kv_out != 2 * w {
            return Err(ExportError::Mapping {
                what: format!("`{q_path}` is {:?} and `{kv_path}` {:?}, not [W, W] and [W, 2W]", q.shape, kv.shape),
            });
        }
        let mut values = transpose(&q.values, w, w); // rows 0..W: q
        values.extend(transpose(&kv.values, w, 2 * w)); // rows W..2W: k, 2W..3W: v
        self.push(
            format!("{peer}.attn.in_proj_weight"),
            vec![3 * w, w],
            values,
            vec![q_path, kv_path],
            Transform::InProjection,
        );
        self.linear(&format!("{peer}.attn.out_proj"), &format!("{burn}.attention.out"), false)?;
        self.layer_norm(&format!("{peer}.ln2"), &format!("{burn}.ln_mlp"))?;
        self.linear(&format!("{peer}.mlp.0"), &format!("{burn}.mlp_in"), true)?;
        self.linear(&format!("{peer}.mlp.2"), &format!("{burn}.mlp_out"), true)
    }

    /// One decoder head (`heads.k`, a `ModuleDict` in the peer).
    fn head(&mut self, peer: &str, burn: &str, layers: usize) -> Result<(), ExportError> {
        for i in 0..layers {
            self.block(&format!("{peer}.stack.{i}"), &format!("{burn}.stack.{i}"), false)?;
        }
        self.linear(&format!("{peer}.qproj"), &format!("{burn}.query_proj"), true)?;
        self.block(&format!("{peer}.cross"), &format!("{burn}.cross"), true)?;
        self.layer_norm(&format!("{peer}.out.0"), &format!("{burn}.ln_out"))?;
        self.linear(&format!("{peer}.out.1"), &format!("{burn}.out"), true)
    }
}

fn two_dims(p: &BurnParam, path: &str) -> Result<[usize; 2], ExportError> {
    match p.shape.as_slice() {
        &[r, c] => Ok([r, c]),
        s => Err(ExportError::Mapping { what: format!("`{path}` has shape {s:?}, not a matrix") }),
    }
}

/// The peer's `emb.freqs` buffer for a configuration: `frequency_base·2^k`, k = 0…n−1.
pub fn fourier_frequencies(config: &DoaeConfig) -> Vec<f32> {
    (0..config.fourier_frequencies).map(|k| config.frequency_base * (1u32 << k) as f32).collect()
}

/// The model's weights as the peer's `state_dict`, in its order (module registration order:
/// `emb`, `proj_u`, `proj_s`, `cross_u`, `cross_s`, `enc`, `ln`, `pre_kl`, `post_kl`, `heads`).
/// Fails if a parameter is left over or missing, so a model change cannot drop weights silently.
pub fn peer_tensors(model: &Doae) -> Result<Vec<PeerTensor>, ExportError> {
    build(&burn_params(model), model.config())
}

fn build(params: &BTreeMap<String, BurnParam>, c: &DoaeConfig) -> Result<Vec<PeerTensor>, ExportError> {
    let mut b = Builder { params, used: BTreeSet::new(), out: Vec::new() };
    let freqs = fourier_frequencies(c);
    b.push("emb.freqs".into(), vec![freqs.len()], freqs, Vec::new(), Transform::FromConfig);
    b.linear("proj_u", "proj_uniform", true)?;
    b.linear("proj_s", "proj_salient", true)?;
    b.block("cross_u", "cross_uniform", true)?;
    b.block("cross_s", "cross_salient", true)?;
    for i in 0..c.encoder_layers {
        b.block(&format!("enc.{i}"), &format!("encoder.{i}"), false)?;
    }
    b.layer_norm("ln", "ln_latent")?;
    b.linear("pre_kl", "pre_kl", true)?;
    b.linear("post_kl", "post_kl", true)?;
    for (k, head) in ["sdf_head", "orientation_head", "class_head"].into_iter().enumerate() {
        b.head(&format!("heads.{k}"), head, c.decoder_layers)?;
    }
    let left: Vec<&String> = b.params.keys().filter(|k| !b.used.contains(*k)).collect();
    if !left.is_empty() {
        return Err(ExportError::Mapping { what: format!("parameters without a peer name: {left:?}") });
    }
    Ok(b.out)
}

/// Sum and sum of absolute values, in f64.
fn sums<'a>(values: impl IntoIterator<Item = &'a f32>) -> (f64, f64) {
    values.into_iter().fold((0.0, 0.0), |(s, a), &v| (s + v as f64, a + (v as f64).abs()))
}

/// Writes the weights of the checkpoint at `checkpoint` (a run folder: its latest checkpoint;
/// or one `ckpt-*` folder) to the safetensors file `out`, atomically (temporary file in the
/// same folder, fsync, rename), and returns what it wrote.
pub fn export_safetensors(checkpoint: &Path, out: &Path, options: ExportOptions) -> Result<ExportReport, ExportError> {
    if !checkpoint.exists() {
        return Err(ExportError::Missing { path: checkpoint.to_path_buf() });
    }
    let not_one = || ExportError::NotACheckpoint { path: checkpoint.into() };
    if !checkpoint.is_dir() {
        return Err(not_one());
    }
    let dir = latest_checkpoint(checkpoint)?.ok_or_else(not_one)?;
    let loaded = load_checkpoint(&dir, &Device::flex())?;
    let params = burn_params(&loaded.model);
    let mut tensors = build(&params, loaded.model.config())?;
    let parameters = loaded.model.num_params();
    // The listing's sums come from the burn parameters themselves, not from the tensors built.
    let mut source_sums: HashMap<String, (f64, f64)> =
        params.iter().map(|(path, p)| (path.clone(), sums(&p.values))).collect();
    if options.mean_latent {
        let z = loaded.mean_latent.clone().ok_or_else(|| ExportError::NoMeanLatent { path: dir.clone() })?;
        let shape = z.dims().to_vec();
        let values = tensor_vec(z);
        source_sums.insert(MEAN_LATENT_NAME.into(), sums(&values));
        tensors.push(PeerTensor {
            name: MEAN_LATENT_NAME.into(),
            shape,
            values,
            from: vec![MEAN_LATENT_NAME.into()],
            transform: Transform::Copy,
        });
    }
    let config_json = serde_json::to_string(loaded.model.config())
        .map_err(|e| ExportError::Serialise { message: format!("model configuration: {e}"), path: out.into() })?;
    let metadata: BTreeMap<String, String> = [
        ("format", "pt".to_string()),
        (META_NAMES, NAMES.to_string()),
        (META_MODEL_CONFIG, config_json),
        ("hairtool_version", env!("CARGO_PKG_VERSION").to_string()),
        ("iteration", loaded.state.iteration.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let bytes = serialise(&tensors, &metadata, out)?;
    hairtool_strands::atomic::write_atomic(out, &bytes)
        .map_err(|cause| ExportError::Write { cause, path: out.to_path_buf() })?;
    let listing = tensors
        .iter()
        .map(|t| {
            let (sum, abs_sum) = if t.transform == Transform::FromConfig {
                sums(&t.values)
            } else {
                t.from.iter().filter_map(|p| source_sums.get(p)).fold((0.0, 0.0), |(s, a), (x, y)| (s + x, a + y))
            };
            TensorListing {
                name: t.name.clone(),
                shape: t.shape.clone(),
                dtype: "F32",
                from: t.from.clone(),
                transform: t.transform,
                sum,
                abs_sum,
            }
        })
        .collect();
    Ok(ExportReport {
        checkpoint: dir,
        out: out.to_path_buf(),
        iteration: loaded.state.iteration,
        metadata,
        tensors: listing,
        parameters,
        bytes: bytes.len() as u64,
    })
}

/// The safetensors bytes of `tensors` (little-endian f32) with `metadata`.
fn serialise(tensors: &[PeerTensor], metadata: &BTreeMap<String, String>, out: &Path) -> Result<Vec<u8>, ExportError> {
    let err = |message: String| ExportError::Serialise { message, path: out.to_path_buf() };
    let data: Vec<(String, Vec<u8>, &[usize])> = tensors
        .iter()
        .map(|t| (t.name.clone(), t.values.iter().flat_map(|v| v.to_le_bytes()).collect(), t.shape.as_slice()))
        .collect();
    let views = data
        .iter()
        .map(|(name, bytes, shape)| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.to_vec(), bytes)
                .map(|v| (name.clone(), v))
                .map_err(|e| err(format!("tensor {name}: {e}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let meta: HashMap<String, String> = metadata.clone().into_iter().collect();
    let bytes = safetensors::serialize(views, Some(meta)).map_err(|e| err(e.to_string()))?;
    canonical_header(bytes).map_err(err)
}

/// The same file with its header's `__metadata__` keys in sorted order: the safetensors crate
/// writes them from a `HashMap`, so two exports of one checkpoint differed in bytes. The header
/// is written again with the same entries (metadata sorted first, then the tensors in the
/// order of their data), in the same length, padded with spaces as the format allows.
fn canonical_header(mut bytes: Vec<u8>) -> Result<Vec<u8>, String> {
    let n = bytes.get(..8).map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])) as usize).unwrap_or(0);
    let header = bytes.get(8..8 + n).ok_or("the serialised header is cut short")?;
    let value: serde_json::Value = serde_json::from_slice(header).map_err(|e| format!("the serialised header: {e}"))?;
    let obj = value.as_object().ok_or("the serialised header is not an object")?;
    let mut parts = Vec::with_capacity(obj.len());
    if let Some(meta) = obj.get("__metadata__") {
        let sorted: BTreeMap<&String, &serde_json::Value> =
            meta.as_object().ok_or("__metadata__ is not an object")?.iter().collect();
        parts.push(format!("\"__metadata__\":{}", serde_json::to_string(&sorted).map_err(|e| e.to_string())?));
    }
    let start = |v: &serde_json::Value| v["data_offsets"][0].as_u64().unwrap_or(u64::MAX);
    let mut tensors: Vec<(&String, &serde_json::Value)> = obj.iter().filter(|(k, _)| *k != "__metadata__").collect();
    tensors.sort_by_key(|(name, v)| (start(v), (*name).clone()));
    for (name, v) in tensors {
        let info = serde_json::json!({"dtype": v["dtype"], "shape": v["shape"], "data_offsets": v["data_offsets"]});
        parts.push(format!("{}:{}", serde_json::to_string(name).map_err(|e| e.to_string())?, info));
    }
    let json = format!("{{{}}}", parts.join(","));
    if json.len() > n {
        return Err(format!("the canonical header is {} bytes, the serialised one {n}", json.len()));
    }
    let mut canonical = json.into_bytes();
    canonical.resize(n, b' ');
    bytes[8..8 + n].copy_from_slice(&canonical);
    Ok(bytes)
}
