//! A training batch on the CPU and its move to a device.

use burn::tensor::{Device, Tensor, TensorData};

use crate::loss::Targets;
use crate::model::Cloud;
use crate::sampling::Draw;

/// A batch as flat row-major arrays (what the draws of several hairstyles give).
#[derive(Debug, Clone, PartialEq)]
pub struct HostBatch {
    pub batch: usize,
    pub tokens: usize,
    pub n_uniform: usize,
    pub n_salient: usize,
    pub n_queries: usize,
    /// `[batch, n_uniform, 7]`
    pub uniform: Vec<f32>,
    /// `[batch, tokens, 7]`
    pub uniform_tokens: Vec<f32>,
    /// `[batch, n_salient, 7]`
    pub salient: Vec<f32>,
    /// `[batch, tokens, 7]`
    pub salient_tokens: Vec<f32>,
    /// `[batch, n_queries, 3]`
    pub query_points: Vec<f32>,
    /// `[batch, n_queries]`
    pub sdf: Vec<f32>,
    /// `[batch, n_queries, 3]`
    pub orientation: Vec<f32>,
    /// `[batch, n_queries]`, 0 bust, 1 hair.
    pub class: Vec<u8>,
}

/// A batch on a device.
#[derive(Debug, Clone)]
pub struct DeviceBatch {
    pub uniform: Cloud,
    pub salient: Cloud,
    /// `[batch, Q, 3]`
    pub queries: Tensor<3>,
    pub targets: Targets,
}

impl HostBatch {
    /// Assembles draws (all of the same sizes; at least one).
    pub fn from_draws(draws: &[Draw]) -> Self {
        let first = &draws[0];
        let (tokens, n_uniform, n_salient, n_queries) =
            (first.uniform_tokens.len(), first.uniform.len(), first.salient.len(), first.queries.len());
        let batch = draws.len();
        let mut b = Self {
            batch,
            tokens,
            n_uniform,
            n_salient,
            n_queries,
            uniform: Vec::with_capacity(batch * n_uniform * 7),
            uniform_tokens: Vec::with_capacity(batch * tokens * 7),
            salient: Vec::with_capacity(batch * n_salient * 7),
            salient_tokens: Vec::with_capacity(batch * tokens * 7),
            query_points: Vec::with_capacity(batch * n_queries * 3),
            sdf: Vec::with_capacity(batch * n_queries),
            orientation: Vec::with_capacity(batch * n_queries * 3),
            class: Vec::with_capacity(batch * n_queries),
        };
        for d in draws {
            b.uniform.extend(d.uniform.iter().flatten());
            b.uniform_tokens.extend(d.uniform_tokens.iter().flat_map(|&i| d.uniform[i]));
            b.salient.extend(d.salient.iter().flatten());
            b.salient_tokens.extend(d.salient_tokens.iter().flat_map(|&i| d.salient[i]));
            b.query_points.extend(d.queries.points.iter().flatten());
            b.sdf.extend(&d.queries.sdf);
            b.orientation.extend(d.queries.orientation.iter().flatten());
            b.class.extend(&d.class);
        }
        b
    }

    /// Hairstyles `start..start + len` of the batch (the share of one device).
    pub fn slice(&self, start: usize, len: usize) -> Self {
        let cut = |v: &[f32], per: usize| v[start * per..(start + len) * per].to_vec();
        Self {
            batch: len,
            tokens: self.tokens,
            n_uniform: self.n_uniform,
            n_salient: self.n_salient,
            n_queries: self.n_queries,
            uniform: cut(&self.uniform, self.n_uniform * 7),
            uniform_tokens: cut(&self.uniform_tokens, self.tokens * 7),
            salient: cut(&self.salient, self.n_salient * 7),
            salient_tokens: cut(&self.salient_tokens, self.tokens * 7),
            query_points: cut(&self.query_points, self.n_queries * 3),
            sdf: cut(&self.sdf, self.n_queries),
            orientation: cut(&self.orientation, self.n_queries * 3),
            class: self.class[start * self.n_queries..(start + len) * self.n_queries].to_vec(),
        }
    }

    /// Moves the batch to `device`.
    pub fn to_device(&self, device: &Device) -> DeviceBatch {
        let t = |v: &[f32], shape: [usize; 3]| Tensor::<3>::from_data(TensorData::new(v.to_vec(), shape), device);
        let (b, k) = (self.batch, self.tokens);
        DeviceBatch {
            uniform: Cloud {
                points: t(&self.uniform, [b, self.n_uniform, 7]),
                tokens: t(&self.uniform_tokens, [b, k, 7]),
            },
            salient: Cloud {
                points: t(&self.salient, [b, self.n_salient, 7]),
                tokens: t(&self.salient_tokens, [b, k, 7]),
            },
            queries: t(&self.query_points, [b, self.n_queries, 3]),
            targets: Targets::from_slices(b, self.n_queries, &self.sdf, &self.orientation, &self.class, device),
        }
    }
}
