//! The fused flex kernels (`hairtool_doae::fused`) against burn's own operations, forward and
//! backward, at the shapes of the peer configuration's decoder (8 192 queries, 512 latent
//! tokens, width 128, 4 heads, MLP 512), batch 1 (latent step) and 4 (training step).
//! Prints one line per kernel: milliseconds per forward + backward, burn vs fused.
//!
//! ```text
//! cargo run --release -p hairtool-doae --example bench_kernels -- [--threads 2]
//! ```

use std::time::Instant;

use hairtool_doae::burn::nn::LayerNormConfig;
use hairtool_doae::burn::tensor::activation::gelu;
use hairtool_doae::burn::tensor::{Device, Distribution, Tensor};
use hairtool_doae::fused;
use hairtool_doae::model::attend_reference;

fn ms(f: &dyn Fn()) -> f64 {
    f();
    let t = Instant::now();
    for _ in 0..10 {
        f();
    }
    t.elapsed().as_secs_f64() / 10.0 * 1e3
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let threads = args
        .iter()
        .position(|a| a == "--threads")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(2);
    rayon::ThreadPoolBuilder::new().num_threads(threads).build_global().ok();
    hairtool_dataset::alloc::keep_freed_memory(hairtool_dataset::alloc::Arenas::PerThread);
    let normal = Distribution::Normal(0.0, 1.0);
    let device = Device::flex().autodiff();
    for batch in [1usize, 4] {
        let (nq, nk, width, heads, hidden) = (8192, 512, 128, 4, 512);
        // Attention: queries tracked in training only (the latent step's are constants).
        let q = Tensor::<3>::random([batch, nq, width], normal, &device);
        let q = if batch > 1 { q.require_grad() } else { q };
        let kv = Tensor::<3>::random([batch, nk, 2 * width], normal, &device).require_grad();
        let dy = Tensor::<3>::random([batch, nq, width], normal, &device);
        let attention = |use_fused: bool| {
            ms(&|| {
                let o = if use_fused {
                    fused::attention(&q, &kv, heads).expect("flex")
                } else {
                    attend_reference(q.clone(), kv.clone(), heads)
                };
                let g = (o * dy.clone()).sum().backward();
                let _ = kv.grad(&g);
            })
        };
        let x = Tensor::<2>::random([batch * nq, hidden], normal, &device).require_grad();
        let dx = Tensor::<2>::random([batch * nq, hidden], normal, &device);
        let gelu_ms = |use_fused: bool| {
            ms(&|| {
                let y = if use_fused { fused::gelu(&x).expect("flex") } else { gelu(x.clone()) };
                let g = (y * dx.clone()).sum().backward();
                let _ = x.grad(&g);
            })
        };
        let ln = LayerNormConfig::new(width).init(&device);
        let beta = ln.beta.as_ref().expect("bias").val();
        let y = Tensor::<2>::random([batch * nq, width], normal, &device).require_grad();
        let dln = Tensor::<2>::random([batch * nq, width], normal, &device);
        let ln_ms = |use_fused: bool| {
            ms(&|| {
                let o = if use_fused {
                    fused::layer_norm(&y, &ln.gamma.val(), &beta, 1e-5).expect("flex")
                } else {
                    ln.forward(y.clone())
                };
                let g = (o * dln.clone()).sum().backward();
                let _ = y.grad(&g);
            })
        };
        println!("batch {batch}: attention {:.1} → {:.1} ms, GELU {:.1} → {:.1} ms, LayerNorm {:.1} → {:.1} ms (burn → fused, forward + backward)",
            attention(false), attention(true), gelu_ms(false), gelu_ms(true), ln_ms(false), ln_ms(true));
    }
}
