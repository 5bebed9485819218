//! The geometric half of `hairtool infer` (SPEC §4); the model half (latent optimisation,
//! field decoding) lives in the app on top of `hairtool-doae`.
//!
//! - [`fit`]: similarity transform of an LRM mesh into the template bust frame
//!   (RANSAC on landmarks, region-aware ICP).
//! - [`hairstep`]: HairStep's `param.npy` camera (a pickled dict) → [`hairtool_render::Camera`].
//! - [`lift`]: differential lifting of a 2D strand map / strokes onto the rasterised mesh
//!   (`O_proj`, `C_proj`).
//! - [`field`]: the sparse orientation field decoded inside the mesh (Ω).
//! - [`correct`]: surface-guided correction (paper Algorithm 1).
//! - [`extract`]: hybrid strand extraction (mean-shift, tracing, guided growing, advection).

pub mod correct;
pub mod extract;
pub mod field;
pub mod fit;
pub mod hairstep;
pub mod lift;

pub use field::Field;
