//! Software rendering of strands over a bust.
//!
//! - [`camera`]: perspective and orthographic cameras (OpenCV axes, corner-origin pixels),
//!   projection and its inverse, framing presets, the camera JSON interchange format.
//! - [`raster`]: exact z-buffered rasterisation — triangles into a pixel → face map with
//!   depth and barycentrics (top-left fill rule), strands as depth-tested line capsules.
//! - [`scene`]: preview pictures (strands coloured by orientation, depth or a flat colour
//!   over a shaded bust) and galleries of views.
//! - [`orientation`]: 2D orientation maps, hair and body masks, HairStep strand-map
//!   encoding, and the image-agreement metrics of the paper's Table 2.
//! - [`mask`]: binary masks and IoU. [`png`]: atomic PNG output, format-sniffing input.
//! - [`strands`]: hairstyles as segment lists. [`synthetic`]: a helix hairstyle over an
//!   ellipsoidal head, for tests and demos.
//!
//! The world frame is the USC-HairSalon bust frame (metres, y up, face towards +z).

pub mod camera;
pub mod error;
pub mod mask;
pub mod orientation;
pub mod png;
pub mod points;
pub mod raster;
pub mod scene;
pub mod strands;
pub mod synthetic;

pub use camera::{Camera, Lens, Projection, View};
pub use error::RenderError;
pub use mask::{iou, Mask};
pub use orientation::{
    angular_error, line_orientation_error_deg, orientation_error_deg, render_orientation_map, AngleMode, AngularError,
    OrientationMap, StrandMapAxes,
};
pub use raster::{render_face_map, FaceMap, LineMap};
pub use scene::{render_gallery, render_view, ColorMode, Gallery, RenderStyle};
