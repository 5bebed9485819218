//! The dataset manifest: every hairstyle, its tuple file, style tags and split.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Train / val / test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    /// The split of a hairstyle, deterministic by a hash (FNV-1a, 64 bit, splitmix-finalised) of its name, so every
    /// shard and every rerun agrees without coordination.
    pub fn of(name: &str, val_fraction: f32, test_fraction: f32) -> Split {
        let u = (mix64(fnv1a(name.as_bytes())) >> 11) as f64 / (1u64 << 53) as f64;
        if u < test_fraction as f64 {
            Split::Test
        } else if u < (test_fraction + val_fraction) as f64 {
            Split::Val
        } else {
            Split::Train
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

/// The splitmix64 finaliser: spreads FNV's weakly mixed high bits over the whole word.
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// FNV-1a 64-bit hash: stable across platforms and versions (unlike std's hasher).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// One hairstyle of the dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ManifestEntry {
    pub name: String,
    /// Tuple file, relative to the manifest's folder.
    pub file: PathBuf,
    /// Source strand file.
    pub source: String,
    pub split: Split,
    /// Style tags (curliness class, length class, ...).
    pub tags: serde_json::Value,
    /// Output counts.
    pub counts: serde_json::Value,
}

/// The dataset manifest (`manifest.json`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub hairtool_version: String,
    /// Synthesis parameters shared by the dataset.
    pub params: serde_json::Value,
    pub entries: Vec<ManifestEntry>,
}

impl Manifest {
    /// Reads a manifest JSON file.
    pub fn load(path: &Path) -> Result<Self, crate::DatasetError> {
        let text = std::fs::read_to_string(path).map_err(|source| crate::DatasetError::Io {
            action: "reading the manifest",
            cause: source,
            path: path.to_path_buf(),
        })?;
        serde_json::from_str(&text).map_err(|e| crate::DatasetError::Invalid {
            what: format!("the manifest is not valid JSON: {e}"),
            path: path.to_path_buf(),
        })
    }

    /// Writes it atomically (temporary file + rename).
    pub fn save(&self, path: &Path) -> Result<(), crate::DatasetError> {
        let text = serde_json::to_string_pretty(self).map_err(|e| crate::DatasetError::Invalid {
            what: format!("cannot serialise the manifest: {e}"),
            path: path.to_path_buf(),
        })?;
        let tmp = crate::h5::temp_path(path);
        std::fs::write(&tmp, text).and_then(|()| std::fs::rename(&tmp, path)).map_err(|source| {
            crate::DatasetError::Io { action: "writing the manifest", cause: source, path: path.to_path_buf() }
        })
    }

    /// Entries of one split, in manifest order.
    pub fn split(&self, split: Split) -> impl Iterator<Item = &ManifestEntry> {
        self.entries.iter().filter(move |e| e.split == split)
    }

    /// Sorts entries by name and removes duplicates (keeping the first), so merged shards give
    /// the same manifest whatever their order.
    pub fn normalise(&mut self) {
        self.entries.sort_by(|a, b| a.name.cmp(&b.name));
        self.entries.dedup_by(|a, b| a.name == b.name);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_are_deterministic_and_near_their_fractions() {
        let n = 20_000;
        let mut counts = [0usize; 3];
        for i in 0..n {
            let name = format!("hair_{i:05}");
            let s = Split::of(&name, 0.1, 0.1);
            assert_eq!(s, Split::of(&name, 0.1, 0.1));
            counts[s as usize] += 1;
        }
        assert!((counts[1] as f64 / n as f64 - 0.1).abs() < 0.01, "{counts:?}");
        assert!((counts[2] as f64 / n as f64 - 0.1).abs() < 0.01, "{counts:?}");
        assert_eq!(fnv1a(b"hairtool"), fnv1a(b"hairtool"));
    }
}
