//! LayerNorm over the last axis, forward and backward, on row-major `f32` slices.
//!
//! `y = (x − μ)·σ⁻¹·γ + β` per row of `n`, with the biased variance (PyTorch's and burn's).
//! The backward, with `x̂ = (x − μ)·σ⁻¹` and `g = dy·γ`:
//!
//! ```text
//! dx = σ⁻¹ · (g − mean(g) − x̂ · mean(g ⊙ x̂))     dγ = Σ_rows dy ⊙ x̂     dβ = Σ_rows dy
//! ```

use multiversion::multiversion;
use rayon::prelude::*;

/// Elements per parallel task.
const CHUNK: usize = 1 << 14;

/// The forward's results: the output and each row's mean and 1/σ (the backward needs them).
#[derive(Debug, Clone)]
pub struct Forward {
    pub output: Vec<f32>,
    pub mean: Vec<f32>,
    pub inv_std: Vec<f32>,
}

/// The backward's results; `None` where not asked for.
#[derive(Debug, Clone)]
pub struct Grads {
    pub input: Option<Vec<f32>>,
    pub gamma: Option<Vec<f32>>,
    pub beta: Option<Vec<f32>>,
}

/// `Σ_i f(i)` for `i < n` in sixteen lanes, so LLVM vectorises it (a plain float sum keeps
/// its order and stays scalar); deterministic.
#[inline(always)]
fn lane_sum(n: usize, f: impl Fn(usize) -> f32) -> f32 {
    let mut acc = [0f32; 16];
    let full = n / 16 * 16;
    let mut i = 0;
    while i < full {
        for (k, a) in acc.iter_mut().enumerate() {
            *a += f(i + k);
        }
        i += 16;
    }
    acc.iter().sum::<f32>() + (full..n).map(f).sum::<f32>()
}

fn rows_per_task(n: usize) -> usize {
    (CHUNK / n.max(1)).max(1)
}

#[allow(clippy::too_many_arguments)]
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn forward_rows(
    x: &[f32],
    n: usize,
    gamma: &[f32],
    beta: &[f32],
    eps: f32,
    y: &mut [f32],
    mean: &mut [f32],
    inv_std: &mut [f32],
) {
    for (((row, out), m), s) in
        x.chunks_exact(n).zip(y.chunks_exact_mut(n)).zip(mean.iter_mut()).zip(inv_std.iter_mut())
    {
        let mu = lane_sum(n, |i| row[i]) / n as f32;
        let var = lane_sum(n, |i| (row[i] - mu) * (row[i] - mu)) / n as f32;
        let r = 1.0 / (var + eps).sqrt();
        for (((o, &v), &g), &b) in out.iter_mut().zip(row).zip(gamma).zip(beta) {
            *o = (v - mu) * r * g + b;
        }
        (*m, *s) = (mu, r);
    }
}

/// LayerNorm of each `n`-long row of `x`.
///
/// # Panics
/// If `x` is not whole rows or `gamma`/`beta` are not `n` long.
pub fn forward(x: &[f32], n: usize, gamma: &[f32], beta: &[f32], eps: f32) -> Forward {
    assert!(n > 0 && x.len().is_multiple_of(n), "layer norm: {} values are not rows of {n}", x.len());
    assert_eq!(gamma.len(), n, "layer norm: gamma is not {n} long");
    assert_eq!(beta.len(), n, "layer norm: beta is not {n} long");
    let rows = x.len() / n;
    let (mut output, mut mean, mut inv_std) = (vec![0f32; x.len()], vec![0f32; rows], vec![0f32; rows]);
    let per = rows_per_task(n);
    output
        .par_chunks_mut(per * n)
        .zip(x.par_chunks(per * n))
        .zip(mean.par_chunks_mut(per).zip(inv_std.par_chunks_mut(per)))
        .for_each(|((y, x), (m, s))| forward_rows(x, n, gamma, beta, eps, y, m, s));
    Forward { output, mean, inv_std }
}

/// One task's rows: writes `dx` (when given) and adds to the task's `dγ`, `dβ` partial sums.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
#[allow(clippy::too_many_arguments)]
fn backward_rows(
    x: &[f32],
    dy: &[f32],
    n: usize,
    gamma: &[f32],
    mean: &[f32],
    inv_std: &[f32],
    mut dx: Option<&mut [f32]>,
    d_gamma: &mut [f32],
    d_beta: &mut [f32],
) {
    for (r, ((row, g_row), (&mu, &s))) in
        x.chunks_exact(n).zip(dy.chunks_exact(n)).zip(mean.iter().zip(inv_std)).enumerate()
    {
        for ((&v, &d), (dg, db)) in row.iter().zip(g_row).zip(d_gamma.iter_mut().zip(d_beta.iter_mut())) {
            *dg += d * (v - mu) * s;
            *db += d;
        }
        if let Some(dx) = dx.as_deref_mut() {
            let sum_g = lane_sum(n, |i| g_row[i] * gamma[i]);
            let sum_gx = lane_sum(n, |i| g_row[i] * gamma[i] * (row[i] - mu) * s);
            let (mg, mgx) = (sum_g / n as f32, sum_gx / n as f32);
            for (((o, &v), &d), &gm) in dx[r * n..(r + 1) * n].iter_mut().zip(row).zip(g_row).zip(gamma) {
                let xh = (v - mu) * s;
                *o = s * (d * gm - mg - xh * mgx);
            }
        }
    }
}

/// Gradients of [`forward`] given the output gradient `dy`.
///
/// # Panics
/// If the sizes disagree with `x` and `n`.
/// `mean` and `inv_std` are the forward's; `want` = [input, gamma, beta].
pub fn backward(
    x: &[f32],
    n: usize,
    gamma: &[f32],
    (mean, inv_std): (&[f32], &[f32]),
    dy: &[f32],
    want: [bool; 3],
) -> Grads {
    assert!(
        n > 0 && x.len().is_multiple_of(n) && dy.len() == x.len() && gamma.len() == n,
        "layer norm backward: sizes disagree"
    );
    let rows = x.len() / n;
    assert!(mean.len() == rows && inv_std.len() == rows, "layer norm backward: statistics disagree");
    let per = rows_per_task(n);
    let mut dx = want[0].then(|| vec![0f32; x.len()]);
    let tasks = rows.div_ceil(per);
    let dx_chunks: Vec<Option<&mut [f32]>> = match dx.as_mut() {
        Some(v) => v.chunks_mut(per * n).map(Some).collect(),
        None => (0..tasks).map(|_| None).collect(),
    };
    let partials: Vec<(Vec<f32>, Vec<f32>)> = dx_chunks
        .into_par_iter()
        .enumerate()
        .map(|(t, dx)| {
            let (a, b) = (t * per, ((t + 1) * per).min(rows));
            let (mut dg, mut db) = (vec![0f32; n], vec![0f32; n]);
            backward_rows(
                &x[a * n..b * n],
                &dy[a * n..b * n],
                n,
                gamma,
                &mean[a..b],
                &inv_std[a..b],
                dx,
                &mut dg,
                &mut db,
            );
            (dg, db)
        })
        .collect();
    let (mut d_gamma, mut d_beta) = (vec![0f32; n], vec![0f32; n]);
    for (dg, db) in &partials {
        for k in 0..n {
            d_gamma[k] += dg[k];
            d_beta[k] += db[k];
        }
    }
    Grads { input: dx, gamma: want[1].then_some(d_gamma), beta: want[2].then_some(d_beta) }
}
