//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong in this crate. Variants that concern a file carry its path,
/// printed last.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// A camera description is unusable (zero image size, non-positive focal length or scale,
    /// non-finite or singular extrinsics). Fix the camera file or the values passed in.
    #[error("invalid camera: {0}")]
    InvalidCamera(String),

    /// A camera JSON document does not follow the layout of [`crate::camera::CameraFile`]
    /// (a missing or misspelt field, a wrong type). The message names the field.
    #[error("invalid camera JSON: {message}")]
    CameraJson { message: String },

    /// Reading or parsing a camera file failed; the source says why.
    #[error("reading camera from {path:?}")]
    CameraFile {
        #[source]
        source: Box<RenderError>,
        path: PathBuf,
    },

    /// A mesh face names a vertex that does not exist. The mesh file is malformed.
    #[error("mesh face {face} refers to vertex {vertex}, but the mesh has {num_vertices} vertices")]
    InvalidMesh { face: usize, vertex: u32, num_vertices: usize },

    /// Two images or maps that must have the same size do not.
    #[error("size mismatch: {what} is {found:?} pixels but {expected:?} were expected")]
    SizeMismatch { what: String, expected: (u32, u32), found: (u32, u32) },

    /// A render or framing request cannot be met (for example nothing to frame, or an empty
    /// view list for a gallery).
    #[error("invalid render request: {0}")]
    InvalidRequest(String),

    /// File input/output failed.
    #[error("{action} {path:?}")]
    Io {
        action: &'static str,
        #[source]
        source: std::io::Error,
        path: PathBuf,
    },

    /// Encoding or decoding an image failed.
    #[error("{action} {path:?}")]
    Image {
        action: &'static str,
        #[source]
        source: image::ImageError,
        path: PathBuf,
    },
}
