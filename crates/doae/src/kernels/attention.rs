//! Fused multi-head attention, forward and backward, on row-major `f32` slices.
//!
//! The layout is the one the model's projections produce, so no head is ever transposed or
//! copied: queries `[batch, nq, width]`, keys and values side by side in one
//! `[batch, nk, 2·width]` tensor (keys in columns `0..width`, values in `width..2·width`), head
//! `h` in columns `h·d .. (h+1)·d` of each, `width = heads·d`. Scores are scaled by `1/√d`.
//!
//! Like flash attention, the `[nq, nk]` score matrix is never stored whole: each task takes a
//! block of query rows of one head, whose scores fit in L2, and the forward keeps only the
//! output and each row's log-sum-exp. The backward recomputes the block's probabilities from
//! the log-sum-exp and accumulates
//!
//! ```text
//! P  = exp(s·Q Kᵀ − lse)        dV += Pᵀ dO         dP = dO Vᵀ
//! D  = rowsum(dO ⊙ O)            dS = P ⊙ (dP − D)
//! dQ = s·dS K                    dK += s·dSᵀ Q
//! ```
//!
//! Work runs on rayon's pool: the forward over (batch, head, row block), the backward over
//! (batch, head, row group) with per-task key/value gradients summed at the end.

use gemm::{gemm, Parallelism};
use multiversion::multiversion;
use rayon::prelude::*;

use super::math::exp_neg;

/// Score elements per row block (1 MiB of f32). Smaller blocks fit L2 better, but every
/// block repacks the head's keys and values inside `gemm`; on the peer's configuration
/// (nk 512) training steps took 3.04 / 2.69 / 2.57 / 2.53 s at 32 k / 64 k / 128 k / 256 k.
const SCORE_BLOCK: usize = 256 * 1024;

/// The sizes of one attention call.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AttentionDims {
    pub batch: usize,
    /// Query rows per batch element.
    pub nq: usize,
    /// Key/value rows per batch element.
    pub nk: usize,
    pub heads: usize,
    pub head_dim: usize,
}

impl AttentionDims {
    /// `heads · head_dim`.
    pub fn width(&self) -> usize {
        self.heads * self.head_dim
    }

    fn scale(&self) -> f32 {
        1.0 / (self.head_dim as f32).sqrt()
    }

    fn block_rows(&self) -> usize {
        (SCORE_BLOCK / self.nk.max(1)).clamp(8, 1024).min(self.nq.max(1))
    }

    fn check(&self, q: &[f32], kv: &[f32]) {
        let w = self.width();
        assert!(self.nk > 0 && self.head_dim > 0, "attention needs keys and a head width: {self:?}");
        assert_eq!(q.len(), self.batch * self.nq * w, "queries are not [batch, nq, width] for {self:?}");
        assert_eq!(kv.len(), self.batch * self.nk * 2 * w, "keys/values are not [batch, nk, 2·width] for {self:?}");
    }
}

/// The forward's results.
#[derive(Debug, Clone)]
pub struct Forward {
    /// `[batch, nq, width]`.
    pub output: Vec<f32>,
    /// Per row `max + ln Σ exp(score − max)`, `[batch, heads, nq]`; the backward needs it.
    pub log_sum_exp: Vec<f32>,
}

/// The backward's results; `None` where not asked for.
#[derive(Debug, Clone)]
pub struct Grads {
    /// `[batch, nq, width]`.
    pub queries: Option<Vec<f32>>,
    /// `[batch, nk, 2·width]`.
    pub keys_values: Option<Vec<f32>>,
}

/// A pointer shared by tasks that write disjoint parts of one buffer.
#[derive(Clone, Copy)]
struct Shared(*mut f32);
// SAFETY: every task writes its own rows/columns of the buffer (see the callers), and the
// buffer outlives the parallel loop.
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

impl Shared {
    /// The pointer (a method, so closures capture the `Send` wrapper, not the raw field).
    fn at(self, offset: usize) -> *mut f32 {
        self.0.wrapping_add(offset)
    }
}

/// `dst[m×n] = (accumulate ? dst : 0) + beta · lhs[m×k] · rhs[k×n]`, all row-major with the
/// given row strides; `lhs`/`rhs` element `(i, j)` is at `i·rs + j·cs`.
///
/// # Safety
/// Every element addressed through the sizes and strides must be in bounds, and `dst` must
/// not overlap `lhs` or `rhs`.
#[allow(clippy::too_many_arguments)]
unsafe fn matmul(
    (m, n, k): (usize, usize, usize),
    dst: *mut f32,
    dst_rs: usize,
    accumulate: bool,
    (lhs, lhs_rs, lhs_cs): (*const f32, usize, usize),
    (rhs, rhs_rs, rhs_cs): (*const f32, usize, usize),
    beta: f32,
) {
    // SAFETY: forwarded to the caller.
    unsafe {
        gemm(
            m,
            n,
            k,
            dst,
            1,
            dst_rs as isize,
            accumulate,
            lhs,
            lhs_cs as isize,
            lhs_rs as isize,
            rhs,
            rhs_cs as isize,
            rhs_rs as isize,
            if accumulate { 1.0 } else { 0.0 },
            beta,
            false,
            false,
            false,
            Parallelism::None,
        )
    }
}

/// `exp(S − rowmax)` of each `nk`-long row in place (not normalised); writes each row's
/// `1 / Σ` into `inv_sum` and its log-sum-exp into `lse`.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn exp_rows(scores: &mut [f32], nk: usize, inv_sum: &mut [f32], lse: &mut [f32]) {
    for ((row, inv), l) in scores.chunks_exact_mut(nk).zip(inv_sum.iter_mut()).zip(lse.iter_mut()) {
        // Sixteen lanes of partial maxima and sums: vectorises and stays deterministic.
        let mut lanes = [f32::NEG_INFINITY; 16];
        let mut chunks = row.chunks_exact(16);
        for c in &mut chunks {
            for k in 0..16 {
                lanes[k] = if c[k] > lanes[k] { c[k] } else { lanes[k] };
            }
        }
        let max = chunks.remainder().iter().chain(&lanes).copied().fold(f32::NEG_INFINITY, f32::max);
        let mut acc = [0f32; 16];
        let mut chunks = row.chunks_exact_mut(16);
        for c in &mut chunks {
            for k in 0..16 {
                c[k] = exp_neg(c[k] - max);
                acc[k] += c[k];
            }
        }
        let mut sum: f32 = acc.iter().sum();
        for v in chunks.into_remainder() {
            *v = exp_neg(*v - max);
            sum += *v;
        }
        *inv = 1.0 / sum;
        *l = max + sum.ln();
    }
}

/// `P = exp(S − lse)` row by row, in place.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn probabilities(scores: &mut [f32], nk: usize, lse: &[f32]) {
    for (row, &l) in scores.chunks_exact_mut(nk).zip(lse) {
        for v in row.iter_mut() {
            *v = exp_neg((*v - l).min(0.0));
        }
    }
}

/// `dS = P ⊙ (dP − D)` row by row, into `dp`.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn score_grads(p: &[f32], dp: &mut [f32], nk: usize, d: &[f32]) {
    for ((prow, grow), &dd) in p.chunks_exact(nk).zip(dp.chunks_exact_mut(nk)).zip(d) {
        for (g, &pv) in grow.iter_mut().zip(prow) {
            *g = pv * (*g - dd);
        }
    }
}

/// `softmax(Q Kᵀ/√d) V` per head; see the module docs for the layout.
///
/// # Panics
/// If the slices do not have the sizes of `dims`, or `nk` or `head_dim` is 0.
pub fn forward(q: &[f32], kv: &[f32], dims: AttentionDims) -> Forward {
    dims.check(q, kv);
    let AttentionDims { batch, nq, nk, heads, head_dim: d } = dims;
    let (w, scale) = (dims.width(), dims.scale());
    let mut output = vec![0f32; batch * nq * w];
    let mut log_sum_exp = vec![0f32; batch * heads * nq];
    let rows = dims.block_rows();
    let blocks = nq.div_ceil(rows);
    let (out, lse) = (Shared(output.as_mut_ptr()), Shared(log_sum_exp.as_mut_ptr()));
    (0..batch * heads * blocks).into_par_iter().for_each_init(
        || (vec![0f32; rows * nk], vec![0f32; rows]),
        |(scores, inv_sum), task| {
            let (bh, block) = (task / blocks, task % blocks);
            let (b, h) = (bh / heads, bh % heads);
            let r0 = block * rows;
            let len = rows.min(nq - r0);
            let s = &mut scores[..len * nk];
            // SAFETY: `check` fixed the slice sizes, so every offset below is in bounds; this
            // task alone writes rows r0..r0+len of head h (columns h·d..h·d+d) of `output`
            // and entries bh·nq+r0.. of `log_sum_exp`.
            unsafe {
                let q0 = q.as_ptr().add((b * nq + r0) * w + h * d);
                let k0 = kv.as_ptr().add(b * nk * 2 * w + h * d);
                let v0 = k0.add(w);
                // S = scale · Q Kᵀ: [len × nk]; Kᵀ(i, j) = K(j, i).
                matmul((len, nk, d), s.as_mut_ptr(), nk, false, (q0, w, 1), (k0, 1, 2 * w), scale);
                let l = std::slice::from_raw_parts_mut(lse.at(bh * nq + r0), len);
                let inv_sum = &mut inv_sum[..len];
                exp_rows(s, nk, inv_sum, l);
                // O = (E V) / Σ: [len × d], E the unnormalised exponentials.
                let o0 = out.at((b * nq + r0) * w + h * d);
                matmul((len, d, nk), o0, w, false, (s.as_ptr(), nk, 1), (v0, 2 * w, 1), 1.0);
                for (r, &inv) in inv_sum.iter().enumerate() {
                    for c in 0..d {
                        *o0.add(r * w + c) *= inv;
                    }
                }
            }
        },
    );
    Forward { output, log_sum_exp }
}

/// Gradients of [`forward`] given its output and log-sum-exp and the output gradient `d_out`
/// (`[batch, nq, width]`), for the queries and/or the keys/values.
///
/// # Panics
/// If the slices do not have the sizes of `dims`.
#[allow(clippy::too_many_arguments)]
pub fn backward(
    q: &[f32],
    kv: &[f32],
    (o, lse): (&[f32], &[f32]),
    d_out: &[f32],
    dims: AttentionDims,
    want_queries: bool,
    want_keys_values: bool,
) -> Grads {
    dims.check(q, kv);
    let AttentionDims { batch, nq, nk, heads, head_dim: d } = dims;
    let (w, scale) = (dims.width(), dims.scale());
    assert_eq!(o.len(), q.len(), "attention output does not match {dims:?}");
    assert_eq!(d_out.len(), q.len(), "attention output gradient does not match {dims:?}");
    assert_eq!(lse.len(), batch * heads * nq, "log-sum-exp does not match {dims:?}");
    let mut dq = want_queries.then(|| vec![0f32; q.len()]);
    if !want_queries && !want_keys_values {
        return Grads { queries: None, keys_values: None };
    }
    let rows = dims.block_rows();
    let blocks = nq.div_ceil(rows);
    // Enough tasks for every thread; each group of row blocks of one head has its own dK, dV.
    let groups = (2 * rayon::current_num_threads()).div_ceil((batch * heads).max(1)).clamp(1, blocks.max(1));
    let per_group = blocks.div_ceil(groups);
    let dq_ptr = dq.as_mut().map(|v| Shared(v.as_mut_ptr()));
    let partials: Vec<(usize, Vec<f32>)> = (0..batch * heads * groups)
        .into_par_iter()
        .map(|task| {
            let (bh, group) = (task / groups, task % groups);
            let (b, h) = (bh / heads, bh % heads);
            // dK in rows 0..nk, dV in rows nk..2nk, each [nk × d].
            let mut local = if want_keys_values { vec![0f32; 2 * nk * d] } else { Vec::new() };
            let mut s = vec![0f32; rows * nk];
            let mut dp = vec![0f32; rows * nk];
            let mut dsum = vec![0f32; rows];
            for block in group * per_group..((group + 1) * per_group).min(blocks) {
                let r0 = block * rows;
                let len = rows.min(nq - r0);
                let (s, dp, dsum) = (&mut s[..len * nk], &mut dp[..len * nk], &mut dsum[..len]);
                for (r, dr) in dsum.iter_mut().enumerate() {
                    let at = (b * nq + r0 + r) * w + h * d;
                    *dr = d_out[at..at + d].iter().zip(&o[at..at + d]).map(|(g, y)| g * y).sum();
                }
                // SAFETY: `check` and the asserts above fixed the slice sizes, so every offset
                // is in bounds; this task alone writes rows r0..r0+len of head h of `dq`, and
                // `local`, `s`, `dp` are its own.
                unsafe {
                    let q0 = q.as_ptr().add((b * nq + r0) * w + h * d);
                    let g0 = d_out.as_ptr().add((b * nq + r0) * w + h * d);
                    let k0 = kv.as_ptr().add(b * nk * 2 * w + h * d);
                    let v0 = k0.add(w);
                    matmul((len, nk, d), s.as_mut_ptr(), nk, false, (q0, w, 1), (k0, 1, 2 * w), scale);
                    probabilities(s, nk, &lse[bh * nq + r0..bh * nq + r0 + len]);
                    if want_keys_values {
                        // dV += Pᵀ dO: [nk × d]; Pᵀ(j, r) = P(r, j).
                        let dv = local.as_mut_ptr().add(nk * d);
                        matmul((nk, d, len), dv, d, true, (s.as_ptr(), 1, nk), (g0, w, 1), 1.0);
                    }
                    // dP = dO Vᵀ: [len × nk].
                    matmul((len, nk, d), dp.as_mut_ptr(), nk, false, (g0, w, 1), (v0, 1, 2 * w), 1.0);
                    score_grads(s, dp, nk, dsum);
                    if let Some(dq) = dq_ptr {
                        // dQ = scale · dS K: [len × d].
                        let at = dq.at((b * nq + r0) * w + h * d);
                        matmul((len, d, nk), at, w, false, (dp.as_ptr(), nk, 1), (k0, 2 * w, 1), scale);
                    }
                    if want_keys_values {
                        // dK += scale · dSᵀ Q: [nk × d].
                        matmul((nk, d, len), local.as_mut_ptr(), d, true, (dp.as_ptr(), 1, nk), (q0, w, 1), scale);
                    }
                }
            }
            (bh, local)
        })
        .collect();
    let keys_values = want_keys_values.then(|| {
        let mut dkv = vec![0f32; kv.len()];
        for (bh, local) in partials {
            let (b, h) = (bh / heads, bh % heads);
            let (dk, dv) = local.split_at(nk * d);
            for j in 0..nk {
                let row = &mut dkv[(b * nk + j) * 2 * w..(b * nk + j + 1) * 2 * w];
                for c in 0..d {
                    row[h * d + c] += dk[j * d + c];
                    row[w + h * d + c] += dv[j * d + c];
                }
            }
        }
        dkv
    });
    Grads { queries: dq, keys_values }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Plain three-loop attention in f64, the oracle.
    fn reference(q: &[f32], kv: &[f32], dims: AttentionDims) -> Vec<f64> {
        let AttentionDims { batch, nq, nk, heads, head_dim: d } = dims;
        let w = dims.width();
        let scale = 1.0 / (d as f64).sqrt();
        let mut out = vec![0f64; batch * nq * w];
        for b in 0..batch {
            for h in 0..heads {
                for i in 0..nq {
                    let qi = &q[(b * nq + i) * w + h * d..][..d];
                    let scores: Vec<f64> = (0..nk)
                        .map(|j| {
                            let kj = &kv[(b * nk + j) * 2 * w + h * d..][..d];
                            qi.iter().zip(kj).map(|(a, c)| *a as f64 * *c as f64).sum::<f64>() * scale
                        })
                        .collect();
                    let max = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    let e: Vec<f64> = scores.iter().map(|s| (s - max).exp()).collect();
                    let sum: f64 = e.iter().sum();
                    for c in 0..d {
                        out[(b * nq + i) * w + h * d + c] =
                            (0..nk).map(|j| e[j] / sum * kv[(b * nk + j) * 2 * w + w + h * d + c] as f64).sum();
                    }
                }
            }
        }
        out
    }

    fn values(n: usize, seed: u32) -> Vec<f32> {
        (0..n)
            .map(|i| ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) >> 8) as f32 / 16_777_216.0 * 4.0 - 2.0)
            .collect()
    }

    #[test]
    fn forward_equals_three_loop_attention() {
        // Row counts that are not multiples of the block, one head and several.
        for dims in [
            AttentionDims { batch: 2, nq: 37, nk: 29, heads: 3, head_dim: 4 },
            AttentionDims { batch: 1, nq: 300, nk: 200, heads: 1, head_dim: 8 },
        ] {
            let q = values(dims.batch * dims.nq * dims.width(), 1);
            let kv = values(dims.batch * dims.nk * 2 * dims.width(), 2);
            let got = forward(&q, &kv, dims);
            let want = reference(&q, &kv, dims);
            for (a, b) in got.output.iter().zip(&want) {
                assert!((*a as f64 - b).abs() < 1e-5, "{a} vs {b} for {dims:?}");
            }
        }
    }

    #[test]
    fn a_nan_query_gives_a_nan_row_not_a_silent_number() {
        let dims = AttentionDims { batch: 1, nq: 3, nk: 5, heads: 1, head_dim: 2 };
        let mut q = values(6, 7);
        q[2] = f32::NAN; // row 1
        let f = forward(&q, &values(20, 8), dims);
        assert!(f.output[2].is_nan() && f.output[3].is_nan(), "{:?}", f.output);
        assert!(f.output[0].is_finite() && f.output[5].is_finite());
    }

    #[test]
    fn backward_equals_finite_differences() {
        let dims = AttentionDims { batch: 2, nq: 19, nk: 11, heads: 2, head_dim: 3 };
        let q = values(dims.batch * dims.nq * dims.width(), 3);
        let kv = values(dims.batch * dims.nk * 2 * dims.width(), 4);
        let weights = values(q.len(), 5);
        // Loss = Σ weights ⊙ output, so d_out = weights.
        let loss = |q: &[f32], kv: &[f32]| -> f64 {
            reference(q, kv, dims).iter().zip(&weights).map(|(o, w)| o * *w as f64).sum()
        };
        let f = forward(&q, &kv, dims);
        let g = backward(&q, &kv, (&f.output, &f.log_sum_exp), &weights, dims, true, true);
        let (dq, dkv) = (g.queries.expect("dq"), g.keys_values.expect("dkv"));
        // The largest |analytic − central difference| over every `step`-th entry of `x`, with
        // `eval(x')` the loss at a perturbed copy of `x`.
        let h = 1e-2f32;
        let worst_error = |x: &[f32], analytic: &[f32], step: usize, eval: &dyn Fn(&[f32]) -> f64| {
            let mut worst = 0f64;
            for (i, &a) in analytic.iter().enumerate().step_by(step) {
                let (mut plus, mut minus) = (x.to_vec(), x.to_vec());
                plus[i] += h;
                minus[i] -= h;
                let numeric = (eval(&plus) - eval(&minus)) / (2.0 * h as f64);
                worst = worst.max((a as f64 - numeric).abs());
            }
            worst
        };
        let worst = worst_error(&q, &dq, 7, &|x| loss(x, &kv)).max(worst_error(&kv, &dkv, 5, &|x| loss(&q, x)));
        assert!(worst < 2e-3, "largest gradient error {worst}");
        // Asking for one gradient gives the same values as asking for both.
        let only_kv = backward(&q, &kv, (&f.output, &f.log_sum_exp), &weights, dims, false, true);
        assert!(only_kv.queries.is_none());
        assert_eq!(only_kv.keys_values.expect("dkv"), dkv);
    }
}
