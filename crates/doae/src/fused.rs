//! burn operations for the flex CPU backend backed by [`crate::kernels`]: fused multi-head
//! attention, GELU and LayerNorm, each a single autodiff node with its own backward.
//!
//! burn 0.22 records attention in training as matmul → softmax (five ops) → matmul, storing
//! the `[nq, nk]` scores of every head for the backward, and computes GELU with a scalar
//! `erf`; in the peer's training step those were over half the time. Here each is one node:
//! attention keeps only its output and per-row log-sum-exp and recomputes the probabilities
//! block by block in the backward (as PyTorch's CPU flash attention does); GELU keeps its
//! input. burn's autodiff also has no LayerNorm of its own (it records the mean/variance/
//! normalise/scale/shift chain, 3–6× PyTorch's time); here it is one node keeping the input
//! and each row's mean and 1/σ.
//!
//! The functions return `None` for tensors that are not on flex (GPUs, other dtypes): the
//! caller then uses burn's own operations, which are the reference the tests compare with.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::tensor::{DType, Tensor, TensorData};
use rayon::prelude::*;

use crate::kernels::attention::{self, AttentionDims};
use crate::kernels::layer_norm;

type Ad = Autodiff<Flex>;
type AdTensor = <Ad as burn::backend::BackendTypes>::FloatTensorPrimitive;

/// A tensor split into what the kernels need: its values and, in training, its graph side.
enum Split {
    Plain(FlexTensor),
    Tracked(AdTensor),
}

/// Whether the fused kernels are used: yes unless the environment sets
/// `HAIRTOOL_FUSED_KERNELS=0` (then burn's own operations run, to compare speed or numbers).
pub fn enabled() -> bool {
    static ENABLED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ENABLED.get_or_init(|| std::env::var("HAIRTOOL_FUSED_KERNELS").map_or(true, |v| v.trim() != "0"))
}

/// The flex primitive of `t` (autodiff or not), or `None` when `t` is not an f32 flex tensor
/// or the fused kernels are switched off.
fn split<const D: usize>(t: &Tensor<D>) -> Option<Split> {
    if t.dtype() != DType::F32 || !enabled() {
        return None;
    }
    if t.is_autodiff() {
        t.clone().try_into_primitive::<Ad>().ok().map(Split::Tracked)
    } else {
        t.clone().try_into_primitive::<Flex>().ok().map(Split::Plain)
    }
}

/// The values of a flex tensor in row-major order (a copy only when it is a strided view).
fn contiguous(t: &FlexTensor) -> FlexTensor {
    t.to_contiguous()
}

fn slice(t: &FlexTensor) -> &[f32] {
    t.as_slice::<f32>().expect("a contiguous f32 flex tensor")
}

fn flex(values: Vec<f32>, shape: &[usize]) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape.to_vec()))
}

/// Multi-head attention in the model's layout: `queries` `[batch, nq, width]` attend to
/// `keys_values` `[batch, nk, 2·width]` (keys in the first `width` columns, values in the
/// rest, head `h` in columns `h·d..(h+1)·d` of each), scores scaled by `1/√d`.
///
/// Returns `[batch, nq, width]`, or `None` when the tensors are not on flex.
pub fn attention(queries: &Tensor<3>, keys_values: &Tensor<3>, heads: usize) -> Option<Tensor<3>> {
    let [batch, nq, width] = queries.dims();
    let [kv_batch, nk, kv_width] = keys_values.dims();
    if kv_batch != batch || kv_width != 2 * width || heads == 0 || width % heads != 0 || nk == 0 {
        return None;
    }
    let dims = AttentionDims { batch, nq, nk, heads, head_dim: width / heads };
    match (split(queries)?, split(keys_values)?) {
        (Split::Plain(q), Split::Plain(kv)) => {
            let (q, kv) = (contiguous(&q), contiguous(&kv));
            let f = attention::forward(slice(&q), slice(&kv), dims);
            Some(Tensor::from_primitive::<Flex>(flex(f.output, &[batch, nq, width])))
        }
        (Split::Tracked(q), Split::Tracked(kv)) => Some(Tensor::from_primitive::<Ad>(tracked_attention(q, kv, dims))),
        // A constant on one side and a tracked tensor on the other: make both autodiff.
        _ => {
            let q = split(&lift(queries))?;
            let kv = split(&lift(keys_values))?;
            match (q, kv) {
                (Split::Tracked(q), Split::Tracked(kv)) => {
                    Some(Tensor::from_primitive::<Ad>(tracked_attention(q, kv, dims)))
                }
                _ => None,
            }
        }
    }
}

/// `t` as an autodiff tensor (a constant if it was not one).
fn lift<const D: usize>(t: &Tensor<D>) -> Tensor<D> {
    if t.is_autodiff() {
        t.clone()
    } else {
        t.clone().autodiff()
    }
}

#[derive(Debug)]
struct AttentionBackward;

#[derive(Debug, Clone)]
struct AttentionState {
    queries: FlexTensor,
    keys_values: FlexTensor,
    forward: std::sync::Arc<attention::Forward>,
    dims: AttentionDims,
}

impl Backward<Flex, 2> for AttentionBackward {
    type State = AttentionState;

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [q_parent, kv_parent] = ops.parents;
        let d_out = contiguous(&grads.consume::<Flex>(&ops.node));
        let AttentionState { queries, keys_values, forward, dims } = ops.state;
        let g = attention::backward(
            slice(&queries),
            slice(&keys_values),
            &forward,
            slice(&d_out),
            dims,
            q_parent.is_some(),
            kv_parent.is_some(),
        );
        if let (Some(node), Some(dq)) = (q_parent, g.queries) {
            grads.register::<Flex>(node.id, flex(dq, &[dims.batch, dims.nq, dims.width()]));
        }
        if let (Some(node), Some(dkv)) = (kv_parent, g.keys_values) {
            grads.register::<Flex>(node.id, flex(dkv, &[dims.batch, dims.nk, 2 * dims.width()]));
        }
    }
}

fn tracked_attention(q: AdTensor, kv: AdTensor, dims: AttentionDims) -> AdTensor {
    let (q_values, q_node) = q.into_parts();
    let (kv_values, kv_node) = kv.into_parts();
    let (q_values, kv_values) = (contiguous(&q_values), contiguous(&kv_values));
    let f = attention::forward(slice(&q_values), slice(&kv_values), dims);
    let shape = [dims.batch, dims.nq, dims.width()];
    match AttentionBackward.prepare::<NoCheckpointing>([q_node, kv_node]).compute_bound().stateful() {
        OpsKind::Tracked(prep) => {
            let output = flex(f.output.clone(), &shape);
            let state =
                AttentionState { queries: q_values, keys_values: kv_values, forward: std::sync::Arc::new(f), dims };
            prep.finish(state, output)
        }
        OpsKind::UnTracked(prep) => prep.finish(flex(f.output, &shape)),
    }
}

/// LayerNorm over the last axis with scale `gamma` and shift `beta` (both `[n]`), as
/// `burn::nn::LayerNorm` computes it; `None` when the tensors are not on flex.
pub fn layer_norm<const D: usize>(x: &Tensor<D>, gamma: &Tensor<1>, beta: &Tensor<1>, eps: f64) -> Option<Tensor<D>> {
    let shape = x.dims();
    let [n] = gamma.dims();
    if shape[D - 1] != n || beta.dims() != [n] || n == 0 {
        return None;
    }
    let parts = (split(x)?, split(gamma)?, split(beta)?);
    let (x, g, b) = match parts {
        (Split::Plain(x), Split::Plain(g), Split::Plain(b)) => {
            let (x, g, b) = (contiguous(&x), contiguous(&g), contiguous(&b));
            let f = layer_norm::forward(slice(&x), n, slice(&g), Some(slice(&b)), eps as f32);
            return Some(Tensor::from_primitive::<Flex>(flex(f.output, &shape)));
        }
        (Split::Tracked(x), Split::Tracked(g), Split::Tracked(b)) => (x, g, b),
        _ => match (split(&lift(x))?, split(&lift(gamma))?, split(&lift(beta))?) {
            (Split::Tracked(x), Split::Tracked(g), Split::Tracked(b)) => (x, g, b),
            _ => return None,
        },
    };
    let ((x, x_node), (g, g_node), (b, b_node)) = (x.into_parts(), g.into_parts(), b.into_parts());
    let (x, g, b) = (contiguous(&x), contiguous(&g), contiguous(&b));
    let f = layer_norm::forward(slice(&x), n, slice(&g), Some(slice(&b)), eps as f32);
    let y = flex(f.output, &shape);
    let out = match LayerNormBackward.prepare::<NoCheckpointing>([x_node, g_node, b_node]).compute_bound().stateful() {
        OpsKind::Tracked(prep) => {
            let state = LayerNormState { input: x, gamma: g, mean: f.mean.into(), inv_std: f.inv_std.into() };
            prep.finish(state, y)
        }
        OpsKind::UnTracked(prep) => prep.finish(y),
    };
    Some(Tensor::from_primitive::<Ad>(out))
}

#[derive(Debug)]
struct LayerNormBackward;

#[derive(Debug, Clone)]
struct LayerNormState {
    input: FlexTensor,
    gamma: FlexTensor,
    mean: std::sync::Arc<[f32]>,
    inv_std: std::sync::Arc<[f32]>,
}

impl Backward<Flex, 3> for LayerNormBackward {
    type State = LayerNormState;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [x_parent, g_parent, b_parent] = ops.parents;
        let dy = contiguous(&grads.consume::<Flex>(&ops.node));
        let LayerNormState { input, gamma, mean, inv_std } = ops.state;
        let n = gamma.layout().shape().num_elements();
        let want = [x_parent.is_some(), g_parent.is_some(), b_parent.is_some()];
        let g = layer_norm::backward(slice(&input), n, slice(&gamma), (&mean, &inv_std), slice(&dy), want);
        if let (Some(node), Some(dx)) = (x_parent, g.input) {
            grads.register::<Flex>(node.id, flex(dx, &input.layout().shape().to_vec()));
        }
        if let (Some(node), Some(dg)) = (g_parent, g.gamma) {
            grads.register::<Flex>(node.id, flex(dg, &[n]));
        }
        if let (Some(node), Some(db)) = (b_parent, g.beta) {
            grads.register::<Flex>(node.id, flex(db, &[n]));
        }
    }
}

/// GELU (the exact erf form, as `burn::tensor::activation::gelu` and PyTorch's default), or
/// `None` when `x` is not on flex.
pub fn gelu<const D: usize>(x: &Tensor<D>) -> Option<Tensor<D>> {
    let shape = x.dims();
    match split(x)? {
        Split::Plain(t) => Some(Tensor::from_primitive::<Flex>(flex(gelu_values(slice(&contiguous(&t))), &shape))),
        Split::Tracked(t) => {
            let (values, node) = t.into_parts();
            let values = contiguous(&values);
            let y = flex(gelu_values(slice(&values)), &shape);
            let out = match GeluBackward.prepare::<NoCheckpointing>([node]).compute_bound().stateful() {
                OpsKind::Tracked(prep) => prep.finish(values, y),
                OpsKind::UnTracked(prep) => prep.finish(y),
            };
            Some(Tensor::from_primitive::<Ad>(out))
        }
    }
}

#[derive(Debug)]
struct GeluBackward;

impl Backward<Flex, 1> for GeluBackward {
    type State = FlexTensor;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [parent] = ops.parents;
        let grad = contiguous(&grads.consume::<Flex>(&ops.node));
        if let Some(node) = parent {
            let shape = ops.state.layout().shape().to_vec();
            let dx = gelu_grads(slice(&ops.state), slice(&grad));
            grads.register::<Flex>(node.id, flex(dx, &shape));
        }
    }
}

/// Elements per parallel task of the elementwise kernels.
const ELEMENTWISE_CHUNK: usize = 1 << 14;

fn gelu_values(x: &[f32]) -> Vec<f32> {
    let mut y = vec![0f32; x.len()];
    y.par_chunks_mut(ELEMENTWISE_CHUNK)
        .zip(x.par_chunks(ELEMENTWISE_CHUNK))
        .for_each(|(y, x)| crate::kernels::gelu::forward(x, y));
    y
}

fn gelu_grads(x: &[f32], grad: &[f32]) -> Vec<f32> {
    let mut dx = vec![0f32; x.len()];
    dx.par_chunks_mut(ELEMENTWISE_CHUNK)
        .zip(x.par_chunks(ELEMENTWISE_CHUNK).zip(grad.par_chunks(ELEMENTWISE_CHUNK)))
        .for_each(|(dx, (x, g))| crate::kernels::gelu::backward(x, g, dx));
    dx
}

#[cfg(test)]
mod tests {
    use burn::tensor::activation::gelu as burn_gelu;
    use burn::tensor::Device;

    use super::*;
    use crate::model::{attend_reference, tensor_vec};

    fn data(n: usize, seed: usize) -> Vec<f32> {
        (0..n).map(|i| (((i * 7919 + seed * 104_729) % 1_000) as f32 / 1_000.0 - 0.5) * 3.0).collect()
    }

    fn close(a: &[f32], b: &[f32], tol: f32, what: &str) {
        assert_eq!(a.len(), b.len(), "{what}: lengths");
        let worst = a.iter().zip(b).map(|(x, y)| (x - y).abs() / y.abs().max(1.0)).fold(0f32, f32::max);
        assert!(worst < tol, "{what}: largest difference {worst}");
    }

    /// Attention value and the gradients of upstream tensors equal burn's own operations,
    /// with queries and keys/values tracked, and with only keys/values tracked (the latent
    /// optimisation's case).
    #[test]
    fn attention_matches_burns_operations_in_value_and_gradient() {
        let device = Device::flex().autodiff();
        let (batch, nq, nk, width, heads) = (2, 45, 23, 12, 3);
        for track_queries in [true, false] {
            let run = |fused: bool| {
                let q =
                    Tensor::<3>::from_data(TensorData::new(data(batch * nq * width, 1), [batch, nq, width]), &device);
                let q = if track_queries { q.require_grad() } else { q };
                let kv = Tensor::<3>::from_data(
                    TensorData::new(data(batch * nk * 2 * width, 2), [batch, nk, 2 * width]),
                    &device,
                )
                .require_grad();
                // Upstream ops, so the gradients flow through the graph on both sides.
                let (q_in, kv_in) = (q.clone().mul_scalar(0.7), kv.clone().tanh());
                let out = if fused {
                    attention(&q_in, &kv_in, heads).expect("flex tensors")
                } else {
                    attend_reference(q_in, kv_in, heads)
                };
                let weights =
                    Tensor::<3>::from_data(TensorData::new(data(batch * nq * width, 3), [batch, nq, width]), &device);
                let grads = (out.clone() * weights).sum().backward();
                let dq = q.grad(&grads).map(tensor_vec);
                (tensor_vec(out.inner()), dq, tensor_vec(kv.grad(&grads).expect("kv grad")))
            };
            let (out_f, dq_f, dkv_f) = run(true);
            let (out_r, dq_r, dkv_r) = run(false);
            close(&out_f, &out_r, 1e-5, "output");
            close(&dkv_f, &dkv_r, 1e-4, "keys/values gradient");
            assert_eq!(dq_f.is_some(), track_queries);
            if let (Some(f), Some(r)) = (dq_f, dq_r) {
                close(&f, &r, 1e-4, "queries gradient");
            }
        }
        // Without autodiff the fused forward is used as well.
        let plain = Device::flex();
        let q = Tensor::<3>::from_data(TensorData::new(data(batch * nq * width, 1), [batch, nq, width]), &plain);
        let kv =
            Tensor::<3>::from_data(TensorData::new(data(batch * nk * 2 * width, 2), [batch, nk, 2 * width]), &plain);
        let fused = tensor_vec(attention(&q, &kv, heads).expect("flex"));
        close(&fused, &tensor_vec(attend_reference(q, kv, heads)), 1e-5, "inference output");
    }

    #[test]
    fn attention_declines_shapes_it_does_not_handle() {
        let device = Device::flex();
        let q = Tensor::<3>::zeros([1, 4, 6], &device);
        assert!(attention(&q, &Tensor::<3>::zeros([1, 3, 10], &device), 2).is_none()); // not 2·width
        assert!(attention(&q, &Tensor::<3>::zeros([1, 3, 12], &device), 4).is_none()); // 6 % 4 != 0
        assert!(attention(&q, &Tensor::<3>::zeros([1, 0, 12], &device), 2).is_none());
        // no keys
    }

    #[test]
    fn layer_norm_matches_burns_in_value_and_gradient() {
        use burn::nn::LayerNormConfig;
        let device = Device::flex().autodiff();
        let (rows, n) = (300, 40); // several parallel tasks, rows not a multiple of 16 lanes
        let mut ln = LayerNormConfig::new(n).with_epsilon(1e-5).init(&device);
        // Non-trivial scale and shift.
        let leaf = |seed| Tensor::<1>::from_data(TensorData::new(data(n, seed), [n]), &device).add_scalar(1.0).detach();
        ln.gamma = burn::module::Param::from_tensor(leaf(8));
        ln.beta = Some(burn::module::Param::from_tensor(leaf(9)));
        let beta = ln.beta.as_ref().expect("bias").val();
        let run = |fused: bool| {
            let x = Tensor::<3>::from_data(
                TensorData::new(data(rows * n, 6).iter().map(|v| v * 4.0 + 1.0).collect::<Vec<_>>(), [3, rows / 3, n]),
                &device,
            )
            .require_grad();
            let y =
                if fused { layer_norm(&x, &ln.gamma.val(), &beta, 1e-5).expect("flex") } else { ln.forward(x.clone()) };
            let w = Tensor::<3>::from_data(TensorData::new(data(rows * n, 7), [3, rows / 3, n]), &device);
            let g = (y.clone() * w).sum().backward();
            let dg = tensor_vec(ln.gamma.val().grad(&g).expect("gamma grad"));
            let db = tensor_vec(beta.grad(&g).expect("beta grad"));
            (tensor_vec(y.inner()), tensor_vec(x.grad(&g).expect("x grad")), dg, db)
        };
        let (y_f, dx_f, dg_f, db_f) = run(true);
        let (y_r, dx_r, dg_r, db_r) = run(false);
        close(&y_f, &y_r, 1e-5, "layer norm");
        close(&dx_f, &dx_r, 1e-4, "input gradient");
        close(&dg_f, &dg_r, 1e-4, "gamma gradient");
        close(&db_f, &db_r, 1e-4, "beta gradient");
    }

    #[test]
    fn gelu_matches_burns_in_value_and_gradient() {
        let device = Device::flex().autodiff();
        let n = 40_000; // several parallel chunks
        let run = |fused: bool| {
            let x = Tensor::<2>::from_data(
                TensorData::new(data(n, 4).iter().map(|v| v * 3.0).collect::<Vec<_>>(), [200, 200]),
                &device,
            )
            .require_grad();
            let y = if fused { gelu(&x).expect("flex") } else { burn_gelu(x.clone()) };
            let w = Tensor::<2>::from_data(TensorData::new(data(n, 5), [200, 200]), &device);
            let g = (y.clone() * w).sum().backward();
            (tensor_vec(y.inner()), tensor_vec(x.grad(&g).expect("grad")))
        };
        let (y_f, g_f) = run(true);
        let (y_r, g_r) = run(false);
        close(&y_f, &y_r, 1e-6, "gelu");
        close(&g_f, &g_r, 1e-6, "gelu gradient");
    }
}
