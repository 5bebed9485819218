//! Mutation fuzzing: thousands of seeded random mutations (bit flips, byte overwrites with
//! 0x00 / 0xff / 0x7f, truncations, duplicated spans) of valid files of every format, fed
//! through `read_strands_from_bytes`. No input may panic or make a single allocation larger
//! than the file justifies. Failures print the seed, the file and the mutations, so they can
//! be replayed.
//!
//! `HAIRTOOL_FUZZ_SEED` (default 0x5eed) and `HAIRTOOL_FUZZ_SCALE` (a factor on the number of
//! iterations, default 1) override the run.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

mod common;

use std::fmt;
use std::io::Write;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

use common::{allocation_bound, fixture, largest_allocation};
use glam::Vec3;
use hairtool_strands::formats::{
    encode_strands, read_strands_from_bytes, NonFinitePolicy, PlyEncoding, PlyLayout, ReadOptions, StrandFormat,
    WriteOptions,
};
use hairtool_strands::Hairstyle;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One change to a file.
#[derive(Debug, Clone)]
enum Mutation {
    FlipBit { offset: usize, bit: u8 },
    Overwrite { offset: usize, len: usize, byte: u8 },
    Truncate { len: usize },
    Duplicate { start: usize, len: usize, insert_at: usize },
}

impl fmt::Display for Mutation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::FlipBit { offset, bit } => write!(f, "flip bit {bit} of byte {offset}"),
            Self::Overwrite { offset, len, byte } => write!(f, "overwrite {len} bytes at {offset} with {byte:#04x}"),
            Self::Truncate { len } => write!(f, "truncate to {len} bytes"),
            Self::Duplicate { start, len, insert_at } => {
                write!(f, "copy bytes {start}..{} to {insert_at}", start + len)
            }
        }
    }
}

impl Mutation {
    /// A random mutation of a file of `len` bytes; half the offsets fall in the first 256
    /// bytes, where headers and counts live.
    fn random(rng: &mut ChaCha8Rng, len: usize) -> Self {
        let len = len.max(1);
        let offset = |rng: &mut ChaCha8Rng| {
            if rng.random_bool(0.5) {
                rng.random_range(0..len.min(256))
            } else {
                rng.random_range(0..len)
            }
        };
        match rng.random_range(0..10) {
            0..=2 => Self::FlipBit { offset: offset(rng), bit: rng.random_range(0..8) },
            3..=6 => Self::Overwrite {
                offset: offset(rng),
                len: [1, 2, 4][rng.random_range(0..3)],
                byte: [0x00, 0xff, 0x7f][rng.random_range(0..3)],
            },
            7 => Self::Truncate { len: rng.random_range(0..len) },
            _ => {
                let start = offset(rng);
                Self::Duplicate { start, len: rng.random_range(1..=64.min(len - start)), insert_at: offset(rng) }
            }
        }
    }

    fn apply(&self, bytes: &mut Vec<u8>) {
        match *self {
            Self::FlipBit { offset, bit } => {
                if let Some(b) = bytes.get_mut(offset) {
                    *b ^= 1 << bit;
                }
            }
            Self::Overwrite { offset, len, byte } => {
                let end = (offset + len).min(bytes.len());
                if offset < end {
                    bytes[offset..end].fill(byte);
                }
            }
            Self::Truncate { len } => bytes.truncate(len),
            Self::Duplicate { start, len, insert_at } => {
                let end = (start + len).min(bytes.len());
                if start < end && insert_at <= bytes.len() {
                    let span = bytes[start..end].to_vec();
                    bytes.splice(insert_at..insert_at, span);
                }
            }
        }
    }
}

/// A valid file to mutate and the name it is read under.
struct Seed {
    name: String,
    bytes: Vec<u8>,
}

fn sample(with_empty: bool) -> Hairstyle {
    let mut strands: Vec<Vec<Vec3>> = (0..6)
        .map(|i| (0..(2 + i % 4)).map(|k| Vec3::new(i as f32 * 0.01, 1.7 - k as f32 * 0.02, 0.1)).collect())
        .collect();
    strands[3] = vec![Vec3::new(0.0, 1.8, 0.0)];
    if with_empty {
        strands.push(Vec::new());
    }
    Hairstyle::from_strands(strands)
}

fn uniform_sample() -> Hairstyle {
    Hairstyle::from_strands((0..5).map(|i| (0..4).map(|k| Vec3::new(i as f32, k as f32, 0.5)).collect::<Vec<_>>()))
}

fn encoded(name: &str, hair: &Hairstyle, format: StrandFormat, opts: WriteOptions) -> Seed {
    let bytes = encode_strands(hair, format, &opts).unwrap_or_else(|e| panic!("encoding seed {name}: {e}"));
    Seed { name: name.to_string(), bytes }
}

/// numpy's `savez_compressed` layout: a deflated `positions.npy`.
fn deflated_npz() -> Seed {
    let stored = encode_strands(&uniform_sample(), StrandFormat::Npz, &WriteOptions::default()).unwrap();
    let mut archive = zip::ZipArchive::new(std::io::Cursor::new(&stored[..])).unwrap();
    let mut npy = Vec::new();
    std::io::Read::read_to_end(&mut archive.by_name("positions.npy").unwrap(), &mut npy).unwrap();
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    zip.start_file("root_uv.npy", options).unwrap();
    zip.write_all(b"\x93NUMPY not read").unwrap();
    zip.start_file("positions.npy", options).unwrap();
    zip.write_all(&npy).unwrap();
    Seed { name: "deflated.npz".into(), bytes: zip.finish().unwrap().into_inner() }
}

fn seeds() -> Vec<Seed> {
    let mut seeds = vec![
        encoded("s.data", &sample(true), StrandFormat::UscData, WriteOptions::default()),
        encoded("s.hair", &sample(false), StrandFormat::CyHair, WriteOptions::default()),
        encoded("lower.hair", &sample(false), StrandFormat::CyHairLowercase, WriteOptions::default()),
        encoded("headerless.hair", &sample(true), StrandFormat::HeaderlessHair, WriteOptions::default()),
        encoded("s.bin", &sample(true), StrandFormat::Ct2HairBin, WriteOptions::default()),
        encoded("s.obj", &sample(false), StrandFormat::Obj, WriteOptions::default()),
        encoded("s.npz", &uniform_sample(), StrandFormat::Npz, WriteOptions::default()),
        deflated_npz(),
    ];
    for (layout, encoding, name) in [
        (PlyLayout::Hairutil, PlyEncoding::BinaryLittleEndian, "hairutil_binary.ply"),
        (PlyLayout::Hairutil, PlyEncoding::Ascii, "hairutil_ascii.ply"),
        (PlyLayout::LineSet, PlyEncoding::BinaryLittleEndian, "lineset_binary.ply"),
        (PlyLayout::LineSet, PlyEncoding::Ascii, "lineset_ascii.ply"),
    ] {
        let opts = WriteOptions { ply_layout: layout, ply_encoding: encoding, ..Default::default() };
        seeds.push(encoded(name, &uniform_sample(), StrandFormat::Ply, opts));
    }
    for real in [
        "hairutil/Bangs_100.data",
        "hairutil/Bangs_100.hair",
        "hairutil/Bangs_100.bin",
        "hairutil/Bangs_20.bin",
        "hairutil/Bangs_100_ascii.ply",
        "hairutil/Bangs_100_binary.ply",
        "hairutil/Curly_100.ply",
        "neuralhdhair/result.hair",
    ] {
        if let Some(path) = fixture(real) {
            seeds.push(Seed { name: real.to_string(), bytes: std::fs::read(path).unwrap() });
        }
    }
    seeds
}

fn env_or<T: std::str::FromStr>(key: &str, default: T) -> T {
    std::env::var(key).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// Iterations for a seed file: many for small files, fewer for big ones (parsing cost).
fn iterations(len: usize, scale: f64) -> usize {
    ((10_000_000 / len.max(1)).clamp(300, 5000) as f64 * scale) as usize
}

#[test]
fn mutated_files_of_every_format_never_panic_nor_over_allocate() {
    let seed: u64 = env_or("HAIRTOOL_FUZZ_SEED", 0x5eed);
    let scale: f64 = env_or("HAIRTOOL_FUZZ_SCALE", 1.0);
    let mut failures = Vec::new();
    let mut runs = 0usize;
    let mut rejected = 0usize;
    for (k, s) in seeds().iter().enumerate() {
        // Every seed must read before mutation, or the fuzzing would test nothing.
        read_strands_from_bytes(&s.bytes, Path::new(&s.name), &ReadOptions::default())
            .unwrap_or_else(|e| panic!("seed file {} does not read: {e}", s.name));
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (k as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
        for iteration in 0..iterations(s.bytes.len(), scale) {
            let mut bytes = s.bytes.clone();
            let mutations: Vec<Mutation> =
                (0..rng.random_range(1..=3)).map(|_| Mutation::random(&mut rng, bytes.len())).collect();
            for m in &mutations {
                m.apply(&mut bytes);
            }
            let opts = ReadOptions {
                non_finite: if rng.random_bool(0.5) { NonFinitePolicy::Drop } else { NonFinitePolicy::Error },
            };
            let outcome = catch_unwind(AssertUnwindSafe(|| {
                largest_allocation(|| read_strands_from_bytes(&bytes, Path::new(&s.name), &opts).is_ok())
            }));
            runs += 1;
            let described = || mutations.iter().map(ToString::to_string).collect::<Vec<_>>().join("; ");
            match outcome {
                Err(_) => failures.push(format!(
                    "PANIC seed {seed:#x} file {} iteration {iteration}: {}",
                    s.name,
                    described()
                )),
                Ok((ok, largest)) => {
                    rejected += usize::from(!ok);
                    if largest > allocation_bound(bytes.len()) {
                        failures.push(format!(
                            "ALLOCATION of {largest} bytes for {} bytes: seed {seed:#x} file {} iteration {iteration}: {}",
                            bytes.len(),
                            s.name,
                            described()
                        ));
                    }
                }
            }
        }
    }
    eprintln!("mutation fuzz: {runs} inputs, {rejected} rejected with an error, seed {seed:#x}");
    assert!(runs >= 5000, "too few mutations ({runs})");
    assert!(failures.is_empty(), "{} failures:\n{}", failures.len(), failures[..failures.len().min(20)].join("\n"));
}
