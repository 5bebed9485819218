//! What the PyTorch side compares against (docs/pytorch.md): hairtool's own outputs, as JSON.
//!
//! ```text
//! torch_interop fixture DIR [--hairstyles N]
//!     a small synthetic dataset in DIR (manifest.json + tuples/*.h5, written by hairtool's own
//!     tuple writer, so it follows the current layout): skewed orientation bins (one dominant,
//!     a rare one smaller than its even share, empty ones), a bust bin, hair and bust rows in
//!     the uniform cloud; the first hairstyle's salient cloud is smaller than a test draw.
//!     Splits: the last two hairstyles val and test, the others train.
//! torch_interop draws DATA CONFIG [--split train] [--draws N]
//!     statistics of the draws `hairtool train` makes with CONFIG's [sampling], tokens and
//!     seed (draw d of hairstyle i: `stream_rng(seed, d, i)`), per hairstyle: the mean and
//!     variance over draws of each quantity that tests/torch_dataset_test.py compares, and
//!     the rows and FPS tokens of the first draw.
//! torch_interop forward CKPT [--uniform N] [--salient N] [--queries Q]
//!     a fixed input (seeded points in the USC synth box, FPS tokens from the first point),
//!     the encoder's mean and log-variance on it and the decoder's outputs at the queries
//!     from that mean, with the seconds each took (scripts/torch_forward_check.py).
//! ```

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use hairtool_dataset::{write_tuple, Manifest, ManifestEntry, Queries, Split, Tuple, TupleInfo};
use hairtool_doae::burn::tensor::{Device, Tensor, TensorData};
use hairtool_doae::checkpoint::{latest_checkpoint, load_checkpoint};
use hairtool_doae::model::{tensor_vec, Cloud};
use hairtool_doae::run::parse_split;
use hairtool_doae::sampling::{draw, splitmix64, stream_rng};
use hairtool_doae::{Hdf5Source, TrainConfig, TupleSource};
use serde_json::{json, Value};

type Error = Box<dyn std::error::Error>;

/// Orientation bins of the fixture (the bust's bin is this index).
const BINS: usize = 16;

/// A deterministic stream of uniform numbers in [0, 1).
struct Uniform(u64);

impl Uniform {
    fn next(&mut self) -> f32 {
        self.0 = splitmix64(self.0);
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
    /// A value in [lo, hi).
    fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.next()
    }
}

/// The unit direction of Fibonacci bin `b` of `n`.
fn fibonacci_direction(b: usize, n: usize) -> [f32; 3] {
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    let y = 1.0 - 2.0 * (b as f32 + 0.5) / n as f32;
    let r = (1.0 - y * y).sqrt();
    let a = golden * b as f32;
    [r * a.cos(), y, r * a.sin()]
}

/// Hair queries per bin of the fixture: bin 0 dominant, bin 1 rare (3 queries), bins 12..16
/// empty.
fn bin_sizes(k: usize) -> [usize; BINS] {
    let mut s = [0; BINS];
    s[0] = 1200 + 100 * k;
    s[1] = 3;
    for (b, size) in s.iter_mut().enumerate().take(12).skip(2) {
        *size = 40 + 13 * b + 7 * k;
    }
    s
}

fn fixture_tuple(k: usize) -> Result<Tuple, Error> {
    let mut u = Uniform(1000 + k as u64);
    let mut q = Queries::default();
    let mut row = 0usize;
    for (b, &n) in bin_sizes(k).iter().enumerate() {
        let d = fibonacci_direction(b, BINS);
        for _ in 0..n {
            // Unique positions (the row number is in x), signed distances from -5 to 45 mm.
            q.points.push([row as f32 * 1e-4 - 0.2, u.range(1.0, 2.0), u.range(-0.3, 0.35)]);
            q.sdf.push(u.range(-0.005, 0.045));
            q.orientation.push(d);
            q.class.push(1);
            q.bin.push(b as u16);
            row += 1;
        }
    }
    for _ in 0..400 + 50 * k {
        q.points.push([row as f32 * 1e-4 - 0.2, u.range(1.0, 2.0), u.range(-0.3, 0.35)]);
        q.sdf.push(u.range(-0.08, 0.0));
        q.orientation.push([0.0; 3]);
        q.class.push(0);
        q.bin.push(BINS as u16);
        row += 1;
    }
    let hair = 3000 + 200 * k;
    let mut uniform: Vec<[f32; 7]> = (0..hair)
        .map(|i| {
            let d = fibonacci_direction(i % BINS, BINS);
            [u.range(-0.3, 0.3), u.range(1.0, 2.0), u.range(-0.3, 0.35), d[0], d[1], d[2], 1.0]
        })
        .collect();
    uniform.extend((0..1000).map(|_| [u.range(-0.1, 0.1), u.range(1.4, 1.8), u.range(-0.1, 0.1), 0.0, 0.0, 0.0, 0.0]));
    let salient: Vec<[f32; 7]> = (0..150 + 300 * k)
        .map(|i| {
            let d = fibonacci_direction(i % BINS, BINS);
            [u.range(-0.3, 0.3), u.range(1.0, 2.0), u.range(-0.3, 0.35), d[0], d[1], d[2], 1.0]
        })
        .collect();
    let name = format!("fx{k}");
    let mut t = Tuple {
        info: TupleInfo {
            name: name.clone(),
            params: json!({ "direction_bins": BINS }),
            tags: json!({ "curl": if k.is_multiple_of(2) { "straight" } else { "curly" } }),
            ..Default::default()
        },
        uniform,
        salient,
        queries: q,
        ..Default::default()
    };
    t.arrange(hair, 0, BINS, hairtool_dataset::manifest::fnv1a(name.as_bytes()))?;
    Ok(t)
}

fn fixture(dir: &Path, hairstyles: usize) -> Result<(), Error> {
    let mut manifest = Manifest {
        hairtool_version: env!("CARGO_PKG_VERSION").into(),
        params: json!({ "direction_bins": BINS }),
        entries: Vec::new(),
    };
    for k in 0..hairstyles {
        let t = fixture_tuple(k)?;
        let file = PathBuf::from(format!("tuples/{}.h5", t.info.name));
        write_tuple(&dir.join(&file), &t, 0)?;
        let split = match hairstyles - k {
            2 => Split::Val,
            1 => Split::Test,
            _ => Split::Train,
        };
        manifest.entries.push(ManifestEntry {
            name: t.info.name.clone(),
            file,
            source: String::new(),
            split,
            tags: t.info.tags.clone(),
            counts: Value::Null,
        });
    }
    manifest.save(&dir.join("manifest.json"))?;
    println!("{}", json!({ "dir": dir, "hairstyles": hairstyles, "direction_bins": BINS }));
    Ok(())
}

/// Running mean and variance of named quantities (Welford).
#[derive(Default)]
struct Moments {
    n: HashMap<String, (f64, f64, f64)>,
}

impl Moments {
    fn add(&mut self, name: &str, x: f64) {
        let e = self.n.entry(name.to_string()).or_insert((0.0, 0.0, 0.0));
        e.0 += 1.0;
        let d = x - e.1;
        e.1 += d / e.0;
        e.2 += d * (x - e.1);
    }
    fn json(&self) -> Value {
        let mut m = serde_json::Map::new();
        let mut names: Vec<&String> = self.n.keys().collect();
        names.sort();
        for k in names {
            let (n, mean, m2) = self.n[k];
            m.insert(k.clone(), json!({ "mean": mean, "var": if n > 1.0 { m2 / (n - 1.0) } else { 0.0 } }));
        }
        Value::Object(m)
    }
}

/// Mean distance from each drawn point to its nearest FPS token.
fn token_cover_m(rows: &[[f32; 7]], tokens: &[usize]) -> f64 {
    let d2 = |a: &[f32; 7], b: &[f32; 7]| (0..3).map(|k| ((a[k] - b[k]) as f64).powi(2)).sum::<f64>();
    let total: f64 =
        rows.iter().map(|r| tokens.iter().map(|&t| d2(r, &rows[t])).fold(f64::INFINITY, f64::min).sqrt()).sum();
    total / rows.len() as f64
}

fn draws(data: &Path, config_path: &Path, split: Split, n_draws: usize) -> Result<(), Error> {
    let config = TrainConfig::load(config_path)?;
    let sampling = &config.sampling;
    let tokens = config.model()?.tokens;
    let source = Hdf5Source::open_all_good(data, split)?;
    let n_even = if sampling.even_sampling {
        ((sampling.queries_per_iter as f64) * sampling.even_fraction as f64).round() as usize
    } else {
        0
    };
    let mut out = Vec::new();
    for i in 0..source.len() {
        let path = source.path(i).ok_or("hairstyle without a file")?;
        // Query row → bin, by the position's bits (the fixture's positions are unique).
        let t = hairtool_dataset::read_tuple(path, hairtool_dataset::Parts::TRAINING)?;
        let bin_of: HashMap<[u32; 3], u16> =
            t.queries.points.iter().zip(&t.queries.bin).map(|(p, &b)| (p.map(f32::to_bits), b)).collect();
        let mut rows = source.open(i)?;
        let offsets = rows.bin_offsets().to_vec();
        let blocks = offsets.len() - 1;
        let mut m = Moments::default();
        let mut first = Value::Null;
        for d in 0..n_draws {
            let mut rng = stream_rng(config.seed, d as u64, i as u64);
            let got = draw(rows.as_mut(), sampling, tokens, &mut rng)?;
            if d == 0 {
                first = json!({
                    "uniform": got.uniform, "uniform_tokens": got.uniform_tokens,
                    "salient": got.salient, "salient_tokens": got.salient_tokens,
                });
            }
            let hair = got.uniform.iter().filter(|r| r[6] > 0.5).count();
            m.add("uniform_hair_share", hair as f64 / got.uniform.len() as f64);
            m.add("uniform_token_cover_m", token_cover_m(&got.uniform, &got.uniform_tokens));
            m.add("salient_token_cover_m", token_cover_m(&got.salient, &got.salient_tokens));
            let mut even = vec![0usize; blocks];
            let mut all = vec![0usize; blocks];
            for (k, p) in got.queries.points.iter().enumerate() {
                let b = *bin_of.get(&p.map(f32::to_bits)).ok_or("a drawn query not in the tuple")? as usize;
                all[b] += 1;
                if k < n_even {
                    even[b] += 1;
                }
            }
            for b in 0..blocks {
                m.add(&format!("even_bin_{b:02}"), even[b] as f64);
                m.add(&format!("bin_{b:02}"), all[b] as f64);
            }
            let imp = &got.queries.sdf[n_even..];
            let near = imp.iter().filter(|s| s.abs() < sampling.sdf_tau_m).count();
            m.add("importance_near_share", near as f64 / imp.len().max(1) as f64);
            m.add("importance_abs_sdf_m", imp.iter().map(|s| s.abs() as f64).sum::<f64>() / imp.len().max(1) as f64);
            let bust = got.class.iter().filter(|&&c| c == 0).count();
            m.add("bust_share", bust as f64 / got.class.len() as f64);
        }
        out.push(json!({ "name": source.name(i), "bin_offsets": offsets, "stats": m.json(), "first_draw": first }));
    }
    let report = json!({
        "draws": n_draws,
        "seed": config.seed,
        "tokens": tokens,
        "even_queries": n_even,
        "sampling": serde_json::to_value(sampling)?,
        "hairstyles": out,
    });
    println!("{report}");
    Ok(())
}

/// `n` seeded rows `[x, o, c]` in the synth box of the USC frame: unit orientations, class 1
/// for the first `hair` rows.
fn fixed_rows(n: usize, hair: usize, seed: u64) -> Vec<[f32; 7]> {
    let mut u = Uniform(seed);
    (0..n)
        .map(|i| {
            let d = [u.range(-1.0, 1.0), u.range(-1.0, 0.2), u.range(-1.0, 1.0)];
            let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-6);
            let c = if i < hair { 1.0 } else { 0.0 };
            [u.range(-0.3, 0.3), u.range(1.0, 2.0), u.range(-0.3, 0.35), c * d[0] / l, c * d[1] / l, c * d[2] / l, c]
        })
        .collect()
}

fn forward(checkpoint: &Path, n_uniform: usize, n_salient: usize, n_queries: usize) -> Result<(), Error> {
    let dir = latest_checkpoint(checkpoint)?.ok_or("no complete checkpoint there")?;
    let device = Device::flex();
    let loaded = load_checkpoint(&dir, &device)?;
    let model = &loaded.model;
    let tokens = model.config().tokens;
    let uniform = fixed_rows(n_uniform, n_uniform * 3 / 4, 11);
    let salient = fixed_rows(n_salient, n_salient, 12);
    let queries: Vec<[f32; 3]> = fixed_rows(n_queries, 0, 13).iter().map(|r| [r[0], r[1], r[2]]).collect();
    let u = Cloud::from_rows(&[&uniform], tokens, &device);
    let s = Cloud::from_rows(&[&salient], tokens, &device);
    let token_ids = |rows: &[[f32; 7]]| hairtool_doae::fps::farthest_point_sampling_rows(rows, tokens, 0);
    let q = Tensor::<3>::from_data(
        TensorData::new(queries.iter().flatten().copied().collect(), [1, n_queries, 3]),
        &device,
    );
    let t0 = Instant::now();
    let (mean, logvar) = model.encode(u, s);
    let mean_values = tensor_vec(mean.clone());
    let encode_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let d = model.decode(mean, q);
    let sdf = tensor_vec(d.sdf);
    let decode_s = t1.elapsed().as_secs_f64();
    let report = json!({
        "checkpoint": dir,
        "model_config": model.config(),
        "inputs": {
            "uniform": uniform,
            "salient": salient,
            "uniform_tokens": token_ids(&uniform),
            "salient_tokens": token_ids(&salient),
            "queries": queries,
        },
        "outputs": {
            "mean": mean_values,
            "logvar": tensor_vec(logvar),
            "sdf": sdf,
            "orientation": tensor_vec(d.orientation),
            "class_logits": tensor_vec(d.class_logits),
        },
        "seconds": { "encode": encode_s, "decode": decode_s },
    });
    println!("{report}");
    Ok(())
}

fn main() -> Result<(), Error> {
    let args: Vec<String> = std::env::args().collect();
    let usage = "torch_interop fixture DIR [--hairstyles N] | draws DATA CONFIG [--split S] [--draws N] | forward CKPT [--uniform N] [--salient N] [--queries Q]";
    let flag = |name: &str| args.iter().position(|a| a == name).and_then(|k| args.get(k + 1)).cloned();
    let number = |name: &str, default: usize| -> Result<usize, Error> {
        Ok(flag(name).map_or(Ok(default), |v| v.parse::<usize>())?)
    };
    match (args.get(1).map(String::as_str), args.get(2), args.get(3)) {
        (Some("fixture"), Some(dir), _) => fixture(Path::new(dir), number("--hairstyles", 6)?.max(3)),
        (Some("draws"), Some(data), Some(config)) => {
            let split = parse_split(&flag("--split").unwrap_or_else(|| "train".into()))?;
            draws(Path::new(data), Path::new(config), split, number("--draws", 200)?)
        }
        (Some("forward"), Some(ckpt), _) => {
            forward(Path::new(ckpt), number("--uniform", 2048)?, number("--salient", 1024)?, number("--queries", 4096)?)
        }
        _ => Err(usage.into()),
    }
}
