//! Strand hairstyles in memory and on disk.
//!
//! A [`Hairstyle`] is a set of polylines (strands) in metres, each running root → tip, stored
//! flat: all points in one array and one offset per strand. Readers and writers for the formats
//! of the public hair datasets live in [`formats`]; [`stats`] summarises a hairstyle, [`frames`]
//! moves it between dataset frames, [`tags`] labels its style (curliness, length), and [`edit`]
//! resamples, subsamples and filters its strands.

pub mod atomic;
pub mod bytes;
pub mod edit;
pub mod fixtures;
pub mod formats;
pub mod frames;
pub mod hairstyle;
pub mod stats;
pub mod tags;

pub use formats::{read_strands, write_strands, FormatError, ReadOptions, StrandFormat, WriteOptions};
pub use hairstyle::Hairstyle;
pub use stats::HairStats;
pub use tags::StyleTags;
