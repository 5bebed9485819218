//! The DOAE network (SPEC section 3), the same architecture as `shared/peers/doae_peer.py`.
//!
//! ```text
//! uniform [B,Nu,7] ─ PosEmb ⊕ (o,c) ─ proj_uniform ─┐ (keys/values)
//! tokens_u [B,T,7] ─ PosEmb ⊕ (o,c) ─ proj_uniform ─┤
//!                                                  ├─ cat → queries [B,2T,W]
//! tokens_s [B,T,7] ─ PosEmb ⊕ (o,c) ─ proj_salient ─┤
//! salient [B,Ns,7] ─ PosEmb ⊕ (o,c) ─ proj_salient ─┘ (keys/values)
//! x = CrossBlock_u(queries, uniform) + CrossBlock_s(queries, salient)        [B,2T,W]
//! x = SelfBlock × encoder_layers (x);  (mean, logvar) = pre_kl(LN(x))         [B,2T,L] ×2
//! z = mean + ε·exp(logvar/2) (training) or mean (inference)
//! h = post_kl(z)                                                              [B,2T,W]
//! per head X ∈ {D (1), O (3), C (2)}:
//!     m = SelfBlock_X × decoder_layers (h)
//!     y = CrossBlock_X(query_proj_X(PosEmb(q)), m);  out = Linear(LN(y))      [B,Q,k]
//! ```
//!
//! Blocks are pre-LayerNorm: `x + Attn(LN1(x), LNkv(kv))`, then `x + MLP(LN2(x))` with a
//! GELU MLP of `mlp_ratio·width`; a cross block has its own LayerNorm for keys/values.
//! Attention projections have no bias (PyTorch's `bias=False`).

use burn::module::Module;
use burn::nn::{Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::gelu;
use burn::tensor::module::attention;
use burn::tensor::ops::AttentionModuleOptions;
use burn::tensor::{Device, Tensor, TensorData};

use crate::config::DoaeConfig;

/// Multi-head attention without biases (`nn.MultiheadAttention(bias=False)`).
#[derive(Module, Debug)]
pub struct Attention {
    query: Linear,
    /// Keys and values in one projection: `[width, 2·width]`.
    key_value: Linear,
    out: Linear,
    #[module(skip)]
    heads: usize,
}

impl Attention {
    fn new(width: usize, heads: usize, device: &Device) -> Self {
        let xavier = Initializer::XavierUniform { gain: 1.0 };
        Self {
            query: LinearConfig::new(width, width).with_bias(false).with_initializer(xavier.clone()).init(device),
            key_value: LinearConfig::new(width, 2 * width).with_bias(false).with_initializer(xavier).init(device),
            out: LinearConfig::new(width, width).with_bias(false).init(device),
            heads,
        }
    }

    /// # Shapes
    /// - `queries`: `[batch, nq, width]`
    /// - `context`: `[batch, nk, width]`
    /// - output: `[batch, nq, width]`
    pub fn forward(&self, queries: Tensor<3>, context: Tensor<3>) -> Tensor<3> {
        let h = self.heads;
        let q = self.query.forward(queries); // [batch, nq, width]
        let kv = self.key_value.forward(context); // [batch, nk, 2·width]: keys, then values

        // Fused on flex, else chunked over the queries: no score matrix kept for the backward.
        self.out.forward(crate::attention::multi_head(&q, &kv, h))
    }
}

/// `ln(x)` with epsilon `eps`, through the fused flex kernel when it applies.
fn norm<const D: usize>(ln: &LayerNorm, eps: f64, x: Tensor<D>) -> Tensor<D> {
    if let Some(beta) = &ln.beta {
        if let Some(y) = crate::fused::layer_norm(&x, &ln.gamma.val(), &beta.val(), eps) {
            return y;
        }
    }
    ln.forward(x)
}

/// Multi-head attention from burn's own operations, unchunked: the reference that
/// [`crate::fused::attention`] and [`crate::attention::memory_bounded`] are tested against
/// (the model itself runs [`crate::attention::multi_head`]).
///
/// # Shapes
/// - `q`: `[batch, nq, width]`, `kv`: `[batch, nk, 2·width]` (keys, then values) → `[batch, nq, width]`
pub fn attend_reference(q: Tensor<3>, kv: Tensor<3>, heads: usize) -> Tensor<3> {
    let [batch, nq, width] = q.dims();
    let nk = kv.dims()[1];
    let (h, d) = (heads, width / heads);
    let q = q.reshape([batch, nq, h, d]).swap_dims(1, 2); // [batch, heads, nq, d]
    let kv = kv.reshape([batch, nk, 2, h, d]); // [batch, nk, 2, heads, d]
    let k = kv.clone().narrow(2, 0, 1).reshape([batch, nk, h, d]).swap_dims(1, 2); // [batch, heads, nk, d]
    let v = kv.narrow(2, 1, 1).reshape([batch, nk, h, d]).swap_dims(1, 2); // [batch, heads, nk, d]
    let o = attention(q, k, v, None, None, AttentionModuleOptions::default()); // [batch, heads, nq, d]
    o.swap_dims(1, 2).reshape([batch, nq, width]) // [batch, nq, width]
}

/// A pre-LayerNorm transformer block; with `ln_context` it is a cross-attention block.
#[derive(Module, Debug)]
pub struct Block {
    ln_query: LayerNorm,
    ln_context: Option<LayerNorm>,
    attention: Attention,
    ln_mlp: LayerNorm,
    mlp_in: Linear,
    mlp_out: Linear,
    /// The LayerNorms' epsilon (burn's `LayerNorm` keeps its own private).
    #[module(skip)]
    eps: f64,
}

impl Block {
    fn new(config: &DoaeConfig, cross: bool, device: &Device) -> Self {
        let w = config.width;
        let ln = || LayerNormConfig::new(w).with_epsilon(config.layer_norm_eps).init(device);
        Self {
            ln_query: ln(),
            ln_context: cross.then(ln),
            attention: Attention::new(w, config.heads, device),
            ln_mlp: ln(),
            mlp_in: LinearConfig::new(w, config.mlp_ratio * w).init(device),
            mlp_out: LinearConfig::new(config.mlp_ratio * w, w).init(device),
            eps: config.layer_norm_eps,
        }
    }

    /// Self-attention block.
    ///
    /// # Shapes
    /// - `x`: `[batch, n, width]` → `[batch, n, width]`
    pub fn forward_self(&self, x: Tensor<3>) -> Tensor<3> {
        let q = norm(&self.ln_query, self.eps, x.clone()); // [batch, n, width]
        let x = x + self.attention.forward(q.clone(), q);
        self.mlp(x)
    }

    /// Cross-attention block: `x` attends to `context` (normalised by its own LayerNorm).
    ///
    /// # Shapes
    /// - `x`: `[batch, nq, width]`, `context`: `[batch, nk, width]` → `[batch, nq, width]`
    pub fn forward_cross(&self, x: Tensor<3>, context: Tensor<3>) -> Tensor<3> {
        let context = self.normalise_context(context);
        self.forward_cross_normalised(x, context)
    }

    /// The context LayerNorm of a cross block (identity for a self block).
    fn normalise_context(&self, context: Tensor<3>) -> Tensor<3> {
        match &self.ln_context {
            Some(ln) => norm(ln, self.eps, context),
            None => context,
        }
    }

    /// A cross block on an already normalised context (chunked decoding normalises once).
    fn forward_cross_normalised(&self, x: Tensor<3>, context: Tensor<3>) -> Tensor<3> {
        let q = norm(&self.ln_query, self.eps, x.clone()); // [batch, nq, width]
        let x = x + self.attention.forward(q, context);
        self.mlp(x)
    }

    fn mlp(&self, x: Tensor<3>) -> Tensor<3> {
        let h = self.mlp_in.forward(norm(&self.ln_mlp, self.eps, x.clone())); // [batch, n, ratio·width]
        let h = crate::fused::gelu(&h).unwrap_or_else(|| gelu(h));
        x + self.mlp_out.forward(h)
    }
}

/// One decoder head: its own self-attention stack over the latent, a query projection of the
/// position embedding, one cross-attention block and a LayerNorm + linear output.
#[derive(Module, Debug)]
pub struct DecoderHead {
    stack: Vec<Block>,
    query_proj: Linear,
    cross: Block,
    ln_out: LayerNorm,
    out: Linear,
    #[module(skip)]
    eps: f64,
}

impl DecoderHead {
    fn new(config: &DoaeConfig, outputs: usize, device: &Device) -> Self {
        Self {
            stack: (0..config.decoder_layers).map(|_| Block::new(config, false, device)).collect(),
            query_proj: LinearConfig::new(config.embed_dims(), config.width).init(device),
            cross: Block::new(config, true, device),
            ln_out: LayerNormConfig::new(config.width).with_epsilon(config.layer_norm_eps).init(device),
            out: LinearConfig::new(config.width, outputs).init(device),
            eps: config.layer_norm_eps,
        }
    }

    /// The query-independent part: the self-attention stack and the context LayerNorm of the
    /// cross block.
    ///
    /// # Shapes
    /// - `h`: `[batch, 2T, width]` → `[batch, 2T, width]`
    fn memory(&self, h: Tensor<3>) -> Tensor<3> {
        let mut x = h;
        for block in &self.stack {
            x = block.forward_self(x);
        }
        self.cross.normalise_context(x)
    }

    /// # Shapes
    /// - `memory`: `[batch, 2T, width]`, `query_embedding`: `[batch, Q, embed]` → `[batch, Q, outputs]`
    fn query(&self, memory: Tensor<3>, query_embedding: Tensor<3>) -> Tensor<3> {
        let q = self.query_proj.forward(query_embedding); // [batch, Q, width]
        let y = self.cross.forward_cross_normalised(q, memory); // [batch, Q, width]
        self.out.forward(norm(&self.ln_out, self.eps, y)) // [batch, Q, outputs]
    }
}

/// What the decoder predicts at the queries.
#[derive(Debug, Clone)]
pub struct Decoded {
    /// Signed distance, `[batch, Q, 1]`.
    pub sdf: Tensor<3>,
    /// Orientation (not normalised), `[batch, Q, 3]`.
    pub orientation: Tensor<3>,
    /// Class logits (bust, hair), `[batch, Q, 2]`.
    pub class_logits: Tensor<3>,
}

/// The decoder's per-head memories for one latent code (see [`Doae::decoder_memory`]).
#[derive(Debug, Clone)]
pub struct DecoderMemory {
    sdf: Tensor<3>,
    orientation: Tensor<3>,
    class: Tensor<3>,
}

/// One encoder branch: the sampled cloud (keys/values) and its FPS tokens (queries).
#[derive(Debug, Clone)]
pub struct Cloud {
    /// `[batch, N, 7]` rows `[x, o, c]`.
    pub points: Tensor<3>,
    /// `[batch, tokens, 7]`, a subset of `points` picked by FPS.
    pub tokens: Tensor<3>,
}

impl Cloud {
    /// A batch from rows on the CPU: FPS (starting at each cloud's first point) picks the
    /// tokens. All clouds of the batch must have the same length.
    pub fn from_rows(batch: &[&[[f32; 7]]], tokens: usize, device: &Device) -> Self {
        let picks: Vec<Vec<usize>> =
            batch.iter().map(|rows| crate::fps::farthest_point_sampling_rows(rows, tokens, 0)).collect();
        Self::from_rows_and_tokens(batch, &picks, device)
    }

    /// A batch from rows and the token indices into them.
    pub fn from_rows_and_tokens(batch: &[&[[f32; 7]]], tokens: &[Vec<usize>], device: &Device) -> Self {
        let n = batch.first().map_or(0, |r| r.len());
        let t = tokens.first().map_or(0, |r| r.len());
        let mut points: Vec<f32> = Vec::with_capacity(batch.len() * n * 7);
        let mut toks: Vec<f32> = Vec::with_capacity(batch.len() * t * 7);
        for (rows, picks) in batch.iter().zip(tokens) {
            assert_eq!(rows.len(), n, "clouds of one batch must have the same length");
            points.extend(rows.iter().flatten());
            toks.extend(picks.iter().flat_map(|&i| rows[i]));
        }
        Self {
            points: Tensor::from_data(TensorData::new(points, [batch.len(), n, 7]), device),
            tokens: Tensor::from_data(TensorData::new(toks, [batch.len(), t, 7]), device),
        }
    }
}

/// The Dual Orientation AutoEncoder.
#[derive(Module, Debug)]
pub struct Doae {
    proj_uniform: Linear,
    proj_salient: Linear,
    cross_uniform: Block,
    cross_salient: Block,
    encoder: Vec<Block>,
    ln_latent: LayerNorm,
    pre_kl: Linear,
    post_kl: Linear,
    sdf_head: DecoderHead,
    orientation_head: DecoderHead,
    class_head: DecoderHead,
    #[module(skip)]
    config: DoaeConfig,
}

/// burn's initialisers draw from the backend's (process-wide) RNG and parameters initialise
/// lazily: seeding, building and materialising a model happen under this lock, so a seeded
/// model is the same whatever else the process does at the same time.
static INIT_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Forces every lazily initialised parameter.
struct Materialise;

impl burn::module::ModuleVisitor for Materialise {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        let _ = param.val();
    }
}

impl DoaeConfig {
    /// A freshly initialised model on `device` (weights from the backend's current RNG
    /// state; see [`DoaeConfig::init_seeded`] for reproducible ones).
    pub fn init(&self, device: &Device) -> Doae {
        let _guard = INIT_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        let model = self.build(device);
        model.visit(&mut Materialise);
        model
    }

    /// A model whose weights depend on `seed` only.
    pub fn init_seeded(&self, device: &Device, seed: u64) -> Doae {
        let _guard = INIT_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        device.seed(seed);
        let model = self.build(device);
        model.visit(&mut Materialise);
        model
    }

    fn build(&self, device: &Device) -> Doae {
        let feature_dims = self.embed_dims() + 4;
        Doae {
            proj_uniform: LinearConfig::new(feature_dims, self.width).init(device),
            proj_salient: LinearConfig::new(feature_dims, self.width).init(device),
            cross_uniform: Block::new(self, true, device),
            cross_salient: Block::new(self, true, device),
            encoder: (0..self.encoder_layers).map(|_| Block::new(self, false, device)).collect(),
            ln_latent: LayerNormConfig::new(self.width).with_epsilon(self.layer_norm_eps).init(device),
            pre_kl: LinearConfig::new(self.width, 2 * self.latent_channels).init(device),
            post_kl: LinearConfig::new(self.latent_channels, self.width).init(device),
            sdf_head: DecoderHead::new(self, 1, device),
            orientation_head: DecoderHead::new(self, 3, device),
            class_head: DecoderHead::new(self, 2, device),
            config: self.clone(),
        }
    }
}

/// NeRF/Fourier position embedding: `[x, sin(b·2^k x), cos(b·2^k x)]`, k = 0…n−1, the sines
/// and cosines ordered axis-major (x·2⁰ … x·2ⁿ⁻¹, y·2⁰ …), as the peer's `Fourier` (b = 1).
///
/// # Shapes
/// - `xyz`: `[batch, n, 3]` → `[batch, n, 3 + 6·frequencies]`
pub fn fourier_embedding(xyz: Tensor<3>, frequencies: usize, base: f32) -> Tensor<3> {
    let [b, n, _] = xyz.dims();
    let freqs: Vec<f32> = (0..frequencies).map(|k| base * (1u32 << k) as f32).collect();
    let freqs =
        Tensor::<1>::from_data(TensorData::new(freqs, [frequencies]), &xyz.device()).reshape([1, 1, 1, frequencies]);
    let scaled = (xyz.clone().unsqueeze_dim::<4>(3) * freqs).reshape([b, n, 3 * frequencies]); // [batch, n, 3·f]
    Tensor::cat(vec![xyz, scaled.clone().sin(), scaled.cos()], 2)
}

impl Doae {
    /// The configuration this model was built from.
    pub fn config(&self) -> &DoaeConfig {
        &self.config
    }

    /// `PosEmb(u)` of the normalised positions `u = (xyz − centre) / half_extent`.
    ///
    /// # Shapes
    /// - `xyz`: `[batch, n, 3]` → `[batch, n, embed_dims]`
    fn embed_positions(&self, xyz: Tensor<3>) -> Tensor<3> {
        let c = &self.config;
        let centre = Tensor::<1>::from_data(TensorData::new(c.position_centre_m.to_vec(), [3]), &xyz.device())
            .reshape([1, 1, 3]);
        let u = (xyz - centre).div_scalar(c.position_half_extent_m); // exact for the defaults (x − 0) / 1
        fourier_embedding(u, c.fourier_frequencies, c.frequency_base)
    }

    /// `proj(PosEmb(xyz) ⊕ (o, c))`.
    ///
    /// # Shapes
    /// - `rows`: `[batch, n, 7]` → `[batch, n, width]`
    fn embed_rows(&self, rows: Tensor<3>, proj: &Linear) -> Tensor<3> {
        let xyz = rows.clone().narrow(2, 0, 3); // [batch, n, 3]
        let rest = rows.narrow(2, 3, 4); // [batch, n, 4]
        let features = Tensor::cat(vec![self.embed_positions(xyz), rest], 2); // [batch, n, 55]
        proj.forward(features)
    }

    /// Encodes the two clouds to the mean and the clamped log-variance of the latent.
    ///
    /// # Shapes
    /// - `uniform.points`: `[batch, Nu, 7]`, `uniform.tokens`: `[batch, T, 7]`
    /// - `salient.points`: `[batch, Ns, 7]`, `salient.tokens`: `[batch, T, 7]`
    /// - outputs: `mean`, `logvar`: `[batch, 2T, latent]` (uniform tokens first)
    pub fn encode(&self, uniform: Cloud, salient: Cloud) -> (Tensor<3>, Tensor<3>) {
        let kv_uniform = self.embed_rows(uniform.points, &self.proj_uniform); // [batch, Nu, width]
        let kv_salient = self.embed_rows(salient.points, &self.proj_salient); // [batch, Ns, width]
        let queries = Tensor::cat(
            vec![
                self.embed_rows(uniform.tokens, &self.proj_uniform),
                self.embed_rows(salient.tokens, &self.proj_salient),
            ],
            1,
        ); // [batch, 2T, width]
        let mut x = self.cross_uniform.forward_cross(queries.clone(), kv_uniform)
            + self.cross_salient.forward_cross(queries, kv_salient);
        for block in &self.encoder {
            x = block.forward_self(x);
        }
        let moments = self.pre_kl.forward(norm(&self.ln_latent, self.config.layer_norm_eps, x)); // [batch, 2T, 2·latent]
        let l = self.config.latent_channels;
        let mean = moments.clone().narrow(2, 0, l);
        let logvar = moments.narrow(2, l, l).clamp(self.config.logvar_min, self.config.logvar_max);
        (mean, logvar)
    }

    /// The reparameterised sample `mean + noise·exp(logvar/2)` for standard normal `noise`.
    ///
    /// # Shapes
    /// all `[batch, 2T, latent]`
    pub fn reparameterise(mean: Tensor<3>, logvar: Tensor<3>, noise: Tensor<3>) -> Tensor<3> {
        mean + noise * logvar.mul_scalar(0.5).exp()
    }

    /// The query-independent half of the decoder: `post_kl` and each head's self-attention
    /// stack. Decoding many query chunks against one latent computes it once.
    ///
    /// # Shapes
    /// - `z`: `[batch, 2T, latent]`
    pub fn decoder_memory(&self, z: Tensor<3>) -> DecoderMemory {
        let h = self.post_kl.forward(z); // [batch, 2T, width]
        DecoderMemory {
            sdf: self.sdf_head.memory(h.clone()),
            orientation: self.orientation_head.memory(h.clone()),
            class: self.class_head.memory(h),
        }
    }

    /// Decodes queries against a precomputed memory.
    ///
    /// # Shapes
    /// - `queries`: `[batch, Q, 3]` → see [`Decoded`]
    pub fn decode_memory(&self, memory: &DecoderMemory, queries: Tensor<3>) -> Decoded {
        let e = self.embed_positions(queries); // [batch, Q, 51]
        Decoded {
            sdf: self.sdf_head.query(memory.sdf.clone(), e.clone()),
            orientation: self.orientation_head.query(memory.orientation.clone(), e.clone()),
            class_logits: self.class_head.query(memory.class.clone(), e),
        }
    }

    /// Decodes signed distance, orientation and class logits at the queries.
    ///
    /// # Shapes
    /// - `z`: `[batch, 2T, latent]`, `queries`: `[batch, Q, 3]` → see [`Decoded`]
    pub fn decode(&self, z: Tensor<3>, queries: Tensor<3>) -> Decoded {
        let memory = self.decoder_memory(z);
        self.decode_memory(&memory, queries)
    }

    /// Decodes any number of points (millions, for the inference grid) against one latent
    /// code, `chunk` queries at a time, computing the decoder memory once. Use a model without
    /// autodiff (`model.valid()`) so nothing is recorded.
    ///
    /// # Shapes
    /// - `z`: `[1, 2T, latent]`; `queries`: N points → N rows of each output
    pub fn decode_chunked(&self, z: Tensor<3>, queries: &[[f32; 3]], chunk: usize) -> DecodedPoints {
        let device = z.device();
        let memory = self.decoder_memory(z);
        let mut out = DecodedPoints::with_capacity(queries.len());
        for part in queries.chunks(chunk.max(1)) {
            let q: Vec<f32> = part.iter().flatten().copied().collect();
            let q = Tensor::<3>::from_data(TensorData::new(q, [1, part.len(), 3]), &device);
            let d = self.decode_memory(&memory, q);
            out.sdf.extend(tensor_vec(d.sdf));
            out.orientation.extend(tensor_vec(d.orientation).chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
            out.class_logits.extend(tensor_vec(d.class_logits).chunks_exact(2).map(|c| [c[0], c[1]]));
        }
        out
    }
}

/// Decoder outputs on the CPU, one entry per query.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DecodedPoints {
    pub sdf: Vec<f32>,
    pub orientation: Vec<[f32; 3]>,
    pub class_logits: Vec<[f32; 2]>,
}

impl DecodedPoints {
    fn with_capacity(n: usize) -> Self {
        Self { sdf: Vec::with_capacity(n), orientation: Vec::with_capacity(n), class_logits: Vec::with_capacity(n) }
    }

    /// Whether a point is hair (class logit 1 above logit 0).
    pub fn is_hair(&self, i: usize) -> bool {
        self.class_logits[i][1] > self.class_logits[i][0]
    }
}

/// A float tensor's values on the CPU, row-major.
pub fn tensor_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec_as::<f32>().expect("a float tensor reads back as f32")
}
