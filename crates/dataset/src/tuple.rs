//! The in-memory training tuple.

use serde::{Deserialize, Serialize};

/// Supervision queries with their labels.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Queries {
    pub points: Vec<[f32; 3]>,
    pub sdf: Vec<f32>,
    pub orientation: Vec<[f32; 3]>,
    pub class: Vec<u8>,
    pub bin: Vec<u16>,
    /// Running bin counts once [`Queries::arrange`]d (the layout of [`crate::layout`]):
    /// `bin_offsets[b + 1] - bin_offsets[b]` queries in bin `b`, the hair queries being rows
    /// `0..bin_offsets[B]` (`B` the bust bin) and the bust's the rest; empty before.
    pub bin_offsets: Vec<u64>,
    /// The even table of the layout (`[x, y, z, ox, oy, oz, sdf]` rows, whole rounds of one
    /// row per non-empty hair bin); empty before [`Queries::arrange`].
    pub even: Vec<[f32; 7]>,
}

impl Queries {
    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// Everything about a tuple that is not a big array: provenance, parameters, tags, counts.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TupleInfo {
    /// Hairstyle name (file stem, unique in a dataset).
    pub name: String,
    /// Source strand file.
    pub source: String,
    /// Frame preset applied on load.
    pub frame: String,
    pub hairtool_version: String,
    /// Every synthesis parameter, as JSON.
    pub params: serde_json::Value,
    /// Style tags (curliness, length class) as JSON.
    pub tags: serde_json::Value,
    /// Counts of every output and of what cleaning dropped, as JSON.
    pub counts: serde_json::Value,
    /// Seconds per stage, as JSON.
    pub seconds: serde_json::Value,
}

/// One hairstyle's training tuple.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Tuple {
    pub info: TupleInfo,
    /// `P_uniform` rows `[x, y, z, ox, oy, oz, c]`.
    pub uniform: Vec<[f32; 7]>,
    /// `P_salient` rows `[x, y, z, ox, oy, oz, 1]`.
    pub salient: Vec<[f32; 7]>,
    pub queries: Queries,
    /// `M_surface` vertices and faces.
    pub mesh_vertices: Vec<[f32; 3]>,
    pub mesh_faces: Vec<[u32; 3]>,
}
