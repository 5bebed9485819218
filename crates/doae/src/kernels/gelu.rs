//! GELU and its derivative over slices, in parallel chunks.

use multiversion::multiversion;
use rayon::prelude::*;

use super::math;

/// Elements per parallel task.
const CHUNK: usize = 1 << 14;

#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn forward_chunk(x: &[f32], y: &mut [f32]) {
    for (y, &x) in y.iter_mut().zip(x) {
        *y = math::gelu(x);
    }
}

#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn backward_chunk(x: &[f32], grad: &[f32], dx: &mut [f32]) {
    for ((d, &x), &g) in dx.iter_mut().zip(x).zip(grad) {
        *d = g * math::gelu_grad(x);
    }
}

/// `gelu(x)`.
pub fn forward(x: &[f32]) -> Vec<f32> {
    let mut y = vec![0f32; x.len()];
    y.par_chunks_mut(CHUNK).zip(x.par_chunks(CHUNK)).for_each(|(y, x)| forward_chunk(x, y));
    y
}

/// `grad · gelu'(x)`.
///
/// # Panics
/// If `x` and `grad` differ in length.
pub fn backward(x: &[f32], grad: &[f32]) -> Vec<f32> {
    assert_eq!(x.len(), grad.len(), "gelu backward: input and gradient differ in length");
    let mut dx = vec![0f32; x.len()];
    dx.par_chunks_mut(CHUNK)
        .zip(x.par_chunks(CHUNK).zip(grad.par_chunks(CHUNK)))
        .for_each(|(dx, (x, g))| backward_chunk(x, g, dx));
    dx
}
