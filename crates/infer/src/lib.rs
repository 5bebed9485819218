//! The geometric half of reconstruction (SPEC §4), with no burn in it; the model half (latent
//! optimisation, field decoding) and the pipeline that joins them are `hairtool-reconstruct`.
//!
//! - [`fit`]: similarity transform of an LRM mesh into the template bust frame
//!   (RANSAC on landmarks, region-aware ICP).
//! - [`hairstep`]: HairStep's `param.npy` camera (a pickled dict) → [`hairtool_render::Camera`].
//! - [`lift`]: differential lifting of a 2D strand map / strokes onto the rasterised mesh
//!   (`O_proj`, `C_proj`).
//! - [`surface`]: the input mesh closed if open and united with the bust (the SDF target).
//! - [`targets`]: the SDF pool and the lifted observations the latent optimisation fits.
//! - [`omega`]: Ω, the grid nodes the field is decoded at.
//! - [`field`]: the sparse orientation field decoded inside the mesh (Ω); [`oracle`]: the
//!   field of ground-truth strands at the same nodes (the extraction's upper bound).
//! - [`correct`]: surface-guided correction (paper Algorithm 1).
//! - [`extract`]: hybrid strand extraction (mean-shift, tracing, guided growing, advection).
//! - [`agreement`]: the paper's Table 2 (image agreement) and the 3D orientation error.

pub mod agreement;
pub mod correct;
pub mod extract;
pub mod field;
pub mod fit;
pub mod hairstep;
pub mod lift;
pub mod omega;
pub mod oracle;
pub mod surface;
pub mod targets;

pub use field::Field;
