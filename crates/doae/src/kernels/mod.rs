//! CPU kernels on plain `f32` slices for the flex backend's hot spots: fused multi-head
//! attention (forward and backward, never materialising the whole score matrix), GELU and
//! LayerNorm.
//!
//! [`crate::fused`] wraps them as burn autodiff operations. The elementwise loops are written
//! as plain scalar code that LLVM vectorises, compiled for AVX-512, AVX2+FMA and the baseline
//! with a runtime CPU check (the `multiversion` crate); the matrix products go through the
//! `gemm` crate, the one flex uses for `matmul`.

pub mod attention;
pub mod gelu;
pub mod layer_norm;
pub mod math;
