//! A faster softmax for training on the flex CPU backend.
//!
//! burn's autodiff has no softmax of its own: it records the five-op decomposition
//! (max, sub, exp, sum, div), whose `exp` is flex's scalar `expf` — in the profile of a
//! training step of the peer's configuration, 15 % of all samples were `__expf_fma` on the
//! attention scores. Here the *value* is computed on the CPU by a vectorised row kernel (a
//! branch-free `exp` that LLVM vectorises, AVX2+FMA or AVX-512 where the CPU has it), and the
//! *gradient* comes from a surrogate whose Jacobian is exactly softmax's:
//!
//! ```text
//! P = softmax(s)               (constant, computed here)
//! t = P ⊙ (s − Σ_j P_j s_j)     ∂t_i/∂s_k = P_i (δ_ik − P_k)
//! y = P + (t − detach(t))       value exactly P (x − x = 0), gradient that of t
//! ```
//!
//! Other backends (GPUs) and non-autodiff tensors use burn's softmax.

use burn::tensor::activation::softmax as burn_softmax;
use burn::tensor::{Device, Tensor, TensorData};
use rayon::prelude::*;

/// Softmax over the last axis of a rank-4 tensor (attention scores).
pub fn softmax_last(scores: Tensor<4>) -> Tensor<4> {
    let device = scores.device();
    if !scores.is_autodiff() || device != Device::flex() {
        return burn_softmax(scores, 3);
    }
    let dims = scores.dims();
    let plain = scores.clone().detach().inner();
    let mut values = plain.into_data().try_into_vec_as::<f32>().expect("attention scores are f32");
    softmax_rows(&mut values, dims[3]);
    let p = Tensor::<4>::from_data(TensorData::new(values, dims), &device.inner()).autodiff(); // constant
    let weighted = (p.clone() * scores.clone()).sum_dim(3); // [.., 1]
    let t = p.clone() * (scores - weighted);
    p + (t.clone() - t.detach())
}

const LOG2E: f32 = std::f32::consts::LOG2_E;
const LN2_HI: f32 = 0.693_145_75;
const LN2_LO: f32 = 1.428_606_8e-6;

/// `exp(x)` for `x ≤ 0` (clamped at −87), about 2 ulp, branch-free so loops vectorise.
#[inline(always)]
fn exp_neg(x: f32) -> f32 {
    let x = x.max(-87.0);
    let t = x * LOG2E;
    // Round to nearest with the 1.5·2²³ trick (vectorises, unlike f32::round).
    let n = (t + 12_582_912.0) - 12_582_912.0;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    p * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

#[inline(always)]
fn rows_kernel(data: &mut [f32], row: usize) {
    for r in data.chunks_exact_mut(row) {
        let max = r.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        for v in r.iter_mut() {
            *v = exp_neg(*v - max);
        }
        // Eight partial sums: vectorises and stays deterministic.
        let mut acc = [0f32; 8];
        let mut chunks = r.chunks_exact(8);
        for c in &mut chunks {
            for k in 0..8 {
                acc[k] += c[k];
            }
        }
        let mut sum: f32 = acc.iter().sum();
        sum += chunks.remainder().iter().sum::<f32>();
        let inv = 1.0 / sum;
        for v in r.iter_mut() {
            *v *= inv;
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn rows_avx2(data: &mut [f32], row: usize) {
    rows_kernel(data, row)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn rows_avx512(data: &mut [f32], row: usize) {
    rows_kernel(data, row)
}

fn rows_dispatch(data: &mut [f32], row: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked above).
            return unsafe { rows_avx512(data, row) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA (checked above).
            return unsafe { rows_avx2(data, row) };
        }
    }
    rows_kernel(data, row)
}

/// In-place softmax of every `row`-long row, rows in parallel.
pub fn softmax_rows(data: &mut [f32], row: usize) {
    if row == 0 {
        return;
    }
    let per_task = (16_384 / row).max(1) * row;
    data.par_chunks_mut(per_task).for_each(|c| rows_dispatch(c, row));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_is_accurate() {
        let mut worst = 0f32;
        // Down to e^−80 (below, results approach the subnormal range and are ~0 for softmax).
        for i in 0..=80_000 {
            let x = -(i as f32) * 1e-3;
            let rel = (exp_neg(x) - x.exp()).abs() / x.exp();
            worst = worst.max(rel);
        }
        assert!(worst < 5e-7, "{worst}");
    }

    #[test]
    fn value_and_gradient_match_burns_softmax() {
        let device = Device::flex().autodiff();
        let data: Vec<f32> = (0..2 * 3 * 5 * 7).map(|i| ((i * 37 % 101) as f32 - 50.0) * 0.13).collect();
        let weights: Vec<f32> = (0..2 * 3 * 5 * 7).map(|i| ((i * 11 % 13) as f32 - 6.0) * 0.5).collect();
        let run = |fast: bool| {
            let s = Tensor::<4>::from_data(TensorData::new(data.clone(), [2, 3, 5, 7]), &device).require_grad();
            let w = Tensor::<4>::from_data(TensorData::new(weights.clone(), [2, 3, 5, 7]), &device);
            let y = if fast { softmax_last(s.clone()) } else { burn_softmax(s.clone(), 3) };
            let g = (y.clone() * w).sum().backward();
            (crate::model::tensor_vec(y.inner()), crate::model::tensor_vec(s.grad(&g).expect("grad")))
        };
        let (y_fast, g_fast) = run(true);
        let (y_ref, g_ref) = run(false);
        for (a, b) in y_fast.iter().zip(&y_ref).chain(g_fast.iter().zip(&g_ref)) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }
}
