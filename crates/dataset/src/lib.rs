//! The training tuple of one hairstyle (SPEC section 2, step 8), its HDF5 file, and the
//! dataset manifest.
//!
//! One HDF5 file per hairstyle:
//!
//! | path | shape | dtype | what |
//! |---|---|---|---|
//! | `/uniform` | `[N, 7]` | f32 | `P_uniform` rows `[x, y, z, ox, oy, oz, c]` (hair c = 1, bust c = 0 with o = 0) |
//! | `/salient` | `[N, 7]` | f32 | `P_salient` rows, c = 1 |
//! | `/query/points` | `[Q, 3]` | f32 | supervision query positions |
//! | `/query/sdf` | `[Q]` | f32 | signed distance to `M_surface`, metres, negative inside |
//! | `/query/orientation` | `[Q, 3]` | f32 | unit tangent of the nearest labelled point (0 for bust) |
//! | `/query/class` | `[Q]` | u8 | 1 hair, 0 bust |
//! | `/query/bin` | `[Q]` | u16 | nearest Fibonacci anchor; bust queries get `direction_bins` |
//! | `/mesh/vertices` | `[V, 3]` | f32 | `M_surface` = `M_hair ∪ M_bust` |
//! | `/mesh/faces` | `[F, 3]` | u32 | its triangles, counter-clockwise from outside |
//!
//! Root attributes (all strings; JSON where structured): `hairtool_version`, `name`,
//! `source`, `frame`, `params` (every synthesis parameter as JSON), one attribute per parameter
//! (`param_<name>`), `tags` (style tags), `counts`. No timestamps and no timings are stored, so
//! the same hairstyle, parameters and seed give a byte-identical file; `hairtool synth` writes
//! per-stage times to `timings/NAME.json` beside `tuples/`.

pub mod alloc;
pub mod h5;
pub mod manifest;
pub mod tuple;

pub use h5::{read_field, read_tuple, write_field, write_tuple, DatasetError, FieldFile, Parts, TupleWriter};
pub use manifest::{Manifest, ManifestEntry, Split};
pub use tuple::{Queries, Tuple, TupleInfo};
