//! Strand reconstruction (HairLRM SPEC §4) as a library: from an LRM mesh, a strand map, a
//! mask and a camera (and optionally strokes, landmarks and scalp roots) to strands, on any
//! burn device.
//!
//! - [`Reconstructor`]: a trained model on a device, a bust and the settings; `run` takes
//!   [`Inputs`] in memory and returns a [`Reconstruction`]: the strands, the field and a typed
//!   [`InferReport`]. See [`reconstructor`] for the stages.
//! - [`InputFiles`]: the same inputs read from files (`hairtool infer`'s flags).
//! - [`write_outputs`]: the output files (strands in four formats, `field.h5`, previews,
//!   `report.json`), apart from the reconstruction itself.
//! - [`case`]: synthetic cases with ground truth (`hairtool case`); [`interpolate`]: latent
//!   interpolation between two hairstyles (`hairtool interpolate`).
//! - [`model`]: loading a trained model, decoding a field, encoding strands.
//!
//! The geometry it builds on (fitting, lifting, Ω, correction, extraction, Table 2) is
//! `hairtool-infer`, with no burn in it; the latent optimisation is `hairtool_doae::optimise`.
//!
//! A synthetic case reconstructed with a tiny untrained model (load a trained one with
//! [`TrainedModel::load`]):
//!
//! ```
//! use hairtool_doae::burn::tensor::Device;
//! use hairtool_doae::DoaeConfig;
//! use hairtool_geometry::bust::{bust_sdf, is_scalp, sample_roots};
//! use hairtool_geometry::bust_file::load_bust;
//! use hairtool_procedural::{generate, AnalyticCollider, GenerateParams, Style};
//! use hairtool_reconstruct::case::{hair_surface, synthetic_case, CaseOptions};
//! use hairtool_reconstruct::{InferConfig, Reconstructor, TrainedModel};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let bust = load_bust(None)?;
//! let roots = sample_roots(&bust, 200, 0, is_scalp);
//! let hair = generate(&GenerateParams::new(Style::Straight, 0), &roots, &AnalyticCollider(bust_sdf));
//! let mut config = InferConfig::default();
//! (config.optimise.iterations, config.field_cell_mm, config.roots, config.refine) = (2, 10.0, 200, false);
//! let surface = hair_surface(&hair, &bust, &config.synth)?;
//! let case = synthetic_case(&hair, &surface, &bust, &CaseOptions { size_px: 96, ..CaseOptions::default() })?;
//!
//! let device = Device::flex();
//! let model = TrainedModel::untrained(DoaeConfig::tiny(), &device, 0);
//! let reconstructor = Reconstructor::new(model, &device, bust, config)?;
//! let result = reconstructor.run(&case.inputs)?;
//! assert_eq!(result.report.strands, result.strands.num_strands());
//! assert_eq!(result.report.first.optimise.steps, 2);
//! # Ok(())
//! # }
//! ```

pub mod case;
pub mod config;
pub mod error;
pub mod inputs;
pub mod interpolate;
pub mod model;
pub mod reconstructor;
pub mod report;
pub mod write;

pub use config::{FitMode, InferConfig};
pub use error::{ReconstructError, Result};
pub use inputs::{InputFiles, Inputs, Labels, Landmarks};
pub use model::TrainedModel;
pub use reconstructor::{keep_refinement, Reconstruction, Reconstructor};
pub use report::InferReport;
pub use write::{write_outputs, OutputOptions};
