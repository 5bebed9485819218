//! The model's multi-head attention: the fused kernel on flex ([`crate::fused::attention`]),
//! and on every other backend a memory-bounded reference built from burn's tensor operations.
//!
//! burn 0.22's attention materialises the `[batch, heads, queries, tokens]` scores, and its
//! autodiff keeps three tensors of that size for the backward (the shifted scores, their
//! exponentials and the probabilities). The memory-bounded path computes the same attention
//! `queries_per_chunk` query rows at a time (each row's softmax needs only that row, so the
//! chunks are exact) as **one autodiff node** that keeps only its inputs, its output and each
//! row's log-sum-exp, and recomputes every chunk's probabilities in the backward (the
//! flash-attention backward, one chunk of score rows at a time):
//!
//! ```text
//! forward, per chunk c:  S = Q_c Kᵀ/√d,  m = max S,  E = exp(S − m),  l = Σ E
//!                        O_c = E V / l,  lse_c = m + ln l
//! backward:              δ = rowsum(dO ⊙ O);  per chunk: P = exp(S − lse_c)
//!                        dV += Pᵀ dO_c,  dS = P ⊙ (dO_c Vᵀ − δ_c),
//!                        dQ_c = dS K/√d,  dK += dSᵀ Q_c/√d
//! ```
//!
//! The chunk is as many query rows as keep one score block `[batch, heads, chunk, tokens]`
//! under [`SCORE_BLOCK_BYTES`] (or `HAIRTOOL_ATTENTION_BLOCK_MIB`). Peak memory for the
//! paper's decoder cross-attention (batch 8, 12 heads, 8 192 queries, 2 048 latent tokens,
//! f32), computed from the shapes: unchunked, one score tensor is 8·12·8192·2048·4 B = 6.44 GB
//! and the graph keeps three (19.3 GB); chunked, a chunk is ⌊256 MiB / (8·12·2048·4 B)⌋ = 341
//! queries, its score block 8·12·341·2048·4 B = 268 MB, at most about four blocks (S or P, dP,
//! dS and a temporary) live at once (1.07 GB), the node keeping only Q, K/V and O
//! (`[8, 8192, 768]` or smaller, 201 MB each) and the log-sum-exp (3.1 MB).

use std::cell::Cell;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::{BalancedCheckpointing, CheckpointStrategy, NoCheckpointing};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::{Autodiff, Backend, DispatchKindConversion, DispatchTensor, Flex};
use burn::tensor::Tensor;

/// Budget of one score block `[batch, heads, chunk, tokens]` on the memory-bounded path.
pub const SCORE_BLOCK_BYTES: usize = 256 << 20;

/// The score-block budget: [`SCORE_BLOCK_BYTES`], or `HAIRTOOL_ATTENTION_BLOCK_MIB` MiB when
/// the environment sets it (to trade memory for fewer, larger products on a GPU).
pub fn score_block_bytes() -> usize {
    static BYTES: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *BYTES.get_or_init(|| {
        std::env::var("HAIRTOOL_ATTENTION_BLOCK_MIB")
            .ok()
            .and_then(|v| v.trim().parse::<usize>().ok())
            .filter(|&mib| mib > 0)
            .map_or(SCORE_BLOCK_BYTES, |mib| mib << 20)
    })
}

/// How many query rows keep a `[batch, heads, rows, tokens]` block of `value_bytes`-byte
/// scores within `budget_bytes` (at least one).
pub fn queries_per_chunk(batch: usize, heads: usize, tokens: usize, value_bytes: usize, budget_bytes: usize) -> usize {
    let row_bytes = (batch * heads * tokens * value_bytes).max(1);
    (budget_bytes / row_bytes).max(1)
}

thread_local! {
    /// Set by [`with_memory_bounded_attention`]: the chunk the model's attention uses on flex
    /// instead of the fused kernel.
    static FORCED_CHUNK: Cell<Option<usize>> = const { Cell::new(None) };
}

/// Runs `f` with the model's attention on the memory-bounded path even on flex, in chunks of
/// `queries_per_chunk` queries, so the path GPUs take is tested and compared on the CPU. Only
/// the calling thread is affected; the fused kernels for GELU and LayerNorm still run.
pub fn with_memory_bounded_attention<R>(queries_per_chunk: usize, f: impl FnOnce() -> R) -> R {
    struct Restore(Option<usize>);
    impl Drop for Restore {
        fn drop(&mut self) {
            FORCED_CHUNK.with(|c| c.set(self.0));
        }
    }
    let _restore = Restore(FORCED_CHUNK.with(|c| c.replace(Some(queries_per_chunk.max(1)))));
    f()
}

/// The model's attention: the fused flex kernel where it applies, else [`memory_bounded`]
/// with the chunk of [`score_block_bytes`].
///
/// # Shapes
/// - `q`: `[batch, nq, width]`, `kv`: `[batch, nk, 2·width]` (keys, then values) → `[batch, nq, width]`
pub fn multi_head(q: &Tensor<3>, kv: &Tensor<3>, heads: usize) -> Tensor<3> {
    let forced = FORCED_CHUNK.with(Cell::get);
    if forced.is_none() {
        if let Some(o) = crate::fused::attention(q, kv, heads) {
            return o;
        }
    }
    let chunk = forced.unwrap_or_else(|| {
        let [batch, _, _] = q.dims();
        queries_per_chunk(batch, heads, kv.dims()[1], q.dtype().size(), score_block_bytes())
    });
    memory_bounded(q, kv, heads, chunk)
}

/// Multi-head attention from burn's operations, `queries_per_chunk` queries at a time, in the
/// layout of [`crate::fused::attention`]: head `h` in columns `h·d..(h+1)·d` of the queries,
/// of the keys (first `width` columns of `kv`) and of the values (the rest); scores scaled by
/// `1/√d`. With autodiff on flex or a CubeCL backend (wgpu, cuda) it is one node that keeps no
/// scores (module docs); on other autodiff backends the chunks are recorded op by op, which
/// bounds the forward only.
///
/// # Shapes
/// - `q`: `[batch, nq, width]`, `kv`: `[batch, nk, 2·width]` → `[batch, nq, width]`
///
/// # Panics
/// When the shapes disagree (batch, `2·width`) or `heads` does not divide `width`.
pub fn memory_bounded(q: &Tensor<3>, kv: &Tensor<3>, heads: usize, queries_per_chunk: usize) -> Tensor<3> {
    let [batch, _, width] = q.dims();
    let [kv_batch, _, kv_width] = kv.dims();
    assert!(
        kv_batch == batch && kv_width == 2 * width && heads > 0 && width % heads == 0,
        "attention shapes: queries {:?}, keys/values {:?}, {heads} heads",
        q.dims(),
        kv.dims()
    );
    let chunk = queries_per_chunk.max(1);
    if !q.is_autodiff() && !kv.is_autodiff() {
        return forward(q, kv, heads, chunk).output;
    }
    if let Some(o) = tracked::<Flex, NoCheckpointing>(q, kv, heads, chunk)
        .or_else(|| tracked::<Flex, BalancedCheckpointing>(q, kv, heads, chunk))
    {
        return o;
    }
    #[cfg(any(feature = "wgpu", feature = "cuda"))]
    if let Some(o) = tracked::<burn::backend::Cube, NoCheckpointing>(q, kv, heads, chunk)
        .or_else(|| tracked::<burn::backend::Cube, BalancedCheckpointing>(q, kv, heads, chunk))
    {
        return o;
    }
    #[cfg(feature = "tch")]
    #[allow(deprecated)] // burn 0.22 marks burn-tch deprecated; it is the GPU build the lent machines run
    if let Some(o) = tracked::<burn::backend::LibTorch, NoCheckpointing>(q, kv, heads, chunk)
        .or_else(|| tracked::<burn::backend::LibTorch, BalancedCheckpointing>(q, kv, heads, chunk))
    {
        return o;
    }
    recorded(q, kv, heads, chunk)
}

/// The chunks recorded op by op on the autodiff graph (a backend without a node of ours).
fn recorded(q: &Tensor<3>, kv: &Tensor<3>, heads: usize, chunk: usize) -> Tensor<3> {
    let nq = q.dims()[1];
    let parts = (0..nq)
        .step_by(chunk)
        .map(|start| {
            crate::model::attend_reference(q.clone().narrow(1, start, chunk.min(nq - start)), kv.clone(), heads)
        })
        .collect();
    Tensor::cat(parts, 1)
}

/// `[batch, n, heads·d]` → `[batch, heads, n, d]`.
fn split_heads(x: Tensor<3>, heads: usize) -> Tensor<4> {
    let [batch, n, width] = x.dims();
    x.reshape([batch, n, heads, width / heads]).swap_dims(1, 2)
}

/// `[batch, heads, n, d]` → `[batch, n, heads·d]`.
fn merge_heads(x: Tensor<4>) -> Tensor<3> {
    let [batch, heads, n, d] = x.dims();
    x.swap_dims(1, 2).reshape([batch, n, heads * d])
}

/// Keys and values `[batch, heads, nk, d]` of `kv` `[batch, nk, 2·width]`.
fn keys_values(kv: &Tensor<3>, heads: usize) -> (Tensor<4>, Tensor<4>) {
    let width = kv.dims()[2] / 2;
    (split_heads(kv.clone().narrow(2, 0, width), heads), split_heads(kv.clone().narrow(2, width, width), heads))
}

/// The chunk ranges `(start, len)` over `n` rows.
fn chunks(n: usize, chunk: usize) -> impl Iterator<Item = (usize, usize)> {
    (0..n).step_by(chunk).map(move |start| (start, chunk.min(n - start)))
}

/// What the forward keeps for the backward.
#[derive(Debug, Clone)]
struct Forward {
    /// `[batch, nq, width]`
    output: Tensor<3>,
    /// `[batch, heads, nq, 1]`
    log_sum_exp: Tensor<4>,
}

/// The chunked forward on tensors that are not tracked (any backend).
fn forward(q: &Tensor<3>, kv: &Tensor<3>, heads: usize, chunk: usize) -> Forward {
    let width = q.dims()[2];
    let scale = 1.0 / ((width / heads) as f64).sqrt();
    let q = split_heads(q.clone(), heads); // [batch, heads, nq, d]
    let (k, v) = keys_values(kv, heads); // [batch, heads, nk, d]
    let k_t = k.swap_dims(2, 3); // [batch, heads, d, nk]
    let (mut outputs, mut lse) = (Vec::new(), Vec::new());
    for (start, len) in chunks(q.dims()[2], chunk) {
        let s = q.clone().narrow(2, start, len).matmul(k_t.clone()).mul_scalar(scale); // [batch, heads, len, nk]
        let m = s.clone().max_dim(3); // [batch, heads, len, 1]
        let e = (s - m.clone()).exp();
        let l = e.clone().sum_dim(3); // [batch, heads, len, 1]
        outputs.push(e.matmul(v.clone()) / l.clone()); // [batch, heads, len, d]
        lse.push(m + l.log());
    }
    Forward { output: merge_heads(Tensor::cat(outputs, 2)), log_sum_exp: Tensor::cat(lse, 2) }
}

/// The gradients of the queries and the keys/values (those asked for).
fn backward(
    q: &Tensor<3>,
    kv: &Tensor<3>,
    saved: &Forward,
    d_out: Tensor<3>,
    heads: usize,
    chunk: usize,
    want: [bool; 2],
) -> (Option<Tensor<3>>, Option<Tensor<3>>) {
    let width = q.dims()[2];
    let scale = 1.0 / ((width / heads) as f64).sqrt();
    let q = split_heads(q.clone(), heads); // [batch, heads, nq, d]
    let (k, v) = keys_values(kv, heads); // [batch, heads, nk, d]
    let (k_t, v_t) = (k.clone().swap_dims(2, 3), v.clone().swap_dims(2, 3)); // [batch, heads, d, nk]
    let d_out = split_heads(d_out, heads); // [batch, heads, nq, d]
    let delta = (d_out.clone() * split_heads(saved.output.clone(), heads)).sum_dim(3); // [batch, heads, nq, 1]
    let (mut dq, mut dk, mut dv) = (Vec::new(), None::<Tensor<4>>, None::<Tensor<4>>);
    let accumulate = |sum: Option<Tensor<4>>, x: Tensor<4>| {
        Some(match sum {
            Some(sum) => sum + x,
            None => x,
        })
    };
    for (start, len) in chunks(q.dims()[2], chunk) {
        let q_c = q.clone().narrow(2, start, len); // [batch, heads, len, d]
        let d_out_c = d_out.clone().narrow(2, start, len);
        let s = q_c.clone().matmul(k_t.clone()).mul_scalar(scale); // [batch, heads, len, nk]
        let p = (s - saved.log_sum_exp.clone().narrow(2, start, len)).exp();
        if want[1] {
            dv = accumulate(dv, p.clone().swap_dims(2, 3).matmul(d_out_c.clone()));
            // [batch, heads, nk, d]
        }
        let ds = p * (d_out_c.matmul(v_t.clone()) - delta.clone().narrow(2, start, len)); // [batch, heads, len, nk]
        if want[0] {
            dq.push(ds.clone().matmul(k.clone()).mul_scalar(scale)); // [batch, heads, len, d]
        }
        if want[1] {
            dk = accumulate(dk, ds.swap_dims(2, 3).matmul(q_c)); // [batch, heads, nk, d]
        }
    }
    let dq = want[0].then(|| merge_heads(Tensor::cat(dq, 2)));
    let dkv = match (dk, dv) {
        (Some(dk), Some(dv)) => Some(Tensor::cat(vec![merge_heads(dk.mul_scalar(scale)), merge_heads(dv)], 2)),
        _ => None,
    };
    (dq, dkv)
}

/// The memory-bounded attention as one autodiff node on `Autodiff<B, C>`, or `None` when the
/// tensors are not on that backend.
fn tracked<B: Backend, C: CheckpointStrategy>(
    q: &Tensor<3>,
    kv: &Tensor<3>,
    heads: usize,
    chunk: usize,
) -> Option<Tensor<3>>
where
    DispatchTensor: DispatchKindConversion<B> + DispatchKindConversion<Autodiff<B, C>>,
{
    let inner = |t: &Tensor<3>| {
        let t = if t.is_autodiff() { t.clone() } else { t.clone().autodiff() };
        let (values, node) = t.try_into_primitive::<Autodiff<B, C>>().ok()?.into_parts();
        Some((Tensor::<3>::from_primitive::<B>(values), node))
    };
    let ((q, q_node), (kv, kv_node)) = (inner(q)?, inner(kv)?);
    let saved = forward(&q, &kv, heads, chunk);
    let output = saved.output.clone().try_into_primitive::<B>().ok()?;
    let out = match MemoryBoundedBackward.prepare::<C>([q_node, kv_node]).compute_bound().stateful() {
        OpsKind::Tracked(prep) => prep.finish(State { q, kv, saved, heads, chunk }, output),
        OpsKind::UnTracked(prep) => prep.finish(output),
    };
    Some(Tensor::from_primitive::<Autodiff<B, C>>(out))
}

#[derive(Debug)]
struct MemoryBoundedBackward;

/// The node's state: inputs, output and log-sum-exp on the inner backend (no scores).
#[derive(Debug, Clone)]
struct State {
    q: Tensor<3>,
    kv: Tensor<3>,
    saved: Forward,
    heads: usize,
    chunk: usize,
}

impl<B: Backend> Backward<B, 2> for MemoryBoundedBackward
where
    DispatchTensor: DispatchKindConversion<B>,
{
    type State = State;

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [q_parent, kv_parent] = ops.parents;
        let d_out = Tensor::<3>::from_primitive::<B>(grads.consume::<B>(&ops.node));
        let State { q, kv, saved, heads, chunk } = ops.state;
        let want = [q_parent.is_some(), kv_parent.is_some()];
        let (dq, dkv) = backward(&q, &kv, &saved, d_out, heads, chunk, want);
        let primitive = |t: Tensor<3>| t.try_into_primitive::<B>().expect("gradients stay on the inputs' backend");
        if let (Some(node), Some(dq)) = (q_parent, dq) {
            grads.register::<B>(node.id, primitive(dq));
        }
        if let (Some(node), Some(dkv)) = (kv_parent, dkv) {
            grads.register::<B>(node.id, primitive(dkv));
        }
    }
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Device, TensorData};

    use super::*;

    /// On flex with autodiff the attention is our single node, not the op-by-op chunks, with
    /// either checkpointing strategy.
    #[test]
    fn attention_is_one_node_on_flex_autodiff() {
        let values = |n: usize| (0..n).map(|i| ((i * 37 % 101) as f32 / 101.0 - 0.5) * 2.0).collect::<Vec<_>>();
        let inputs = |device: &Device| {
            let q = Tensor::<3>::from_data(TensorData::new(values(2 * 9 * 8), [2, 9, 8]), device).require_grad();
            (q, Tensor::<3>::from_data(TensorData::new(values(2 * 5 * 16), [2, 5, 16]), device))
        };
        let (q, kv) = inputs(&Device::flex().autodiff());
        assert!(tracked::<Flex, NoCheckpointing>(&q, &kv, 2, 4).is_some());
        assert!(tracked::<Flex, BalancedCheckpointing>(&q, &kv, 2, 4).is_none());
        let (q, kv) = inputs(&Device::flex().autodiff().gradient_checkpointing());
        assert!(tracked::<Flex, BalancedCheckpointing>(&q, &kv, 2, 4).is_some());
    }
}
