//! Training metrics as JSON lines, and the loss-curve picture drawn from them.

use std::io::Write;
use std::path::{Path, PathBuf};

use image::{Rgb, RgbImage};
use serde::{Deserialize, Serialize};

use crate::error::{io_err, DoaeError, Result};
use crate::loss::LossValues;

/// One line of `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricsLine {
    /// "train" or "val".
    pub split: String,
    /// Completed iterations when measured.
    pub iteration: usize,
    #[serde(flatten)]
    pub loss: LossValues,
    /// Wall-clock seconds of the iteration (train) or of the validation (val).
    pub seconds: f64,
    /// Train lines: seconds the step waited for its batch (0 when the readers kept ahead).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data_wait_s: Option<f64>,
    /// Draws skipped so far because their tuple could not be read (counted over the run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub skipped_draws: Option<usize>,
}

/// An append-only metrics file.
pub struct MetricsLog {
    path: PathBuf,
    file: std::fs::File,
    lines: usize,
}

impl MetricsLog {
    /// Opens `path`, keeping only its first `keep` lines (what the resumed checkpoint had
    /// seen; `0` starts afresh).
    pub fn open(path: &Path, keep: usize) -> Result<Self> {
        let kept: Vec<String> = if keep > 0 && path.exists() {
            let text = std::fs::read_to_string(path).map_err(io_err("reading the metrics", path))?;
            text.lines().take(keep).map(str::to_owned).collect()
        } else {
            Vec::new()
        };
        let mut body = kept.join("\n");
        if !body.is_empty() {
            body.push('\n');
        }
        std::fs::write(path, body).map_err(io_err("writing the metrics", path))?;
        let file = std::fs::OpenOptions::new().append(true).open(path).map_err(io_err("opening the metrics", path))?;
        Ok(Self { path: path.to_path_buf(), file, lines: kept.len() })
    }

    /// Appends one line and flushes it.
    pub fn write(&mut self, line: &MetricsLine) -> Result<()> {
        let text = serde_json::to_string(line).map_err(|e| DoaeError::Data { what: e.to_string() })?;
        writeln!(self.file, "{text}")
            .and_then(|()| self.file.flush())
            .map_err(io_err("writing the metrics", &self.path))?;
        self.lines += 1;
        Ok(())
    }

    /// Lines in the file.
    pub fn lines(&self) -> usize {
        self.lines
    }
}

/// Reads every line of a metrics file (unparsable lines are skipped).
pub fn read_metrics(path: &Path) -> Result<Vec<MetricsLine>> {
    let text = std::fs::read_to_string(path).map_err(io_err("reading the metrics", path))?;
    Ok(text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect())
}

/// Draws the total loss of the train and val lines against the iteration, log-scale loss,
/// with axes, decade ticks and a legend, and writes a PNG.
pub fn plot_loss_curve(lines: &[MetricsLine], path: &Path) -> Result<()> {
    let img = render_loss_curve(lines);
    img.save(path).map_err(|e| DoaeError::Io {
        action: "writing the loss curve",
        cause: std::io::Error::other(e),
        path: path.to_path_buf(),
    })
}

const W: u32 = 900;
const H: u32 = 540;
const LEFT: i64 = 80;
const RIGHT: i64 = 20;
const TOP: i64 = 40;
const BOTTOM: i64 = 60;
const TRAIN: Rgb<u8> = Rgb([31, 119, 180]);
const VAL: Rgb<u8> = Rgb([214, 39, 40]);
const INK: Rgb<u8> = Rgb([30, 30, 30]);
const GRID: Rgb<u8> = Rgb([225, 225, 225]);

/// The picture of [`plot_loss_curve`].
pub fn render_loss_curve(lines: &[MetricsLine]) -> RgbImage {
    let mut img = RgbImage::from_pixel(W, H, Rgb([255, 255, 255]));
    let series = |split: &str| -> Vec<(f64, f64)> {
        lines
            .iter()
            .filter(|l| l.split == split && l.loss.total.is_finite() && l.loss.total > 0.0)
            .map(|l| (l.iteration as f64, l.loss.total as f64))
            .collect()
    };
    let (train, val) = (series("train"), series("val"));
    let all: Vec<&(f64, f64)> = train.iter().chain(&val).collect();
    let x_max = all.iter().map(|p| p.0).fold(1.0f64, f64::max);
    let y_min = all.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let y_max = all.iter().map(|p| p.1).fold(0.0f64, f64::max);
    let (lo, hi) = if all.is_empty() {
        (-1, 0)
    } else {
        (y_min.log10().floor() as i32, (y_max.log10().ceil() as i32).max(y_min.log10().floor() as i32 + 1))
    };
    let (x0, x1, y0, y1) = (LEFT, W as i64 - RIGHT, H as i64 - BOTTOM, TOP);
    let px = |x: f64| x0 + ((x / x_max) * (x1 - x0) as f64).round() as i64;
    let py = |y: f64| y0 - (((y.log10() - lo as f64) / (hi - lo) as f64) * (y0 - y1) as f64).round() as i64;
    // Grid and ticks: decades on y, five steps on x.
    for d in lo..=hi {
        let y = py(10f64.powi(d));
        line(&mut img, x0, y, x1, y, GRID);
        line(&mut img, x0 - 5, y, x0, y, INK);
        let label = format!("1e{d}");
        text(&mut img, x0 - 10 - text_width(&label), y - 5, &label, INK);
        for m in 2..10 {
            let ym = py(m as f64 * 10f64.powi(d));
            if d < hi {
                line(&mut img, x0 - 2, ym, x0, ym, INK);
            }
        }
    }
    for k in 0..=5 {
        let it = (x_max * k as f64 / 5.0).round();
        let x = px(it);
        line(&mut img, x, y1, x, y0, GRID);
        line(&mut img, x, y0, x, y0 + 5, INK);
        let label = format!("{}", it as u64);
        text(&mut img, x - text_width(&label) / 2, y0 + 10, &label, INK);
    }
    line(&mut img, x0, y0, x1, y0, INK);
    line(&mut img, x0, y0, x0, y1, INK);
    text(&mut img, (x0 + x1) / 2 - text_width("iteration") / 2, y0 + 32, "iteration", INK);
    text(&mut img, 10, y1 - 25, "loss", INK);
    for (s, colour, marker) in [(&train, TRAIN, false), (&val, VAL, true)] {
        for w in s.windows(2) {
            line(&mut img, px(w[0].0), py(w[0].1), px(w[1].0), py(w[1].1), colour);
        }
        for p in s.iter() {
            if marker || s.len() == 1 {
                dot(&mut img, px(p.0), py(p.1), colour);
            }
        }
    }
    // Legend.
    let lx = x1 - 120;
    line(&mut img, lx, y1 + 10, lx + 25, y1 + 10, TRAIN);
    text(&mut img, lx + 32, y1 + 5, "train", INK);
    line(&mut img, lx, y1 + 30, lx + 25, y1 + 30, VAL);
    dot(&mut img, lx + 12, y1 + 30, VAL);
    text(&mut img, lx + 32, y1 + 25, "val", INK);
    img
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

fn dot(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    for dy in -2..=2 {
        for dx in -2..=2 {
            put(img, x + dx, y + dy, c);
        }
    }
}

/// Bresenham.
fn line(img: &mut RgbImage, mut x0: i64, mut y0: i64, x1: i64, y1: i64, c: Rgb<u8>) {
    let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
    let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
    let mut err = dx + dy;
    loop {
        put(img, x0, y0, c);
        if x0 == x1 && y0 == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x0 += sx;
        }
        if e2 <= dx {
            err += dx;
            y0 += sy;
        }
    }
}

/// A 3×5 pixel font (rows top to bottom, 3 bits each) for the labels, drawn at scale 2.
fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        '+' => [0, 2, 7, 2, 0],
        'e' => [0, 2, 5, 6, 3],
        't' => [2, 7, 2, 2, 3],
        'r' => [0, 6, 5, 4, 4],
        'a' => [0, 3, 5, 5, 3],
        'i' => [2, 0, 2, 2, 2],
        'n' => [0, 6, 5, 5, 5],
        'v' => [0, 5, 5, 5, 2],
        'l' => [2, 2, 2, 2, 3],
        'o' => [0, 2, 5, 5, 2],
        's' => [0, 3, 6, 1, 6],
        _ => [0; 5],
    }
}

const SCALE: i64 = 2;

fn text_width(s: &str) -> i64 {
    s.chars().count() as i64 * 4 * SCALE
}

fn text(img: &mut RgbImage, x: i64, y: i64, s: &str, c: Rgb<u8>) {
    for (k, ch) in s.chars().enumerate() {
        let g = glyph(ch);
        for (row, bits) in g.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) != 0 {
                    for sy in 0..SCALE {
                        for sx in 0..SCALE {
                            put(img, x + (k as i64 * 4 + col) * SCALE + sx, y + row as i64 * SCALE + sy, c);
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line_at(split: &str, it: usize, total: f32) -> MetricsLine {
        MetricsLine {
            split: split.into(),
            iteration: it,
            loss: LossValues { total, ..Default::default() },
            seconds: 0.0,
            data_wait_s: None,
            skipped_draws: None,
        }
    }

    #[test]
    fn log_keeps_the_lines_it_is_told_and_appends() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.jsonl");
        let mut log = MetricsLog::open(&p, 0).unwrap();
        for i in 1..=5 {
            log.write(&line_at("train", i, 1.0 / i as f32)).unwrap();
        }
        let mut log = MetricsLog::open(&p, 3).unwrap();
        assert_eq!(log.lines(), 3);
        log.write(&line_at("val", 3, 0.2)).unwrap();
        let back = read_metrics(&p).unwrap();
        assert_eq!(back.len(), 4);
        assert_eq!(back[3], line_at("val", 3, 0.2));
    }

    #[test]
    fn the_curve_has_both_colours_and_axes() {
        let lines: Vec<MetricsLine> = (1..=50)
            .map(|i| line_at("train", i, 10.0 / i as f32))
            .chain((1..=5).map(|i| line_at("val", i * 10, 2.0 / i as f32)))
            .collect();
        let img = render_loss_curve(&lines);
        let count = |c: Rgb<u8>| img.pixels().filter(|&&p| p == c).count();
        assert!(count(TRAIN) > 200, "train curve drawn");
        assert!(count(VAL) > 100, "val curve drawn");
        assert!(count(INK) > 500, "axes and labels drawn");
    }
}
