#![allow(clippy::unwrap_used)]
//! `hairtool export --safetensors`: the file read back with the safetensors crate holds the
//! checkpoint's parameters bit for bit under the PyTorch peer's `state_dict` names and shapes
//! (enumerated here from shared/peers/doae_peer.py's modules, independently of the exporter),
//! with the configuration in its metadata; and the errors name the file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor, TensorData};
use hairtool_doae::burn;
use hairtool_doae::checkpoint::{self, CheckpointData, TrainState};
use hairtool_doae::config::{DoaeConfig, TrainConfig};
use hairtool_doae::export::{export_safetensors, ExportError, ExportOptions, Transform, META_MODEL_CONFIG, NAMES};
use hairtool_doae::model::tensor_vec;
use hairtool_doae::Trainer;

/// Replaces every parameter by a distinct pattern (LayerNorms start as all ones and zeros,
/// which would hide a swapped scale and shift or a wrong transpose).
struct Pattern(f32);

impl ModuleMapper for Pattern {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        param.map(|t| {
            let dims = t.dims();
            let n: usize = dims.iter().product();
            self.0 += 1.0;
            let values: Vec<f32> = (0..n).map(|i| (self.0 * 97.0 + i as f32 * 0.37).sin() * 0.5).collect();
            Tensor::from_data(TensorData::new(values, dims), &t.device())
        })
    }
}

/// A checkpoint of `model` (a patterned seeded model) in `run`, with a mean latent when asked.
fn write_checkpoint(run: &Path, model: DoaeConfig, mean_latent: bool) -> PathBuf {
    let config = TrainConfig::new(model.clone(), 2, 1, 5);
    let trainer = Trainer::new(&config, vec![Device::flex().autodiff()]).unwrap();
    let patterned = trainer.model().clone().map(&mut Pattern(0.0));
    let state = TrainState {
        iteration: 1,
        seed: 5,
        sampler_epoch: 0,
        sampler_cursor: 0,
        metrics_lines: 0,
        finished: mean_latent,
        hairtool_version: "test".into(),
    };
    let z = Tensor::<3>::from_data(
        TensorData::new(
            (0..model.latent_tokens() * model.latent_channels).map(|i| i as f32 * 0.01).collect(),
            [1, model.latent_tokens(), model.latent_channels],
        ),
        &Device::flex(),
    );
    checkpoint::save_checkpoint(
        run,
        CheckpointData {
            model: &patterned,
            optimizer: trainer.optimizer(),
            state: &state,
            config: &config,
            mean_latent: mean_latent.then_some(&z),
        },
    )
    .unwrap()
}

/// The peer's `state_dict` names and shapes for a configuration, in its order, written from
/// doae_peer.py: `Doae.__init__` registers emb (buffer freqs), proj_u, proj_s, cross_u, cross_s,
/// enc, ln, pre_kl, post_kl, heads (ModuleDict stack, qproj, cross, out per head, outputs 1, 3, 2).
fn peer_state_dict(c: &DoaeConfig) -> Vec<(String, Vec<usize>)> {
    let (w, l, e) = (c.width, c.latent_channels, 3 + 6 * c.fourier_frequencies);
    let mut out = vec![("emb.freqs".to_string(), vec![c.fourier_frequencies])];
    let mut add = |name: String, shape: Vec<usize>| out.push((name, shape));
    let linear = |add: &mut dyn FnMut(String, Vec<usize>), p: &str, i: usize, o: usize| {
        add(format!("{p}.weight"), vec![o, i]);
        add(format!("{p}.bias"), vec![o]);
    };
    let norm = |add: &mut dyn FnMut(String, Vec<usize>), p: &str| {
        add(format!("{p}.weight"), vec![w]);
        add(format!("{p}.bias"), vec![w]);
    };
    let block = |add: &mut dyn FnMut(String, Vec<usize>), p: &str, cross: bool| {
        norm(add, &format!("{p}.ln1"));
        if cross {
            norm(add, &format!("{p}.lnkv"));
        }
        add(format!("{p}.attn.in_proj_weight"), vec![3 * w, w]);
        add(format!("{p}.attn.out_proj.weight"), vec![w, w]);
        norm(add, &format!("{p}.ln2"));
        add(format!("{p}.mlp.0.weight"), vec![4 * w, w]);
        add(format!("{p}.mlp.0.bias"), vec![4 * w]);
        add(format!("{p}.mlp.2.weight"), vec![w, 4 * w]);
        add(format!("{p}.mlp.2.bias"), vec![w]);
    };
    linear(&mut add, "proj_u", e + 4, w);
    linear(&mut add, "proj_s", e + 4, w);
    block(&mut add, "cross_u", true);
    block(&mut add, "cross_s", true);
    for i in 0..c.encoder_layers {
        block(&mut add, &format!("enc.{i}"), false);
    }
    norm(&mut add, "ln");
    linear(&mut add, "pre_kl", w, 2 * l);
    linear(&mut add, "post_kl", l, w);
    for (k, outputs) in [1, 3, 2].into_iter().enumerate() {
        for i in 0..c.decoder_layers {
            block(&mut add, &format!("heads.{k}.stack.{i}"), false);
        }
        linear(&mut add, &format!("heads.{k}.qproj"), e, w);
        block(&mut add, &format!("heads.{k}.cross"), true);
        norm(&mut add, &format!("heads.{k}.out.0"));
        linear(&mut add, &format!("heads.{k}.out.1"), w, outputs);
    }
    out
}

/// The burn parameters of a model by path, with their shapes and values.
#[derive(Default)]
struct Params {
    path: Vec<String>,
    all: Tensors,
}

impl ModuleVisitor for Params {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.into());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        self.all.insert(self.path.join("."), (p.val().dims().to_vec(), tensor_vec(p.val())));
    }
}

/// The peer name of a burn parameter path and whether it is a linear weight (transposed), by
/// renaming path components; the attention's query and key_value are handled by the caller.
fn peer_name(path: &str) -> (String, bool) {
    let parts: Vec<&str> = path.split('.').collect();
    let mut out: Vec<String> = Vec::new();
    for (i, p) in parts.iter().enumerate() {
        let head_out = *p == "out" && i >= 1 && parts[0].ends_with("_head") && parts[1] == "out";
        out.push(
            match *p {
                "proj_uniform" => "proj_u",
                "proj_salient" => "proj_s",
                "cross_uniform" => "cross_u",
                "cross_salient" => "cross_s",
                "encoder" => "enc",
                "ln_latent" => "ln",
                "sdf_head" => "heads.0",
                "orientation_head" => "heads.1",
                "class_head" => "heads.2",
                "ln_query" => "ln1",
                "ln_context" => "lnkv",
                "ln_mlp" => "ln2",
                "mlp_in" => "mlp.0",
                "mlp_out" => "mlp.2",
                "query_proj" => "qproj",
                "ln_out" => "out.0",
                "attention" => "attn",
                "out" if head_out => "out.1",
                "out" => "out_proj",
                "gamma" => "weight",
                "beta" => "bias",
                other => other,
            }
            .to_string(),
        );
    }
    let linear_weight = parts.last() == Some(&"weight");
    (out.join("."), linear_weight)
}

/// Tensors by name: shape and values.
type Tensors = BTreeMap<String, (Vec<usize>, Vec<f32>)>;

/// The tensors and the metadata of a safetensors file, read with the safetensors crate.
fn read(path: &Path) -> (Tensors, BTreeMap<String, String>) {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let mut tensors = BTreeMap::new();
    for (name, view) in st.tensors() {
        assert_eq!(view.dtype(), safetensors::Dtype::F32, "{name}");
        let values: Vec<f32> =
            view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        tensors.insert(name, (view.shape().to_vec(), values));
    }
    let meta = header.metadata().clone().unwrap_or_default().into_iter().collect();
    (tensors, meta)
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// `[rows, cols]` → `[cols, rows]`.
fn transposed(v: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    (0..cols).flat_map(|c| (0..rows).map(move |r| v[r * cols + c])).collect()
}

#[test]
fn exported_tensors_are_the_checkpoint_bit_for_bit_under_the_peer_names() {
    let dir = tempfile::tempdir().unwrap();
    let config = DoaeConfig::new(32, 2, 2, 1, 8, 16);
    let ckpt = write_checkpoint(&dir.path().join("run"), config.clone(), false);
    let out = dir.path().join("model.safetensors");
    let report = export_safetensors(&dir.path().join("run"), &out, ExportOptions::default()).unwrap();
    assert_eq!(report.checkpoint, ckpt);
    let (tensors, meta) = read(&out);

    // Names and shapes: the peer's state_dict, in its order in the listing.
    let want = peer_state_dict(&config);
    let got: Vec<(String, Vec<usize>)> = report.tensors.iter().map(|t| (t.name.clone(), t.shape.clone())).collect();
    assert_eq!(got, want);
    let in_file: Vec<(String, Vec<usize>)> = tensors.iter().map(|(k, (s, _))| (k.clone(), s.clone())).collect();
    let mut want_sorted = want.clone();
    want_sorted.sort();
    assert_eq!(in_file, want_sorted);

    // Values: every burn parameter, bit for bit, where the mapping says.
    let loaded = checkpoint::load_checkpoint(&ckpt, &Device::flex()).unwrap();
    let mut params = Params::default();
    loaded.model.visit(&mut params);
    let mut exported_values = 0;
    for (path, (shape, values)) in &params.all {
        let (name, linear_weight) = peer_name(path);
        let (w, kind) = (config.width, path.rsplit('.').nth(1).unwrap_or(""));
        if kind == "query" || kind == "key_value" {
            let name = name.replace(&format!(".{kind}.weight"), ".in_proj_weight");
            let (_, stacked) = &tensors[&name];
            let rows = if kind == "query" { 0..w } else { w..3 * w };
            let part = &stacked[rows.start * w..rows.end * w];
            assert_eq!(bits(part), bits(&transposed(values, shape[0], shape[1])), "{path} in {name}");
            exported_values += part.len();
            continue;
        }
        let (peer_shape, peer_values) = tensors.get(&name).unwrap_or_else(|| panic!("{path} → {name} not exported"));
        if linear_weight && shape.len() == 2 {
            assert_eq!(peer_shape, &vec![shape[1], shape[0]], "{path}");
            assert_eq!(bits(peer_values), bits(&transposed(values, shape[0], shape[1])), "{path}");
        } else {
            assert_eq!(peer_shape, shape, "{path}");
            assert_eq!(bits(peer_values), bits(values), "{path}");
        }
        exported_values += values.len();
    }
    // Nothing else: every exported value but the configuration's buffer is a parameter.
    let total: usize = tensors.values().map(|(_, v)| v.len()).sum();
    assert_eq!(total, exported_values + config.fourier_frequencies);
    assert_eq!(exported_values, loaded.model.num_params());
    assert_eq!(report.parameters, loaded.model.num_params());
    assert_eq!(tensors["emb.freqs"].1, (0..8).map(|k| (1u32 << k) as f32).collect::<Vec<_>>());

    // Metadata: the model configuration, the mapping, PyTorch's format tag.
    let saved: DoaeConfig = serde_json::from_str(&meta[META_MODEL_CONFIG]).unwrap();
    assert_eq!(saved, config);
    assert_eq!((meta["names"].as_str(), meta["format"].as_str(), meta["iteration"].as_str()), (NAMES, "pt", "1"));
    assert_eq!(meta, report.metadata);

    // The listing's sums are the parameters' sums.
    for t in &report.tensors {
        let (s, a) = t
            .from
            .iter()
            .flat_map(|p| &params.all[p].1)
            .fold((0.0f64, 0.0f64), |(s, a), &v| (s + v as f64, a + (v as f64).abs()));
        if t.transform != Transform::FromConfig {
            assert!((t.sum - s).abs() <= 1e-9 * a.max(1.0) && (t.abs_sum - a).abs() <= 1e-9 * a.max(1.0), "{}", t.name);
        }
    }
}

#[test]
fn the_embedding_buffer_follows_the_configuration_and_the_mean_latent_is_optional() {
    let dir = tempfile::tempdir().unwrap();
    let config = DoaeConfig::new(16, 2, 1, 1, 4, 8).with_usc_box_embedding();
    let ckpt = write_checkpoint(&dir.path().join("run"), config.clone(), true);
    let out = dir.path().join("m.safetensors");
    export_safetensors(&ckpt, &out, ExportOptions::default()).unwrap();
    let (plain, _) = read(&out);
    let freqs: Vec<f32> = (0..8).map(|k| std::f32::consts::PI * (1u32 << k) as f32).collect();
    assert_eq!(plain["emb.freqs"].1, freqs);
    assert!(!plain.contains_key("mean_latent"));
    // Exported again over the same file, with the mean latent: replaced, no temporary left.
    let r = export_safetensors(&ckpt, &out, ExportOptions { mean_latent: true }).unwrap();
    let (with, _) = read(&out);
    assert_eq!(with.len(), plain.len() + 1);
    let (shape, z) = &with["mean_latent"];
    assert_eq!(shape, &vec![1, 16, 4]);
    assert_eq!(z[..3], [0.0, 0.01, 0.02]);
    assert_eq!(r.tensors.last().unwrap().name, "mean_latent");
    let names: Vec<String> =
        std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert!(names.iter().all(|n| !n.starts_with('.')), "{names:?}");
}

#[test]
fn errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.safetensors");
    let missing = dir.path().join("no-such-run");
    let e = export_safetensors(&missing, &out, ExportOptions::default()).unwrap_err();
    assert!(matches!(e, ExportError::Missing { .. }) && e.to_string().contains("no-such-run"), "{e}");

    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let e = export_safetensors(&empty, &out, ExportOptions::default()).unwrap_err();
    assert!(matches!(e, ExportError::NotACheckpoint { .. }) && e.to_string().contains("empty"), "{e}");

    let run = dir.path().join("run");
    write_checkpoint(&run, DoaeConfig::new(16, 2, 1, 1, 4, 8), false);
    let e = export_safetensors(&run, &out, ExportOptions { mean_latent: true }).unwrap_err();
    assert!(matches!(e, ExportError::NoMeanLatent { .. }) && e.to_string().contains("ckpt-00000001"), "{e}");

    // A broken weights file: the load error names it.
    let ckpt = checkpoint::latest_checkpoint(&run).unwrap().unwrap();
    std::fs::write(ckpt.join(checkpoint::MODEL_FILE), b"not burnpack").unwrap();
    let e = export_safetensors(&run, &out, ExportOptions::default()).unwrap_err();
    assert!(matches!(e, ExportError::Load(_)) && e.to_string().contains("model.bpk"), "{e}");

    // An output under a plain file cannot be written.
    let run = dir.path().join("run2");
    write_checkpoint(&run, DoaeConfig::new(16, 2, 1, 1, 4, 8), false);
    let file = dir.path().join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let bad_out = file.join("m.safetensors");
    let e = export_safetensors(&run, &bad_out, ExportOptions::default()).unwrap_err();
    assert!(matches!(e, ExportError::Write { .. }) && e.to_string().contains("a-file/m.safetensors"), "{e}");
}

/// The same checkpoint gives the same bytes (the metadata keys sorted in the header), and the
/// file still reads back with the safetensors crate.
#[test]
fn two_exports_of_one_checkpoint_are_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    write_checkpoint(&dir.path().join("run"), DoaeConfig::new(32, 2, 1, 1, 8, 16), true);
    let files: Vec<Vec<u8>> = (0..4)
        .map(|k| {
            let out = dir.path().join(format!("m{k}.safetensors"));
            let options = ExportOptions { mean_latent: true };
            export_safetensors(&dir.path().join("run"), &out, options).unwrap();
            std::fs::read(&out).unwrap()
        })
        .collect();
    assert!(files.iter().all(|f| f == &files[0]));
    let n = u64::from_le_bytes(files[0][..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&files[0][8..8 + n]).unwrap();
    let meta_at = |key: &str| header.find(&format!("\"{key}\"")).unwrap();
    assert!(meta_at("format") < meta_at("hairtool_version") && meta_at("hairtool_version") < meta_at("names"));
    let (tensors, _) = read(&dir.path().join("m0.safetensors"));
    assert!(tensors.contains_key("mean_latent"));
}
