//! Strand hairstyles in memory and on disk.
//!
//! A [`Hairstyle`] is a set of polylines (strands) in metres, each running root → tip, stored
//! flat: all points in one array and one offset per strand. Readers and writers for the formats
//! of the public hair datasets live in [`formats`].

pub mod hairstyle;

pub use hairstyle::Hairstyle;
