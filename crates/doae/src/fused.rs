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
//! When any input of an operation is tracked by autodiff, all of them go through autodiff
//! (the others as constants); otherwise the plain kernel runs.

use std::sync::Arc;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, NodeGuard, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::tensor::{DType, Tensor, TensorData};

use crate::kernels::attention::{self, AttentionDims};
use crate::kernels::{gelu as gelu_kernel, layer_norm};

type Ad = Autodiff<Flex>;

/// Whether the fused kernels are used: yes unless the environment sets
/// `HAIRTOOL_FUSED_KERNELS=0` (then burn's own operations run, to compare speed or numbers).
pub fn enabled() -> bool {
    static ENABLED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ENABLED.get_or_init(|| std::env::var("HAIRTOOL_FUSED_KERNELS").map_or(true, |v| v.trim() != "0"))
}

/// Whether `t` may go to the kernels: f32, and the kernels switched on.
fn eligible<const D: usize>(t: &Tensor<D>) -> bool {
    t.dtype() == DType::F32 && enabled()
}

/// The row-major flex values of an untracked tensor, or `None` when it is not on flex.
fn plain<const D: usize>(t: &Tensor<D>) -> Option<FlexTensor> {
    t.clone().try_into_primitive::<Flex>().ok().map(|v| v.to_contiguous())
}

/// The row-major flex values of `t` and its autodiff node (a constant's when `t` is not
/// tracked), or `None` when it is not on flex.
fn tracked<const D: usize>(t: &Tensor<D>) -> Option<(FlexTensor, NodeGuard)> {
    let t = if t.is_autodiff() { t.clone() } else { t.clone().autodiff() };
    let (values, node) = t.try_into_primitive::<Ad>().ok()?.into_parts();
    Some((values.to_contiguous(), node))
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
    if !eligible(queries) || !eligible(keys_values) {
        return None;
    }
    let dims = AttentionDims { batch, nq, nk, heads, head_dim: width / heads };
    let shape = [batch, nq, width];
    if !queries.is_autodiff() && !keys_values.is_autodiff() {
        let (q, kv) = (plain(queries)?, plain(keys_values)?);
        let f = attention::forward(slice(&q), slice(&kv), dims);
        return Some(Tensor::from_primitive::<Flex>(flex(f.output, &shape)));
    }
    let ((q, q_node), (kv, kv_node)) = (tracked(queries)?, tracked(keys_values)?);
    let f = attention::forward(slice(&q), slice(&kv), dims);
    let output = flex(f.output, &shape);
    let out = match AttentionBackward.prepare::<NoCheckpointing>([q_node, kv_node]).compute_bound().stateful() {
        OpsKind::Tracked(prep) => {
            // The state shares the output's buffer (flex tensors are reference-counted).
            let state = AttentionState {
                queries: q,
                keys_values: kv,
                output: output.clone(),
                log_sum_exp: f.log_sum_exp.into(),
                dims,
            };
            prep.finish(state, output)
        }
        OpsKind::UnTracked(prep) => prep.finish(output),
    };
    Some(Tensor::from_primitive::<Ad>(out))
}

#[derive(Debug)]
struct AttentionBackward;

#[derive(Debug, Clone)]
struct AttentionState {
    queries: FlexTensor,
    keys_values: FlexTensor,
    output: FlexTensor,
    log_sum_exp: Arc<[f32]>,
    dims: AttentionDims,
}

impl Backward<Flex, 2> for AttentionBackward {
    type State = AttentionState;

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [q_parent, kv_parent] = ops.parents;
        let d_out = grads.consume::<Flex>(&ops.node).to_contiguous();
        let AttentionState { queries, keys_values, output, log_sum_exp, dims } = ops.state;
        let g = attention::backward(
            slice(&queries),
            slice(&keys_values),
            (slice(&output), &log_sum_exp),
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

/// LayerNorm over the last axis with scale `gamma` and shift `beta` (both `[n]`), as
/// `burn::nn::LayerNorm` computes it; `None` when the tensors are not on flex.
pub fn layer_norm<const D: usize>(x: &Tensor<D>, gamma: &Tensor<1>, beta: &Tensor<1>, eps: f64) -> Option<Tensor<D>> {
    let shape = x.dims();
    let [n] = gamma.dims();
    if shape[D - 1] != n || beta.dims() != [n] || n == 0 {
        return None;
    }
    if !eligible(x) || !eligible(gamma) || !eligible(beta) {
        return None;
    }
    if !x.is_autodiff() && !gamma.is_autodiff() && !beta.is_autodiff() {
        let (x, g, b) = (plain(x)?, plain(gamma)?, plain(beta)?);
        let f = layer_norm::forward(slice(&x), n, slice(&g), slice(&b), eps as f32);
        return Some(Tensor::from_primitive::<Flex>(flex(f.output, &shape)));
    }
    let ((x, x_node), (g, g_node), (b, b_node)) = (tracked(x)?, tracked(gamma)?, tracked(beta)?);
    let f = layer_norm::forward(slice(&x), n, slice(&g), slice(&b), eps as f32);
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
    mean: Arc<[f32]>,
    inv_std: Arc<[f32]>,
}

impl Backward<Flex, 3> for LayerNormBackward {
    type State = LayerNormState;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [x_parent, g_parent, b_parent] = ops.parents;
        let dy = grads.consume::<Flex>(&ops.node).to_contiguous();
        let LayerNormState { input, gamma, mean, inv_std } = ops.state;
        let n = gamma.layout().shape().num_elements();
        let want = [x_parent.is_some(), g_parent.is_some(), b_parent.is_some()];
        let g = layer_norm::backward(slice(&input), n, slice(&gamma), (&mean, &inv_std), slice(&dy), want);
        if let (Some(node), Some(dx)) = (x_parent, g.input) {
            grads.register::<Flex>(node.id, flex(dx, input.layout().shape()));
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
    if !eligible(x) {
        return None;
    }
    let shape = x.dims();
    if !x.is_autodiff() {
        let values = plain(x)?;
        return Some(Tensor::from_primitive::<Flex>(flex(gelu_kernel::forward(slice(&values)), &shape)));
    }
    let (values, node) = tracked(x)?;
    let y = flex(gelu_kernel::forward(slice(&values)), &shape);
    let out = match GeluBackward.prepare::<NoCheckpointing>([node]).compute_bound().stateful() {
        OpsKind::Tracked(prep) => prep.finish(values, y),
        OpsKind::UnTracked(prep) => prep.finish(y),
    };
    Some(Tensor::from_primitive::<Ad>(out))
}

#[derive(Debug)]
struct GeluBackward;

impl Backward<Flex, 1> for GeluBackward {
    type State = FlexTensor;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [parent] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node).to_contiguous();
        if let Some(node) = parent {
            let dx = gelu_kernel::backward(slice(&ops.state), slice(&grad));
            grads.register::<Flex>(node.id, flex(dx, ops.state.layout().shape()));
        }
    }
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
