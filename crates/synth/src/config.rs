//! Synthesis parameters (SPEC section 2), read from a TOML file (`configs/synth.toml`).
//! Every length carries its unit in its name; every field is recorded in the output's
//! attributes.

use serde::{Deserialize, Serialize};

/// All parameters of one synthesis run. Missing fields take the defaults below (the SPEC's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SynthConfig {
    /// Seed of every random draw; hairstyle `i` uses `seed` mixed with a hash of its name.
    pub seed: u64,
    /// Dataset frame preset applied on load (usc, difflocks, ct2hair, mm, cm).
    pub frame: String,
    /// Arc-length step of the densified strands.
    pub densify_step_mm: f32,
    /// Voxel of the occupancy grid the hair mesh is extracted from.
    pub occupancy_voxel_mm: f32,
    /// Iterations of morphological closing (6-neighbourhood) of the occupancy grid.
    pub closing_voxels: usize,
    /// Points per strand for the k-means strand distance γ.
    pub kmeans_points: usize,
    /// k-means clusters (salient strands).
    pub clusters: usize,
    /// Most k-means iterations (stops earlier when assignments no longer change).
    pub kmeans_max_iter: usize,
    /// Points of the salient cloud in total.
    pub salient_points: usize,
    /// Cell of the uniform grid.
    pub uniform_cell_mm: f32,
    /// A cell centre is a hair sample when its nearest dense point is closer than this (ε_d).
    pub keep_dist_mm: f32,
    /// Uniform samples inside the bust volume.
    pub bust_points: usize,
    /// Supervision queries stored per hairstyle.
    pub queries: usize,
    /// Fraction of queries near the surface (half at each of `near_sigma_mm`).
    pub query_near_fraction: f32,
    /// Fraction of queries uniform in the box.
    pub query_box_fraction: f32,
    /// Standard deviations of the two near-surface Gaussian offsets.
    pub near_sigma_mm: [f32; 2],
    /// Standard deviation of the jitter around hair points (the remaining queries).
    pub hair_jitter_mm: f32,
    /// Fibonacci-sphere orientation bins; bust queries get bin `direction_bins`.
    pub direction_bins: usize,
    /// The one global box of the dataset (uniform grid and box queries), metres.
    pub box_min_m: [f32; 3],
    pub box_max_m: [f32; 3],
    /// Fraction of hairstyles in the val and test splits (by hash of the name).
    pub val_fraction: f32,
    pub test_fraction: f32,
    /// gzip level of the large HDF5 datasets (0 = none, fastest; 4 is a good trade-off).
    /// Compressed arrays are chunked: a training window then reads whole chunks.
    pub compression: u8,
    /// Storage budget: rows of the uniform cloud kept in the tuple (a seeded random subset,
    /// hair and bust rows in their proportion; 0 keeps all). A training draw takes a few
    /// thousand of them; the default keeps a DiffLocks-size tuple (5.1 M rows synthesised)
    /// under 40 MB.
    pub uniform_max_rows: usize,
    /// Rounds of the even table of the tuple (one row of every non-empty hair bin per
    /// round): even sampling reads one window of it per draw. A bin with more queries than
    /// this lends only so many to the even part; each round costs 28 bytes per bin.
    pub even_rounds: usize,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            frame: "usc".into(),
            densify_step_mm: 1.0,
            occupancy_voxel_mm: 3.0,
            closing_voxels: 2,
            kmeans_points: 32,
            clusters: 256,
            kmeans_max_iter: 50,
            salient_points: 50_000,
            uniform_cell_mm: 2.0,
            keep_dist_mm: 2.0,
            bust_points: 100_000,
            queries: 500_000,
            query_near_fraction: 0.4,
            query_box_fraction: 0.2,
            near_sigma_mm: [5.0, 20.0],
            hair_jitter_mm: 2.0,
            direction_bins: 64,
            box_min_m: [-0.30, 1.00, -0.30],
            box_max_m: [0.30, 2.00, 0.35],
            val_fraction: 0.05,
            test_fraction: 0.05,
            compression: 0,
            uniform_max_rows: 500_000,
            even_rounds: hairtool_dataset::layout::DEFAULT_EVEN_ROUNDS,
        }
    }
}

/// Why a configuration is unusable.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read the config: {cause}, in {path}")]
    Read { cause: std::io::Error, path: std::path::PathBuf },
    #[error("the config is not valid TOML for hairtool synth: {message}, in {path}")]
    Parse { message: String, path: std::path::PathBuf },
    #[error("{field} = {value} is out of range: {why}")]
    Range { field: &'static str, value: String, why: &'static str },
}

impl SynthConfig {
    /// Reads a TOML file; fields not given keep their defaults.
    pub fn load(path: &std::path::Path) -> Result<Self, ConfigError> {
        let text =
            std::fs::read_to_string(path).map_err(|cause| ConfigError::Read { cause, path: path.to_path_buf() })?;
        let cfg: Self = toml::from_str(&text)
            .map_err(|e| ConfigError::Parse { message: e.to_string(), path: path.to_path_buf() })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks ranges that would make a step meaningless or explode in size.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let pos = |field: &'static str, v: f32| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::Range { field, value: v.to_string(), why: "must be a positive length" })
            }
        };
        pos("densify_step_mm", self.densify_step_mm)?;
        pos("occupancy_voxel_mm", self.occupancy_voxel_mm)?;
        pos("uniform_cell_mm", self.uniform_cell_mm)?;
        pos("keep_dist_mm", self.keep_dist_mm)?;
        pos("hair_jitter_mm", self.hair_jitter_mm)?;
        pos("near_sigma_mm[0]", self.near_sigma_mm[0])?;
        pos("near_sigma_mm[1]", self.near_sigma_mm[1])?;
        if self.kmeans_points < 2 {
            return Err(ConfigError::Range {
                field: "kmeans_points",
                value: self.kmeans_points.to_string(),
                why: "needs at least 2",
            });
        }
        if self.even_rounds == 0 {
            return Err(ConfigError::Range {
                field: "even_rounds",
                value: "0".into(),
                why: "must be positive (even sampling reads its windows from them)",
            });
        }
        if self.clusters == 0 || self.direction_bins == 0 || self.queries == 0 {
            return Err(ConfigError::Range {
                field: "clusters/direction_bins/queries",
                value: "0".into(),
                why: "must be positive",
            });
        }
        if self.direction_bins >= u16::MAX as usize {
            return Err(ConfigError::Range {
                field: "direction_bins",
                value: self.direction_bins.to_string(),
                why: "must fit u16",
            });
        }
        let f = self.query_near_fraction + self.query_box_fraction;
        if !(0.0..=1.0).contains(&self.query_near_fraction)
            || !(0.0..=1.0).contains(&self.query_box_fraction)
            || f > 1.0
        {
            return Err(ConfigError::Range {
                field: "query_near_fraction + query_box_fraction",
                value: f.to_string(),
                why: "fractions in [0, 1] summing to at most 1",
            });
        }
        let cells: f64 = (0..3)
            .map(|i| ((self.box_max_m[i] - self.box_min_m[i]) as f64 / (self.uniform_cell_mm as f64 / 1000.0)).max(0.0))
            .product();
        if (0..3).any(|i| self.box_max_m[i] <= self.box_min_m[i]) {
            return Err(ConfigError::Range {
                field: "box_min_m/box_max_m",
                value: format!("{:?}..{:?}", self.box_min_m, self.box_max_m),
                why: "max must exceed min on every axis",
            });
        }
        if cells > 4.0e9 {
            return Err(ConfigError::Range {
                field: "uniform_cell_mm",
                value: self.uniform_cell_mm.to_string(),
                why: "gives more than 4e9 cells over the box",
            });
        }
        if self.val_fraction < 0.0 || self.test_fraction < 0.0 || self.val_fraction + self.test_fraction >= 1.0 {
            return Err(ConfigError::Range {
                field: "val_fraction + test_fraction",
                value: (self.val_fraction + self.test_fraction).to_string(),
                why: "must be in [0, 1)",
            });
        }
        if self.compression > 9 {
            return Err(ConfigError::Range {
                field: "compression",
                value: self.compression.to_string(),
                why: "gzip levels are 0..=9",
            });
        }
        Ok(())
    }

    /// Every parameter as (name, value) text pairs, for HDF5 attributes.
    pub fn as_pairs(&self) -> Vec<(String, String)> {
        let v = serde_json::to_value(self).unwrap_or_default();
        v.as_object().map(|o| o.iter().map(|(k, v)| (k.clone(), v.to_string())).collect()).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_spec_and_partial_files_keep_them() {
        let c = SynthConfig::default();
        c.validate().unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.toml");
        std::fs::write(&p, "queries = 1000\nclusters = 16\n").unwrap();
        let l = SynthConfig::load(&p).unwrap();
        assert_eq!(l.queries, 1000);
        assert_eq!(l.clusters, 16);
        assert_eq!(l.densify_step_mm, 1.0);
        std::fs::write(&p, "voxel = 3\n").unwrap();
        let e = SynthConfig::load(&p).unwrap_err().to_string();
        assert!(e.contains("voxel") && e.contains("c.toml"), "{e}");
        std::fs::write(&p, "keep_dist_mm = -1\n").unwrap();
        assert!(SynthConfig::load(&p).is_err());
    }
}
