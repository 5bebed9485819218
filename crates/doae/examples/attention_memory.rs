//! Peak memory of one attention step (forward and backward) on flex, where the score tensors
//! dominate: 1 × 4 heads × 4 096 queries × 4 096 tokens (268 MB per score tensor), through
//! burn's unchunked attention or the memory-bounded node (256 queries per chunk: 16.8 MB
//! blocks). One path per process, so the peak (`VmHWM`) is that path's:
//!
//! ```sh
//! cargo run --release -p hairtool-doae --example attention_memory -- reference
//! cargo run --release -p hairtool-doae --example attention_memory -- chunked
//! ```

use hairtool_doae::attention::memory_bounded;
use hairtool_doae::burn::tensor::{Device, Tensor, TensorData};
use hairtool_doae::model::attend_reference;
use rand::{Rng, SeedableRng};

fn main() {
    let path = std::env::args().nth(1).unwrap_or_default();
    if path != "reference" && path != "chunked" {
        eprintln!("usage: attention_memory reference|chunked");
        std::process::exit(2);
    }
    let (batch, n, width, heads) = (1, 4096, 64, 4);
    let device = Device::flex().autodiff();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut random = |len: usize| (0..len).map(|_| rng.random_range(-1.0f32..1.0)).collect::<Vec<_>>();
    let q =
        Tensor::<3>::from_data(TensorData::new(random(batch * n * width), [batch, n, width]), &device).require_grad();
    let kv = Tensor::<3>::from_data(TensorData::new(random(batch * n * 2 * width), [batch, n, 2 * width]), &device)
        .require_grad();
    let out = if path == "reference" {
        attend_reference(q.clone(), kv.clone(), heads)
    } else {
        memory_bounded(&q, &kv, heads, 256)
    };
    let grads = out.sum().backward();
    let ok = q.grad(&grads).is_some() && kv.grad(&grads).is_some();
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let peak = status.lines().find(|l| l.starts_with("VmHWM")).unwrap_or("VmHWM: unknown");
    println!("{path}: {peak} (gradients: {})", if ok { "yes" } else { "missing" });
}
