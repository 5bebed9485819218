#![allow(clippy::unwrap_used)]
//! The memory-bounded attention that GPU backends run, tested on flex: chunked against
//! burn's unchunked attention and the fused kernel (values and gradients, several chunk
//! sizes), and the whole model through it against the model through the fused kernel.
//!
//! Tolerance (f32): 1e-5 everywhere, as the largest `|a − b| / max(|b|, 1)` over the elements
//! of values and of gradients, and for a parameter's gradient through the model as the largest
//! `|a − b|` over that parameter's largest `|b|` (the largest seen: 1.2e-6 for one attention,
//! 7e-7 through the model; the kernels sum in different orders).

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor, TensorData};
use hairtool_doae::attention::{memory_bounded, multi_head, queries_per_chunk, with_memory_bounded_attention};
use hairtool_doae::burn;
use hairtool_doae::config::{DoaeConfig, LossWeights};
use hairtool_doae::loss::{kl_divergence, loss, Targets};
use hairtool_doae::model::{attend_reference, tensor_vec, Cloud, Doae};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random(n: usize, scale: f32, rng: &mut ChaCha8Rng) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-scale..scale)).collect()
}

fn tensor(values: Vec<f32>, shape: [usize; 3], device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// The largest `|a − b| / max(|b|, 1)`.
fn worst(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs() / y.abs().max(1.0)).fold(0.0, f32::max)
}

fn assert_close(a: &[f32], b: &[f32], tol: f32, what: &str) {
    let w = worst(a, b);
    assert!(w <= tol, "{what}: largest difference {w:e} > {tol:e}");
}

/// The largest `|a − b|` over the largest `|b|`: for gradients whose scale is far from 1.
fn assert_close_to_scale(a: &[f32], b: &[f32], tol: f32, what: &str) {
    assert!(!b.is_empty() && a.len() == b.len(), "{what}: {} vs {} values", a.len(), b.len());
    let scale = b.iter().fold(0f32, |m, v| m.max(v.abs())).max(f32::MIN_POSITIVE);
    let w = a.iter().zip(b).fold(0f32, |m, (x, y)| m.max((x - y).abs())) / scale;
    assert!(w <= tol, "{what}: differs by {w:e} of its largest value");
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Path {
    Reference,
    Fused,
    Chunked(usize),
}

/// Output and the gradients of queries (when tracked) and keys/values of `sum(out ⊙ w)`,
/// with operations before the attention so the gradients flow on through the graph.
fn attention_run(path: Path, track_queries: bool, shape: (usize, usize, usize, usize, usize)) -> [Option<Vec<f32>>; 3] {
    attention_run_on(&Device::flex().autodiff(), path, track_queries, shape)
}

fn attention_run_on(
    device: &Device,
    path: Path,
    track_queries: bool,
    shape: (usize, usize, usize, usize, usize),
) -> [Option<Vec<f32>>; 3] {
    let (batch, nq, nk, width, heads) = shape;
    let device = device.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let q = tensor(random(batch * nq * width, 2.0, &mut rng), [batch, nq, width], &device);
    let q = if track_queries { q.require_grad() } else { q };
    let kv = tensor(random(batch * nk * 2 * width, 2.0, &mut rng), [batch, nk, 2 * width], &device).require_grad();
    let w = tensor(random(batch * nq * width, 1.0, &mut rng), [batch, nq, width], &device);
    let (q_in, kv_in) = (q.clone().mul_scalar(0.9), kv.clone().tanh().mul_scalar(2.0));
    let out = match path {
        Path::Reference => attend_reference(q_in, kv_in, heads),
        Path::Fused => hairtool_doae::fused::attention(&q_in, &kv_in, heads).expect("flex tensors"),
        Path::Chunked(chunk) => memory_bounded(&q_in, &kv_in, heads, chunk),
    };
    let grads = (out.clone() * w).sum().backward();
    [Some(tensor_vec(out.inner())), q.grad(&grads).map(tensor_vec), kv.grad(&grads).map(tensor_vec)]
}

/// Chunked equals unchunked and fused, in value and gradients, for chunks of 1, of a size
/// that does not divide the queries, of all of them and of more than all of them; with the
/// queries tracked and with only the keys/values tracked (the latent optimisation's case).
#[test]
fn chunked_attention_equals_unchunked_in_value_and_gradients() {
    let shape = (2, 37, 19, 24, 4); // 37 queries: 37 = 5·7 + 2
    for track_queries in [true, false] {
        let [out_r, dq_r, dkv_r] = attention_run(Path::Reference, track_queries, shape);
        let [out_r, dkv_r] = [out_r.unwrap(), dkv_r.unwrap()];
        assert_eq!(dq_r.is_some(), track_queries);
        let [out_f, dq_f, dkv_f] = attention_run(Path::Fused, track_queries, shape);
        for chunk in [1, 7, 16, 37, 64] {
            let [out_c, dq_c, dkv_c] = attention_run(Path::Chunked(chunk), track_queries, shape);
            let (out_c, dkv_c) = (out_c.unwrap(), dkv_c.unwrap());
            let what = |t: &str| format!("chunk {chunk}, queries tracked {track_queries}: {t}");
            assert_close(&out_c, &out_r, 1e-5, &what("output vs reference"));
            assert_close(&dkv_c, &dkv_r, 1e-5, &what("keys/values gradient vs reference"));
            assert_close(&out_c, out_f.as_ref().unwrap(), 1e-5, &what("output vs fused"));
            assert_close(&dkv_c, dkv_f.as_ref().unwrap(), 1e-5, &what("keys/values gradient vs fused"));
            assert_eq!(dq_c.is_some(), track_queries, "{}", what("queries gradient present"));
            if let (Some(c), Some(r), Some(f)) = (&dq_c, &dq_r, &dq_f) {
                assert_close(c, r, 1e-5, &what("queries gradient vs reference"));
                assert_close(c, f, 1e-5, &what("queries gradient vs fused"));
            }
        }
    }
}

/// On flex the model's attention is the fused kernel unless a test asks for the other path.
#[test]
fn model_attention_on_flex_is_the_fused_kernel() {
    let device = Device::flex().autodiff();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let q = tensor(random(2 * 30 * 8, 2.0, &mut rng), [2, 30, 8], &device).require_grad();
    let kv = tensor(random(2 * 11 * 16, 2.0, &mut rng), [2, 11, 16], &device).require_grad();
    let bits = |t: Tensor<3>| tensor_vec(t.inner()).into_iter().map(f32::to_bits).collect::<Vec<_>>();
    let fused = bits(hairtool_doae::fused::attention(&q, &kv, 2).expect("flex"));
    assert_eq!(bits(multi_head(&q, &kv, 2)), fused);
    let chunked = bits(memory_bounded(&q, &kv, 2, 4));
    assert_eq!(with_memory_bounded_attention(4, || bits(multi_head(&q, &kv, 2))), chunked);
    assert_ne!(chunked, fused, "the two paths sum in different orders");
    assert_eq!(bits(multi_head(&q, &kv, 2)), fused, "the override ends with its closure");
}

/// Under burn's gradient checkpointing (another autodiff strategy) the chunked node gives
/// the same values and gradients as burn's unchunked attention.
#[test]
fn chunked_attention_under_gradient_checkpointing_equals_unchunked() {
    let device = Device::flex().autodiff().gradient_checkpointing();
    let shape = (2, 23, 11, 16, 2);
    let reference = attention_run_on(&device, Path::Reference, true, shape);
    let chunked = attention_run_on(&device, Path::Chunked(5), true, shape);
    for (i, (c, r)) in chunked.iter().zip(&reference).enumerate() {
        assert_close(c.as_ref().unwrap(), r.as_ref().unwrap(), 1e-5, &format!("output/dq/dkv {i}"));
    }
}

/// Without autodiff (inference) the chunked forward equals the unchunked one.
#[test]
fn chunked_attention_without_autodiff_equals_unchunked() {
    let device = Device::flex();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (batch, nq, nk, width, heads) = (1, 50, 33, 16, 2);
    let q = tensor(random(batch * nq * width, 3.0, &mut rng), [batch, nq, width], &device);
    let kv = tensor(random(batch * nk * 2 * width, 3.0, &mut rng), [batch, nk, 2 * width], &device);
    let reference = tensor_vec(attend_reference(q.clone(), kv.clone(), heads));
    for chunk in [1, 3, 49, 50, 1000] {
        assert_close(&tensor_vec(memory_bounded(&q, &kv, heads, chunk)), &reference, 1e-5, &format!("chunk {chunk}"));
    }
}

/// The chunk keeps one score block within the budget; for the paper's decoder
/// cross-attention (batch 8, 12 heads, 2 048 latent tokens, f32) and 256 MiB, 341 queries.
#[test]
fn chunk_size_keeps_the_score_block_within_the_budget() {
    assert_eq!(queries_per_chunk(8, 12, 2048, 4, 256 << 20), 341);
    for (batch, heads, tokens, budget) in [(8, 12, 2048, 256 << 20), (8, 12, 32768, 64 << 20), (3, 5, 7, 1000)] {
        let chunk = queries_per_chunk(batch, heads, tokens, 4, budget);
        let row_bytes = batch * heads * tokens * 4;
        assert!(chunk * row_bytes <= budget && (chunk + 1) * row_bytes > budget, "{chunk} rows of {row_bytes} B");
    }
    assert_eq!(queries_per_chunk(8, 12, 1 << 30, 4, 256 << 20), 1); // never zero
    assert_eq!(queries_per_chunk(1, 1, 1, 4, 256 << 20), 64 << 20);
}

/// Collects every parameter's gradient, by module path.
struct ParamGrads<'a> {
    grads: &'a burn::tensor::Gradients,
    path: Vec<String>,
    found: Vec<(String, Vec<f32>)>,
}

impl ModuleVisitor for ParamGrads<'_> {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let g = param.val().grad(self.grads).map(tensor_vec).unwrap_or_default();
        self.found.push((self.path.join("."), g));
    }
}

struct ModelRun {
    /// Decoded sdf, orientation and class logits, one after the other.
    outputs: Vec<f32>,
    loss: f32,
    param_grads: Vec<(String, Vec<f32>)>,
    /// The latent optimisation's gradient (frozen decoder, tracked latent).
    latent_grad: Vec<f32>,
}

/// A training step's forward and backward of the model on seeded random clouds, queries and
/// targets, then a latent-optimisation gradient through the frozen decoder.
fn model_run(model: &Doae, device: &Device) -> ModelRun {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (batch, uniform, salient, tokens, queries) = (2, 96, 64, 24, 77);
    let mut cloud = |n: usize| {
        let rows: Vec<Vec<[f32; 7]>> = (0..batch)
            .map(|_| {
                (0..n)
                    .map(|_| {
                        let mut r = [0f32; 7];
                        for (i, v) in r.iter_mut().enumerate() {
                            *v = if i < 3 { rng.random_range(-0.3..0.3) } else { rng.random_range(-1.0..1.0) };
                        }
                        r
                    })
                    .collect()
            })
            .collect();
        Cloud::from_rows(&rows.iter().map(Vec::as_slice).collect::<Vec<_>>(), tokens, device)
    };
    let (u, s) = (cloud(uniform), cloud(salient));
    let (mean, logvar) = model.encode(u, s);
    let dims = mean.dims();
    let noise = tensor(random(dims.iter().product(), 1.0, &mut rng), dims, device);
    let z = Doae::reparameterise(mean.clone(), logvar.clone(), noise);
    let q = tensor(random(batch * queries * 3, 0.3, &mut rng), [batch, queries, 3], device);
    let n = batch * queries;
    let class: Vec<u8> = (0..n).map(|i| u8::from(i % 3 == 0)).collect();
    let targets =
        Targets::from_slices(batch, queries, &random(n, 0.05, &mut rng), &random(3 * n, 1.0, &mut rng), &class, device);
    let weights = LossWeights { orientation: 1.0, ..LossWeights::default() };
    let decoded = model.decode(z, q.clone());
    let l = loss(&decoded, &targets, &weights, Some(kl_divergence(mean.clone(), logvar)));
    let grads = l.total.backward();
    let mut visitor = ParamGrads { grads: &grads, path: Vec::new(), found: Vec::new() };
    model.visit(&mut visitor);
    let outputs = [decoded.sdf, decoded.orientation, decoded.class_logits]
        .into_iter()
        .flat_map(|t| tensor_vec(t.inner()))
        .collect();

    let frozen = model.clone().frozen();
    let z = mean.detach().require_grad();
    let fit = loss(&frozen.decode(z.clone(), q), &targets, &weights, None);
    let latent_grad = tensor_vec(z.grad(&fit.total.backward()).expect("latent gradient"));
    ModelRun { outputs, loss: l.values().total, param_grads: visitor.found, latent_grad }
}

/// The model through the memory-bounded attention (the GPU path; chunks of 7 and 100
/// queries) decodes the same outputs and has the same loss gradients for every parameter
/// and the latent as through the fused kernel.
#[test]
fn model_through_memory_bounded_attention_equals_fused() {
    let device = Device::flex().autodiff();
    let model = DoaeConfig::tiny().init_seeded(&device, 5);
    let fused = model_run(&model, &device);
    assert!(fused.param_grads.len() > 50);
    for chunk in [7, 100] {
        let chunked = with_memory_bounded_attention(chunk, || model_run(&model, &device));
        let what = |t: &str| format!("chunk {chunk}: {t}");
        assert_close(&chunked.outputs, &fused.outputs, 1e-5, &what("decoded outputs"));
        assert!((chunked.loss - fused.loss).abs() <= 1e-5 * fused.loss.abs().max(1.0), "{}", what("loss"));
        assert_eq!(chunked.param_grads.len(), fused.param_grads.len());
        for ((name, c), (_, f)) in chunked.param_grads.iter().zip(&fused.param_grads) {
            assert_close_to_scale(c, f, 1e-5, &what(&format!("gradient of {name}")));
        }
        assert_close_to_scale(&chunked.latent_grad, &fused.latent_grad, 1e-5, &what("latent gradient"));
    }
}
