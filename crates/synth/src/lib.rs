//! Training-data synthesis (SPEC section 2): one training tuple per hairstyle.
//!
//! Steps, each in its own module, in pipeline order:
//! [`densify`] → [`hair_mesh`] (occupancy grid, closing, hole filling, marching cubes) →
//! [`union`] with the bust (manifold3d on the part of the hair that meets it) → [`salient`] (strand k-means,
//! [`kmeans`]) → [`uniform`] (grid cells with the nearest dense tangent, bust interior samples) →
//! [`queries`] (near-surface, box and hair-jitter points with signed distance; [`labels`]:
//! orientation, class and [`fibonacci`] orientation bin). [`pipeline`] runs them for one
//! hairstyle, [`run`] for a collection ([`inputs`] finds it).

pub mod cap;
pub mod config;
pub mod densify;
pub mod fibonacci;
pub mod hair_mesh;
pub mod inputs;
pub mod kmeans;
pub mod labels;
pub mod pipeline;
pub mod point_grid;
pub mod queries;
pub mod run;
pub mod salient;
pub mod uniform;
pub mod union;

pub use config::SynthConfig;
