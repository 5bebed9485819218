//! The training tuple of one hairstyle (SPEC section 2, step 8), its HDF5 file, and the
//! dataset manifest.
//!
//! One HDF5 file per hairstyle, in the sampling layout (`schema_version` 4, [`layout`]):
//!
//! | path | shape | dtype | what |
//! |---|---|---|---|
//! | `/uniform` | `[N, 7]` | f32 | `P_uniform` rows `[x, y, z, ox, oy, oz, c]` (hair c = 1, bust c = 0 with o = 0), hair and bust mixed in a seeded random order |
//! | `/salient` | `[N, 7]` | f32 | `P_salient` rows, c = 1, random order |
//! | `/query/rows` | `[Q, 7]` | f32 | supervision queries `[x, y, z, ox, oy, oz, sdf]`: hair queries interleaved by bin, then the bust's; random order within a bin |
//! | `/query/points` | `[Q, 3]` | f32 | virtual: columns 0..3 of `/query/rows` (positions) |
//! | `/query/orientation` | `[Q, 3]` | f32 | virtual: columns 3..6 (unit tangent of the nearest labelled point; 0 for bust) |
//! | `/query/sdf` | `[Q]` | f32 | virtual: column 6 (signed distance to `M_surface`, metres, negative inside) |
//! | `/query/class` | `[Q]` | u8 | 1 hair, 0 bust |
//! | `/query/bin` | `[Q]` | u16 | nearest Fibonacci anchor; bust queries get `direction_bins` |
//! | `/query/bin_counts` | `[B + 1]` | u64 | queries of bins `0..=B` (`B` = `direction_bins`, the bust's) |
//! | `/query/even` | `[R · H, 7]` | f32 | the even table: `R` rounds of one row of each of the `H` non-empty hair bins |
//! | `/mesh/vertices` | `[V, 3]` | f32 | `M_surface` = `M_hair ∪ M_bust` |
//! | `/mesh/faces` | `[F, 3]` | u32 | its triangles, counter-clockwise from outside |
//!
//! Any contiguous window of `/uniform` or `/salient` is a uniform random sample of it, any
//! window of the hair queries one stratified by bin, and any window of rounds of `/query/even`
//! the same count of every hair bin: training reads such windows ([`window`]), never whole
//! tuples.
//! Uncompressed (the default), every array is contiguous storage; with `compression` > 0 the
//! arrays are chunked ([`h5::CHUNK_ROWS`] rows per chunk) and deflated (gzip, HDF5's built-in
//! filter: h5py reads them without plugins).
//!
//! Root attributes (all strings; JSON where structured): `schema_version` (`"4"`),
//! `hairtool_version`, `name`, `source`, `frame`, `params` (every synthesis parameter as
//! JSON), one attribute per parameter (`param_<name>`), `tags` (style tags), `counts`. No
//! timestamps and no timings are stored, so the same hairstyle, parameters and seed give a
//! byte-identical file; `hairtool synth` writes per-stage times to `timings/NAME.json` beside
//! `tuples/`.

pub mod alloc;
pub mod h5;
pub mod layout;
pub mod manifest;
pub mod tuple;
pub mod window;

pub use h5::{
    read_field, read_tuple, remove_stale_temporaries, tuple_schema_version, write_field, write_tuple, DatasetError,
    FieldFile, Parts, TupleWriter,
};
pub use layout::{LayoutError, SCHEMA_VERSION};
pub use manifest::{Manifest, ManifestEntry, Split};
pub use tuple::{Queries, Tuple, TupleInfo};
pub use window::{bytes_read, index_dataset, BadTuple, QueryRows, RowSource, TupleIndex, TupleRows, WindowReader};
