//! Alembic (`.abc`, Ogawa container) groom export: one `ICurves` of linear, non-periodic
//! curves with the attributes Unreal's groom importer reads, for Unreal and Blender.
//!
//! **Layout.** `/hair` is an identity `Xform` (`AbcGeom_Xform_v3`) whose `.userProperties`
//! carry the groom-scope properties of Epic's "Alembic for Grooms Specification":
//! `groom_version_major` = 1 and `groom_version_minor` = 5 (int16 scalars) and `groom_tool`
//! (string, `hairtool <version>`). Its child `/hair/hairShape` is the `ICurves`
//! (`AbcGeom_Curve_v2`) with `P` (float32 × 3, vertex scope), `nVertices` (int32 per curve),
//! `curveBasisAndType` = linear, non-periodic, no basis, `.selfBnds`, a **per-vertex** `width`
//! of [`STRAND_WIDTH_CM`] (Blender 5.0 reads the width only per vertex: it drops a constant one;
//! Unreal reads either), and in `.arbGeomParams` two per-curve (uniform scope) int32
//! attributes of the same specification: `groom_group_id` (0: one group) and `groom_id` (the
//! index of the strand in the hairstyle, so a skipped strand leaves a gap). Not written:
//! `groom_guide` (absent, Unreal generates guides from the strands), `groom_root_uv` (absent,
//! Unreal computes a spherical mapping), `groom_width` (Unreal converts the curves' `width`
//! into it), `groom_color` (hairtool has no colours).
//!
//! **Units and axes.** hairtool works in metres, y up (the USC frame). The file is in
//! **centimetres, y up**, the convention of Epic's own groom exporters and of Maya: Unreal's
//! importer reads file units as centimetres and applies only its import dialog's Scale and
//! Rotation, so set Rotation X = 90° there to stand the groom up in Unreal's z-up world
//! (widths follow Scale). Blender's importer converts y up to its z up itself; import with
//! Scale 0.01 to get metres. Positions are stored as the f32 product `x · 100`.
//!
//! **What cannot be stored.** Strands with fewer than two points are skipped (a linear curve
//! needs two). Non-finite coordinates, or coordinates that overflow f32 in centimetres, are
//! an error. A hairstyle with no strand of two points gives a valid file with an empty
//! `ICurves` (Blender imports an empty object; Unreal refuses a groom without curves).
//!
//! **Container.** Ogawa as Alembic 1.8's writer lays it out: the 16-byte header (`Ogawa`, the
//! frozen byte 0xff, format version 1, the root group's offset), groups of child offsets, data
//! blocks with a u64 size; every sample is its 16-byte MurmurHash3 x64-128 key followed by the
//! bytes; identical samples are stored once; objects and properties carry SpookyHash V2
//! digests; metadata strings shorter than 256 bytes are indexed. [`read_archive`] parses such
//! files (this writer's, Blender's) for tests and checks; hairtool does not read `.abc` as a
//! strand format.

use std::collections::HashMap;

use glam::Vec3;

use crate::bytes::ParseError;
use crate::Hairstyle;

/// Width of every curve, in centimetres (0.1 mm, a thick human hair; as the USD export).
pub const STRAND_WIDTH_CM: f32 = 0.01;

/// Centimetres per metre: the file is in centimetres.
pub const CM_PER_M: f32 = 100.0;

/// `groom_version_major` / `groom_version_minor`: the version of Epic's groom schema followed.
pub const GROOM_VERSION: (i16, i16) = (1, 5);

/// The Alembic library version this layout follows, stored where Alembic stores its own.
const LIBRARY_VERSION: i32 = 10800;

const DATA_BIT: u64 = 0x8000_0000_0000_0000;
const EMPTY_DATA: u64 = DATA_BIT;
const EMPTY_GROUP: u64 = 0;

/// Alembic's plain-old-data types, numbered as in the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pod {
    Bool,
    U8,
    I8,
    U16,
    I16,
    U32,
    I32,
    U64,
    I64,
    F16,
    F32,
    F64,
    String,
    Wstring,
}

impl Pod {
    fn from_code(code: u32) -> Option<Self> {
        use Pod::*;
        [Bool, U8, I8, U16, I16, U32, I32, U64, I64, F16, F32, F64, String, Wstring].get(code as usize).copied()
    }

    fn code(self) -> u8 {
        self as u8
    }

    /// Bytes of one value (strings: of one character).
    fn size(self) -> usize {
        match self {
            Pod::Bool | Pod::U8 | Pod::I8 | Pod::String => 1,
            Pod::U16 | Pod::I16 | Pod::F16 => 2,
            Pod::U32 | Pod::I32 | Pod::F32 | Pod::Wstring => 4,
            Pod::U64 | Pod::I64 | Pod::F64 => 8,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Hashes: MurmurHash3 x64-128 keys of samples, SpookyHash V2 digests of properties and objects.
// ---------------------------------------------------------------------------------------------

/// MurmurHash3 x64-128 with seed 0, as Alembic keys its samples (little-endian words).
pub fn murmur3_x64_128(data: &[u8]) -> [u8; 16] {
    const C1: u64 = 0x87c3_7b91_1142_53d5;
    const C2: u64 = 0x4cf5_ad43_2745_937f;
    let mix_k1 = |k: u64| k.wrapping_mul(C1).rotate_left(31).wrapping_mul(C2);
    let mix_k2 = |k: u64| k.wrapping_mul(C2).rotate_left(33).wrapping_mul(C1);
    let (mut h1, mut h2) = (0u64, 0u64);
    let mut blocks = data.chunks_exact(16);
    for b in &mut blocks {
        let k1 = u64::from_le_bytes(b[..8].try_into().unwrap_or([0; 8]));
        let k2 = u64::from_le_bytes(b[8..].try_into().unwrap_or([0; 8]));
        h1 ^= mix_k1(k1);
        h1 = h1.rotate_left(27).wrapping_add(h2).wrapping_mul(5).wrapping_add(0x52dc_e729);
        h2 ^= mix_k2(k2);
        h2 = h2.rotate_left(31).wrapping_add(h1).wrapping_mul(5).wrapping_add(0x3849_5ab5);
    }
    let tail = blocks.remainder();
    let word = |bytes: &[u8]| bytes.iter().rev().fold(0u64, |w, &b| (w << 8) | u64::from(b));
    if tail.len() > 8 {
        h2 ^= mix_k2(word(&tail[8..]));
    }
    if !tail.is_empty() {
        h1 ^= mix_k1(word(&tail[..tail.len().min(8)]));
    }
    let len = data.len() as u64;
    h1 ^= len;
    h2 ^= len;
    h1 = h1.wrapping_add(h2);
    h2 = h2.wrapping_add(h1);
    let fmix = |mut k: u64| {
        k ^= k >> 33;
        k = k.wrapping_mul(0xff51_afd7_ed55_8ccd);
        k ^= k >> 33;
        k = k.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
        k ^ (k >> 33)
    };
    h1 = fmix(h1);
    h2 = fmix(h2);
    h1 = h1.wrapping_add(h2);
    h2 = h2.wrapping_add(h1);
    let mut out = [0u8; 16];
    out[..8].copy_from_slice(&h1.to_le_bytes());
    out[8..].copy_from_slice(&h2.to_le_bytes());
    out
}

/// Bob Jenkins' SpookyHash V2 (128-bit), incremental, with the buffer semantics of Alembic's
/// copy (its `final_` leaves the state as Alembic's `Final` does, so hashing may go on after).
#[derive(Clone)]
struct Spooky {
    data: [u8; 192],
    state: [u64; 12],
    length: usize,
    remainder: usize,
}

const SC_CONST: u64 = 0xdead_beef_dead_beef;
const SC_BLOCK: usize = 96;
const SC_BUF: usize = 192;

fn words<const N: usize>(bytes: &[u8]) -> [u64; N] {
    let mut w = [0u64; N];
    for (i, v) in w.iter_mut().enumerate() {
        let mut b = [0u8; 8];
        b.copy_from_slice(&bytes[i * 8..i * 8 + 8]);
        *v = u64::from_le_bytes(b);
    }
    w
}

fn spooky_mix(d: &[u64; 12], s: &mut [u64; 12]) {
    const R: [u32; 12] = [11, 32, 43, 31, 17, 28, 39, 57, 55, 54, 22, 46];
    for i in 0..12 {
        s[i] = s[i].wrapping_add(d[i]);
        s[(i + 2) % 12] ^= s[(i + 10) % 12];
        s[(i + 11) % 12] ^= s[i];
        s[i] = s[i].rotate_left(R[i]);
        s[(i + 11) % 12] = s[(i + 11) % 12].wrapping_add(s[(i + 1) % 12]);
    }
}

fn spooky_end_partial(h: &mut [u64; 12]) {
    const R: [u32; 12] = [44, 15, 34, 21, 38, 33, 10, 13, 38, 53, 42, 54];
    for (i, r) in R.iter().enumerate() {
        let (a, b, c) = ((i + 11) % 12, (i + 1) % 12, (i + 2) % 12);
        h[a] = h[a].wrapping_add(h[b]);
        h[c] ^= h[a];
        h[b] = h[b].rotate_left(*r);
    }
}

fn spooky_end(d: &[u64; 12], h: &mut [u64; 12]) {
    for i in 0..12 {
        h[i] = h[i].wrapping_add(d[i]);
    }
    spooky_end_partial(h);
    spooky_end_partial(h);
    spooky_end_partial(h);
}

fn spooky_short_mix(h: &mut [u64; 4]) {
    const R: [u32; 12] = [50, 52, 30, 41, 54, 48, 38, 37, 62, 34, 5, 36];
    for (j, r) in R.iter().enumerate() {
        let (x, y, z) = ((j + 2) % 4, (j + 3) % 4, j % 4);
        h[x] = h[x].rotate_left(*r);
        h[x] = h[x].wrapping_add(h[y]);
        h[z] ^= h[x];
    }
}

fn spooky_short_end(h: &mut [u64; 4]) {
    const R: [u32; 11] = [15, 52, 26, 51, 28, 9, 47, 54, 32, 25, 63];
    for (j, r) in R.iter().enumerate() {
        let (x, y) = ((j + 3) % 4, (j + 2) % 4);
        h[x] ^= h[y];
        h[y] = h[y].rotate_left(*r);
        h[x] = h[x].wrapping_add(h[y]);
    }
}

fn spooky_short(message: &[u8], seed: (u64, u64)) -> (u64, u64) {
    let length = message.len();
    let mut h = [seed.0, seed.1, SC_CONST, SC_CONST];
    let mut p = 0;
    let mut remainder = length % 32;
    if length > 15 {
        while p + 32 <= (length / 32) * 32 {
            let w: [u64; 4] = words(&message[p..p + 32]);
            h[2] = h[2].wrapping_add(w[0]);
            h[3] = h[3].wrapping_add(w[1]);
            spooky_short_mix(&mut h);
            h[0] = h[0].wrapping_add(w[2]);
            h[1] = h[1].wrapping_add(w[3]);
            p += 32;
        }
        if remainder >= 16 {
            let w: [u64; 2] = words(&message[p..p + 16]);
            h[2] = h[2].wrapping_add(w[0]);
            h[3] = h[3].wrapping_add(w[1]);
            spooky_short_mix(&mut h);
            p += 16;
            remainder -= 16;
        }
    }
    h[3] = h[3].wrapping_add((length as u64) << 56);
    let tail = &message[p..p + remainder];
    let le = |b: &[u8]| b.iter().rev().fold(0u64, |w, &x| (w << 8) | u64::from(x));
    match remainder {
        0 => {
            h[2] = h[2].wrapping_add(SC_CONST);
            h[3] = h[3].wrapping_add(SC_CONST);
        }
        1..=7 => h[2] = h[2].wrapping_add(le(tail)),
        _ => {
            h[2] = h[2].wrapping_add(le(&tail[..8]));
            h[3] = h[3].wrapping_add(le(&tail[8..]));
        }
    }
    spooky_short_end(&mut h);
    (h[0], h[1])
}

impl Spooky {
    fn new() -> Self {
        let mut state = [0u64; 12];
        state[0] = 0;
        state[1] = 0;
        Self { data: [0; 192], state, length: 0, remainder: 0 }
    }

    fn update(&mut self, message: &[u8]) {
        let new_length = message.len() + self.remainder;
        if new_length < SC_BUF {
            self.data[self.remainder..new_length].copy_from_slice(message);
            self.length += message.len();
            self.remainder = new_length;
            return;
        }
        let mut h = if self.length < SC_BUF {
            let (a, b) = (self.state[0], self.state[1]);
            [a, b, SC_CONST, a, b, SC_CONST, a, b, SC_CONST, a, b, SC_CONST]
        } else {
            self.state
        };
        self.length += message.len();
        let mut msg = message;
        if self.remainder > 0 {
            let prefix = SC_BUF - self.remainder;
            self.data[self.remainder..].copy_from_slice(&msg[..prefix]);
            spooky_mix(&words(&self.data[..SC_BLOCK]), &mut h);
            spooky_mix(&words(&self.data[SC_BLOCK..]), &mut h);
            msg = &msg[prefix..];
        }
        let whole = (msg.len() / SC_BLOCK) * SC_BLOCK;
        for block in msg[..whole].chunks_exact(SC_BLOCK) {
            spooky_mix(&words(block), &mut h);
        }
        let rest = &msg[whole..];
        self.remainder = rest.len();
        self.data[..rest.len()].copy_from_slice(rest);
        self.state = h;
    }

    fn final_(&mut self) -> (u64, u64) {
        if self.length < SC_BUF {
            return spooky_short(&self.data[..self.length], (self.state[0], self.state[1]));
        }
        let mut h = self.state;
        let mut offset = 0;
        let mut remainder = self.remainder;
        if remainder >= SC_BLOCK {
            spooky_mix(&words(&self.data[..SC_BLOCK]), &mut h);
            offset = SC_BLOCK;
            remainder -= SC_BLOCK;
        }
        let block = &mut self.data[offset..offset + SC_BLOCK];
        block[remainder..].fill(0);
        block[SC_BLOCK - 1] = remainder as u8;
        spooky_end(&words(block), &mut h);
        (h[0], h[1])
    }
}

fn spooky128(message: &[u8]) -> (u64, u64) {
    let mut s = Spooky::new();
    s.update(message);
    s.final_()
}

/// An object's two digests as AbcCoreOgawa makes them: its children's (SpookyHash of their
/// digests in order, zero without children) and its own (the same stream continued with its
/// properties' digest, metadata and name).
fn object_digests(child_hashes: &[u8], props_hash: (u64, u64), meta: &str, name: &str) -> ((u64, u64), (u64, u64)) {
    let mut h = Spooky::new();
    let children_hash = if child_hashes.is_empty() {
        (0, 0)
    } else {
        h.update(child_hashes);
        h.final_()
    };
    h.update(&hash_bytes(props_hash));
    h.update(meta.as_bytes());
    h.update(name.as_bytes());
    (children_hash, h.final_())
}

fn hash_bytes(h: (u64, u64)) -> [u8; 16] {
    let mut out = [0u8; 16];
    out[..8].copy_from_slice(&h.0.to_le_bytes());
    out[8..].copy_from_slice(&h.1.to_le_bytes());
    out
}

// ---------------------------------------------------------------------------------------------
// Writing.
// ---------------------------------------------------------------------------------------------

/// A property to write: one sample (the archive is static).
enum Prop {
    Compound { name: String, meta: String, children: Vec<Prop> },
    Scalar { name: String, meta: String, pod: Pod, extent: u8, bytes: Vec<u8> },
    Array { name: String, meta: String, pod: Pod, extent: u8, bytes: Vec<u8>, points: u64 },
}

struct Obj {
    name: String,
    meta: String,
    props: Vec<Prop>,
    children: Vec<Obj>,
}

/// The bytes of the archive as they are appended, plus what is shared across it.
struct Writer {
    buf: Vec<u8>,
    /// Stored samples by key and size: identical samples are written once.
    samples: HashMap<([u8; 16], usize), u64>,
    /// Indexed metadata: strings under 256 bytes, up to 254 of them.
    meta_index: Vec<String>,
    max_samples: u32,
}

impl Writer {
    fn new() -> Self {
        let mut buf = Vec::new();
        buf.extend_from_slice(b"Ogawa");
        buf.push(0xff); // frozen: the archive is complete when written
        buf.extend_from_slice(&[0, 1]); // format version
        buf.extend_from_slice(&0u64.to_le_bytes()); // root group offset, set last
        Self { buf, samples: HashMap::new(), meta_index: Vec::new(), max_samples: 0 }
    }

    /// Appends a data block of the concatenated parts; returns its reference.
    fn data(&mut self, parts: &[&[u8]]) -> u64 {
        let total: usize = parts.iter().map(|p| p.len()).sum();
        if total == 0 {
            return EMPTY_DATA;
        }
        let pos = self.buf.len() as u64;
        self.buf.extend_from_slice(&(total as u64).to_le_bytes());
        for p in parts {
            self.buf.extend_from_slice(p);
        }
        pos | DATA_BIT
    }

    fn group(&mut self, children: &[u64]) -> u64 {
        if children.is_empty() {
            return EMPTY_GROUP;
        }
        let pos = self.buf.len() as u64;
        self.buf.extend_from_slice(&(children.len() as u64).to_le_bytes());
        for c in children {
            self.buf.extend_from_slice(&c.to_le_bytes());
        }
        pos
    }

    /// A sample: its key, then the bytes; an empty sample is the empty data block.
    fn sample(&mut self, bytes: &[u8]) -> ([u8; 16], u64) {
        let key = murmur3_x64_128(bytes);
        if bytes.is_empty() {
            return (key, EMPTY_DATA);
        }
        if let Some(&r) = self.samples.get(&(key, bytes.len())) {
            return (key, r);
        }
        let r = self.data(&[&key, bytes]);
        self.samples.insert((key, bytes.len()), r);
        (key, r)
    }

    /// 0 for no metadata, 1 + index for an indexed string, 255 for one stored inline.
    fn meta_index(&mut self, meta: &str) -> u32 {
        if meta.is_empty() {
            return 0;
        }
        if meta.len() < 256 {
            if let Some(i) = self.meta_index.iter().position(|m| m == meta) {
                return i as u32 + 1;
            }
            if self.meta_index.len() < 254 {
                self.meta_index.push(meta.to_string());
                return self.meta_index.len() as u32;
            }
        }
        255
    }

    /// Writes a compound's children and header block; returns its group and the hashes of
    /// its children, in order (Alembic's `m_hashes`).
    fn compound(&mut self, children: &[Prop]) -> (u64, Vec<u8>) {
        let mut refs = Vec::with_capacity(children.len() + 1);
        let mut hashes = Vec::with_capacity(16 * children.len());
        let mut headers = Vec::new();
        for p in children {
            let (r, h) = self.property(p, &mut headers);
            refs.push(r);
            hashes.extend_from_slice(&hash_bytes(h));
        }
        if !headers.is_empty() {
            refs.push(self.data(&[&headers]));
        }
        (self.group(&refs), hashes)
    }

    /// Writes one property's group, appends its header to `headers`, returns its group and hash.
    fn property(&mut self, p: &Prop, headers: &mut Vec<u8>) -> (u64, (u64, u64)) {
        match p {
            Prop::Compound { name, meta, children } => {
                let (group, child_hashes) = self.compound(children);
                let mut h = Spooky::new();
                h.update(&child_hashes);
                h.update(name.as_bytes());
                h.update(meta.as_bytes());
                let info = (0x0ff0_0000 & (self.meta_index(meta) << 20)) | (size_hint(name, meta, 1) << 2);
                push_header(headers, info, None, name, meta, self.meta_index(meta));
                (group, h.final_())
            }
            Prop::Scalar { name, meta, pod, extent, bytes } => {
                let (key, r) = self.sample(bytes);
                let group = self.group(&[r]);
                self.max_samples = self.max_samples.max(1);
                let mut h = Spooky::new();
                h.update(&header_hash_bytes(name, meta, *pod, *extent, true));
                h.update(&key);
                let md = self.meta_index(meta);
                let info = data_info(md, name, meta, 1, *pod, *extent, true, true);
                push_header(headers, info, Some(1), name, meta, md);
                (group, h.final_())
            }
            Prop::Array { name, meta, pod, extent, bytes, points } => {
                let (key, r) = self.sample(bytes);
                // Dimensions are stored only beyond rank 1, and always for strings.
                let dims = if *pod == Pod::String { self.data(&[&points.to_le_bytes()]) } else { EMPTY_DATA };
                let group = self.group(&[r, dims]);
                self.max_samples = self.max_samples.max(1);
                let dims_hash = {
                    let mut d = Vec::with_capacity(24);
                    d.extend_from_slice(&points.to_le_bytes());
                    d.extend_from_slice(&key);
                    spooky128(&d)
                };
                let mut h = Spooky::new();
                h.update(&header_hash_bytes(name, meta, *pod, *extent, false));
                h.update(&hash_bytes(dims_hash));
                let md = self.meta_index(meta);
                // Alembic compares a sample's point count with its value count: equal only for
                // extent 1 (or no points), which is what it records as homogeneous.
                let homogeneous = *extent == 1 || *points == 0;
                let info = data_info(md, name, meta, 2, *pod, *extent, *points == 1, homogeneous);
                push_header(headers, info, Some(1), name, meta, md);
                (group, h.final_())
            }
        }
    }

    /// Writes an object (properties, children, header block); returns its group and hash.
    fn object(&mut self, o: &Obj) -> (u64, (u64, u64)) {
        let (props_group, prop_hashes) = self.compound(&o.props);
        let props_hash = spooky128(&prop_hashes);
        let mut refs = vec![props_group];
        let mut child_hashes = Vec::new();
        let mut headers = Vec::new();
        for c in &o.children {
            let (r, h) = self.object(c);
            refs.push(r);
            child_hashes.extend_from_slice(&hash_bytes(h));
            headers.extend_from_slice(&(c.name.len() as u32).to_le_bytes());
            headers.extend_from_slice(c.name.as_bytes());
            let md = self.meta_index(&c.meta);
            headers.push(md as u8);
            if md == 255 {
                headers.extend_from_slice(&(c.meta.len() as u32).to_le_bytes());
                headers.extend_from_slice(c.meta.as_bytes());
            }
        }
        let (children_hash, object_hash) = object_digests(&child_hashes, props_hash, &o.meta, &o.name);
        headers.extend_from_slice(&hash_bytes(props_hash));
        headers.extend_from_slice(&hash_bytes(children_hash));
        refs.push(self.data(&[&headers]));
        (self.group(&refs), object_hash)
    }

    fn finish(mut self, top: &Obj, archive_meta: &str) -> Vec<u8> {
        let version = self.data(&[&0i32.to_le_bytes()]);
        let library = self.data(&[&LIBRARY_VERSION.to_le_bytes()]);
        let (top_group, _) = self.object(top);
        let meta = self.data(&[archive_meta.as_bytes()]);
        let mut ts = Vec::new();
        ts.extend_from_slice(&self.max_samples.to_le_bytes());
        ts.extend_from_slice(&1.0f64.to_le_bytes()); // time per cycle
        ts.extend_from_slice(&1u32.to_le_bytes()); // one stored time
        ts.extend_from_slice(&0.0f64.to_le_bytes());
        let times = self.data(&[&ts]);
        let mut md = Vec::new();
        for m in &self.meta_index {
            md.push(m.len() as u8);
            md.extend_from_slice(m.as_bytes());
        }
        let indexed = self.data(&[&md]);
        let root = self.group(&[version, library, top_group, meta, times, indexed]);
        self.buf[8..16].copy_from_slice(&root.to_le_bytes());
        self.buf
    }
}

/// 0, 1 or 2: whether the header's counts take 1, 2 or 4 bytes.
fn size_hint(name: &str, meta: &str, samples: u32) -> u32 {
    let max = (meta.len() as u64).max(name.len() as u64).max(u64::from(samples));
    match max {
        0..=255 => 0,
        256..=65535 => 1,
        _ => 2,
    }
}

/// The packed info word of a scalar (`kind` 1) or array (`kind` 2) property of one constant
/// sample under time sampling 0.
#[allow(clippy::too_many_arguments)]
fn data_info(
    md: u32,
    name: &str,
    meta: &str,
    kind: u32,
    pod: Pod,
    extent: u8,
    scalar_like: bool,
    homogeneous: bool,
) -> u32 {
    let mut info = kind | u32::from(scalar_like);
    info |= size_hint(name, meta, 1) << 2;
    info |= (u32::from(pod.code()) << 4) & 0xf0;
    info |= 0x800; // first and last changed index 0: one constant sample
    if homogeneous {
        info |= 0x400;
    }
    info |= (u32::from(extent) << 12) & 0xff000;
    info | ((md << 20) & 0x0ff0_0000)
}

fn push_hinted(out: &mut Vec<u8>, v: u32, hint: u32) {
    match hint {
        0 => out.push(v as u8),
        1 => out.extend_from_slice(&(v as u16).to_le_bytes()),
        _ => out.extend_from_slice(&v.to_le_bytes()),
    }
}

fn push_header(out: &mut Vec<u8>, info: u32, samples: Option<u32>, name: &str, meta: &str, md: u32) {
    let hint = (info >> 2) & 3;
    out.extend_from_slice(&info.to_le_bytes());
    if let Some(n) = samples {
        push_hinted(out, n, hint);
    }
    push_hinted(out, name.len() as u32, hint);
    out.extend_from_slice(name.as_bytes());
    if md == 255 {
        push_hinted(out, meta.len() as u32, hint);
        out.extend_from_slice(meta.as_bytes());
    }
}

/// What Alembic hashes of a scalar or array property's header: name, metadata, type and the
/// default time sampling (1 s per cycle, one time at 0).
fn header_hash_bytes(name: &str, meta: &str, pod: Pod, extent: u8, scalar: bool) -> Vec<u8> {
    let mut d = Vec::with_capacity(name.len() + meta.len() + 24);
    d.extend_from_slice(name.as_bytes());
    d.extend_from_slice(meta.as_bytes());
    d.push(pod.code());
    d.push(extent);
    if scalar {
        d.push(0);
    }
    d.extend_from_slice(&1.0f64.to_le_bytes());
    d.extend_from_slice(&1u32.to_le_bytes());
    d.extend_from_slice(&0.0f64.to_le_bytes());
    d
}

fn le_bytes<T: Copy, const N: usize>(values: &[T], to: impl Fn(T) -> [u8; N]) -> Vec<u8> {
    values.iter().flat_map(|v| to(*v)).collect()
}

fn array(name: &str, meta: &str, pod: Pod, extent: u8, bytes: Vec<u8>) -> Prop {
    let points = (bytes.len() / (pod.size() * usize::from(extent))) as u64;
    Prop::Array { name: name.into(), meta: meta.into(), pod, extent, bytes, points }
}

/// Metadata of a non-indexed geometry parameter (Alembic's `OTypedGeomParam`), keys sorted.
fn geom_param_meta(scope: &str, pod_name: &str) -> String {
    format!("arrayExtent=1;geoScope={scope};isGeomParam=true;podExtent=1;podName={pod_name}")
}

/// Encodes a hairstyle as an Alembic groom (see the module doc). Fails on non-finite
/// coordinates and on counts past Alembic's int32 fields.
pub fn write(hair: &Hairstyle) -> Result<Vec<u8>, String> {
    let kept: Vec<usize> = (0..hair.num_strands()).filter(|&i| hair.strand(i).len() >= 2).collect();
    let n_points: usize = kept.iter().map(|&i| hair.strand(i).len()).sum();
    if hair.num_strands() > i32::MAX as usize || kept.iter().any(|&i| hair.strand(i).len() > i32::MAX as usize) {
        return Err(format!("store {} strands: Alembic counts curves and points in int32", hair.num_strands()));
    }
    let mut positions = Vec::with_capacity(12 * n_points);
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for &i in &kept {
        for (k, p) in hair.strand(i).iter().enumerate() {
            let cm = *p * CM_PER_M;
            if !cm.is_finite() {
                return Err(format!(
                    "store strand {i}: point {k} is {p}, which is not finite in centimetres (f32), as Alembic stores it"
                ));
            }
            lo = lo.min(cm);
            hi = hi.max(cm);
            positions.extend(cm.to_array().iter().flat_map(|c| c.to_le_bytes()));
        }
    }
    if let Some((i, _)) = hair.strands().enumerate().find(|(_, s)| s.len() < 2 && s.iter().any(|p| !p.is_finite())) {
        return Err(format!("store strand {i}: it has a non-finite coordinate"));
    }
    let counts: Vec<i32> = kept.iter().map(|&i| hair.strand(i).len() as i32).collect();
    let ids: Vec<i32> = kept.iter().map(|&i| i as i32).collect();
    let groups = vec![0i32; ids.len()];
    // Alembic's bounds of no points: an empty box, min above max.
    let bounds = if kept.is_empty() {
        [f64::MAX, f64::MAX, f64::MAX, -f64::MAX, -f64::MAX, -f64::MAX]
    } else {
        [lo.x, lo.y, lo.z, hi.x, hi.y, hi.z].map(f64::from)
    };

    let geom = vec![
        Prop::Array {
            name: "P".into(),
            meta: "geoScope=vtx;interpretation=point".into(),
            pod: Pod::F32,
            extent: 3,
            bytes: positions,
            points: n_points as u64,
        },
        Prop::Scalar {
            name: ".selfBnds".into(),
            meta: "interpretation=box".into(),
            pod: Pod::F64,
            extent: 6,
            bytes: le_bytes(&bounds, f64::to_le_bytes),
        },
        array("nVertices", "", Pod::I32, 1, le_bytes(&counts, i32::to_le_bytes)),
        // Linear, non-periodic, no basis (the basis repeated, as Alembic writes it).
        Prop::Scalar {
            name: "curveBasisAndType".into(),
            meta: String::new(),
            pod: Pod::U8,
            extent: 4,
            bytes: vec![1, 0, 0, 0],
        },
        array(
            "width",
            &geom_param_meta("vtx", "float32_t"),
            Pod::F32,
            1,
            STRAND_WIDTH_CM.to_le_bytes().repeat(n_points),
        ),
        Prop::Compound {
            name: ".arbGeomParams".into(),
            meta: String::new(),
            children: vec![
                array(
                    "groom_group_id",
                    &geom_param_meta("uni", "int32_t"),
                    Pod::I32,
                    1,
                    le_bytes(&groups, i32::to_le_bytes),
                ),
                array("groom_id", &geom_param_meta("uni", "int32_t"), Pod::I32, 1, le_bytes(&ids, i32::to_le_bytes)),
            ],
        },
    ];
    let tool = format!("hairtool {}", env!("CARGO_PKG_VERSION"));
    let mut tool_bytes = tool.into_bytes();
    tool_bytes.push(0);
    let xform = vec![Prop::Compound {
        name: ".xform".into(),
        meta: "schema=AbcGeom_Xform_v3".into(),
        children: vec![
            Prop::Scalar { name: ".inherits".into(), meta: String::new(), pod: Pod::Bool, extent: 1, bytes: vec![1] },
            Prop::Compound {
                name: ".userProperties".into(),
                meta: String::new(),
                children: vec![
                    Prop::Scalar {
                        name: "groom_version_major".into(),
                        meta: String::new(),
                        pod: Pod::I16,
                        extent: 1,
                        bytes: GROOM_VERSION.0.to_le_bytes().to_vec(),
                    },
                    Prop::Scalar {
                        name: "groom_version_minor".into(),
                        meta: String::new(),
                        pod: Pod::I16,
                        extent: 1,
                        bytes: GROOM_VERSION.1.to_le_bytes().to_vec(),
                    },
                    Prop::Scalar {
                        name: "groom_tool".into(),
                        meta: String::new(),
                        pod: Pod::String,
                        extent: 1,
                        bytes: tool_bytes,
                    },
                ],
            },
        ],
    }];
    let shape = Obj {
        name: "hairShape".into(),
        meta: "schema=AbcGeom_Curve_v2;schemaBaseType=AbcGeom_GeomBase_v1;schemaObjTitle=AbcGeom_Curve_v2:.geom".into(),
        props: vec![Prop::Compound {
            name: ".geom".into(),
            meta: "schema=AbcGeom_Curve_v2;schemaBaseType=AbcGeom_GeomBase_v1".into(),
            children: geom,
        }],
        children: vec![],
    };
    let hair_xform = Obj {
        name: "hair".into(),
        meta: "schema=AbcGeom_Xform_v3;schemaObjTitle=AbcGeom_Xform_v3:.xform".into(),
        props: xform,
        children: vec![shape],
    };
    let top = Obj { name: "ABC".into(), meta: String::new(), props: vec![], children: vec![hair_xform] };
    let archive_meta = format!(
        "_ai_Application=hairtool {};_ai_Description={} strands, {} of them with at least 2 points; centimetres, y up",
        env!("CARGO_PKG_VERSION"),
        hair.num_strands(),
        kept.len()
    );
    Ok(Writer::new().finish(&top, &archive_meta))
}

// ---------------------------------------------------------------------------------------------
// Reading (tests and checks).
// ---------------------------------------------------------------------------------------------

/// One stored sample of a scalar or array property.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// The 16-byte key stored before the bytes (zero for an empty sample).
    pub key: [u8; 16],
    pub bytes: Vec<u8>,
    /// Number of values (array: points; scalar: 1).
    pub points: u64,
}

/// A property as read: compounds hold properties, scalars and arrays hold samples.
#[derive(Debug, Clone, PartialEq)]
pub struct Property {
    pub name: String,
    pub metadata: String,
    pub kind: PropertyKind,
}

#[derive(Debug, Clone, PartialEq)]
pub enum PropertyKind {
    Compound(Vec<Property>),
    Scalar { pod: Pod, extent: u8, samples: Vec<Sample> },
    Array { pod: Pod, extent: u8, samples: Vec<Sample> },
}

/// An object as read, with the hashes its parent stored for it.
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    pub name: String,
    pub metadata: String,
    pub properties: Vec<Property>,
    pub children: Vec<Object>,
    /// The properties' and children's SpookyHash digests stored after the child headers.
    pub stored_hashes: [u8; 32],
}

/// An Alembic archive as read by [`read_archive`].
#[derive(Debug, Clone, PartialEq)]
pub struct Archive {
    pub library_version: i32,
    pub metadata: String,
    pub top: Object,
}

/// The curves of one `ICurves` object, in file units and axes (transforms not applied).
#[derive(Debug, Clone, PartialEq)]
pub struct Curves {
    /// Full path, e.g. `/hair/hairShape`.
    pub path: String,
    pub num_vertices: Vec<i32>,
    pub positions: Vec<Vec3>,
    /// `width` values (one per point, or one when constant), empty when absent.
    pub widths: Vec<f32>,
    /// Type, wrap, basis, basis step.
    pub basis_and_type: [u8; 4],
}

impl Property {
    /// The child property of a compound by name.
    pub fn child(&self, name: &str) -> Option<&Property> {
        match &self.kind {
            PropertyKind::Compound(c) => c.iter().find(|p| p.name == name),
            _ => None,
        }
    }

    /// The first sample of a scalar or array property.
    pub fn first_sample(&self) -> Option<&Sample> {
        match &self.kind {
            PropertyKind::Scalar { samples, .. } | PropertyKind::Array { samples, .. } => samples.first(),
            PropertyKind::Compound(_) => None,
        }
    }
}

impl Object {
    /// A top-level property by name.
    pub fn property(&self, name: &str) -> Option<&Property> {
        self.properties.iter().find(|p| p.name == name)
    }

    /// Whether the object header says it is of this schema (e.g. `AbcGeom_Curve_v2`).
    pub fn has_schema(&self, schema: &str) -> bool {
        self.metadata.split(';').any(|kv| kv == format!("schema={schema}"))
    }
}

impl Archive {
    /// Every `ICurves` object of the archive, depth first.
    pub fn curves(&self) -> Result<Vec<Curves>, ParseError> {
        fn visit(o: &Object, path: &str, out: &mut Vec<Curves>) -> Result<(), ParseError> {
            for c in &o.children {
                let p = format!("{}/{}", path.trim_end_matches('/'), c.name);
                if c.has_schema("AbcGeom_Curve_v2") {
                    out.push(read_curves(c, &p)?);
                }
                visit(c, &p, out)?;
            }
            Ok(())
        }
        let mut out = Vec::new();
        visit(&self.top, "/", &mut out)?;
        Ok(out)
    }

    /// The object at a path such as `/hair/hairShape`.
    pub fn object(&self, path: &str) -> Option<&Object> {
        path.split('/')
            .filter(|s| !s.is_empty())
            .try_fold(&self.top, |o, name| o.children.iter().find(|c| c.name == name))
    }
}

fn bad(what: &str, expected: impl Into<String>) -> ParseError {
    ParseError::new(0, what, expected)
}

fn read_curves(o: &Object, path: &str) -> Result<Curves, ParseError> {
    let geom = o.property(".geom").ok_or_else(|| bad("ICurves", format!("a .geom compound in {path}")))?;
    let sample = |name: &str| geom.child(name).and_then(Property::first_sample);
    let p = sample("P").ok_or_else(|| bad("ICurves P", format!("positions in {path}")))?;
    let positions: Vec<Vec3> =
        p.bytes.chunks_exact(12).map(|c| Vec3::from_array(f32_values(c).try_into().unwrap_or([0.0; 3]))).collect();
    let nv = sample("nVertices").ok_or_else(|| bad("ICurves nVertices", format!("vertex counts in {path}")))?;
    let num_vertices: Vec<i32> =
        nv.bytes.chunks_exact(4).map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    let total: i64 = num_vertices.iter().map(|&n| i64::from(n)).sum();
    if total != positions.len() as i64 {
        return Err(bad(
            "ICurves nVertices",
            format!("counts summing to the {} positions in {path}, found {total}", positions.len()),
        ));
    }
    let widths = sample("width").map(|s| f32_values(&s.bytes)).unwrap_or_default();
    let basis_and_type = sample("curveBasisAndType").map(|s| s.bytes.as_slice()).unwrap_or(&[]);
    let basis_and_type = basis_and_type.try_into().unwrap_or([0; 4]);
    Ok(Curves { path: path.to_string(), num_vertices, positions, widths, basis_and_type })
}

fn f32_values(bytes: &[u8]) -> Vec<f32> {
    bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
}

/// Bounds-checked access to the Ogawa tree of a file.
struct Tree<'a> {
    bytes: &'a [u8],
    indexed_meta: Vec<String>,
}

/// Deeper nesting than this is treated as a malformed (possibly cyclic) file.
const MAX_DEPTH: usize = 64;

impl<'a> Tree<'a> {
    fn u64_at(&self, pos: u64, what: &str) -> Result<u64, ParseError> {
        let p = usize::try_from(pos).unwrap_or(usize::MAX);
        match self.bytes.get(p..p.saturating_add(8)) {
            Some(b) => Ok(u64::from_le_bytes(b.try_into().unwrap_or([0; 8]))),
            None => Err(ParseError::new(pos, what, format!("8 bytes, file ends at byte {}", self.bytes.len()))),
        }
    }

    fn group(&self, reference: u64, what: &str) -> Result<Vec<u64>, ParseError> {
        if reference & DATA_BIT != 0 {
            return Err(ParseError::new(reference & !DATA_BIT, what, "a group, found a data block"));
        }
        if reference == EMPTY_GROUP {
            return Ok(Vec::new());
        }
        let n = self.u64_at(reference, what)?;
        let end = n.checked_mul(8).and_then(|b| b.checked_add(reference + 8));
        if end.is_none_or(|e| e > self.bytes.len() as u64) {
            return Err(ParseError::new(reference, what, format!("{n} child offsets within the file")));
        }
        (0..n).map(|i| self.u64_at(reference + 8 + 8 * i, what)).collect()
    }

    fn data(&self, reference: u64, what: &str) -> Result<&'a [u8], ParseError> {
        if reference & DATA_BIT == 0 {
            return Err(ParseError::new(reference, what, "a data block, found a group"));
        }
        let pos = reference & !DATA_BIT;
        if pos == 0 {
            return Ok(&[]);
        }
        let n = self.u64_at(pos, what)?;
        let start = pos + 8;
        match start.checked_add(n).filter(|&e| e <= self.bytes.len() as u64) {
            Some(end) => Ok(&self.bytes[start as usize..end as usize]),
            None => Err(ParseError::new(pos, what, format!("{n} bytes, file ends at byte {}", self.bytes.len()))),
        }
    }

    fn meta(&self, index: u32, what: &str) -> Result<String, ParseError> {
        if index == 0 {
            return Ok(String::new());
        }
        self.indexed_meta
            .get(index as usize - 1)
            .cloned()
            .ok_or_else(|| bad(what, format!("a metadata index below {}, found {index}", self.indexed_meta.len() + 1)))
    }

    fn object(&self, reference: u64, name: String, metadata: String, depth: usize) -> Result<Object, ParseError> {
        if depth > MAX_DEPTH {
            return Err(ParseError::new(reference, "object nesting", format!("at most {MAX_DEPTH} levels")));
        }
        let children = self.group(reference, "object group")?;
        let mut object =
            Object { name, metadata, properties: Vec::new(), children: Vec::new(), stored_hashes: [0; 32] };
        if let Some(&first) = children.first() {
            if first & DATA_BIT == 0 {
                object.properties = self.compound(first, depth + 1)?;
            }
        }
        let Some(&last) = children.last().filter(|&&r| r & DATA_BIT != 0) else {
            return Ok(object);
        };
        let headers = self.data(last, "object headers")?;
        if headers.len() < 32 {
            return Ok(object);
        }
        let (body, hashes) = headers.split_at(headers.len() - 32);
        object.stored_hashes.copy_from_slice(hashes);
        let mut r = Cursor { bytes: body, pos: 0, what: "object header" };
        let mut k = 1;
        while r.pos < body.len() {
            let len = r.hinted(2)? as usize;
            let name = r.string(len)?;
            let md = u32::from(r.byte()?);
            let meta = if md == 255 {
                let len = r.hinted(2)? as usize;
                r.string(len)?
            } else {
                self.meta(md, "object metadata")?
            };
            let child = *children.get(k).ok_or_else(|| bad("object children", format!("a group for child {name}")))?;
            object.children.push(self.object(child, name, meta, depth + 1)?);
            k += 1;
        }
        Ok(object)
    }

    fn compound(&self, reference: u64, depth: usize) -> Result<Vec<Property>, ParseError> {
        if depth > MAX_DEPTH {
            return Err(ParseError::new(reference, "property nesting", format!("at most {MAX_DEPTH} levels")));
        }
        let children = self.group(reference, "compound property")?;
        let Some(&last) = children.last().filter(|&&r| r & DATA_BIT != 0) else {
            return Ok(Vec::new());
        };
        let headers = self.data(last, "property headers")?;
        let mut r = Cursor { bytes: headers, pos: 0, what: "property header" };
        let mut out = Vec::new();
        while r.pos < headers.len() {
            let info = r.hinted(2)?;
            let kind = info & 3;
            let hint = (info >> 2) & 3;
            let mut scalar_meta = None;
            if kind != 0 {
                let pod = Pod::from_code((info >> 4) & 0xf).ok_or_else(|| bad("property type", "a known POD"))?;
                let extent = ((info >> 12) & 0xff) as u8;
                let num_samples = r.hinted(hint)?;
                if info & 0x200 != 0 {
                    r.hinted(hint)?;
                    r.hinted(hint)?;
                }
                if info & 0x100 != 0 {
                    r.hinted(hint)?;
                }
                scalar_meta = Some((pod, extent, num_samples));
            }
            let len = r.hinted(hint)? as usize;
            let name = r.string(len)?;
            let md = (info >> 20) & 0xff;
            let metadata = if md == 255 {
                let len = r.hinted(hint)? as usize;
                r.string(len)?
            } else {
                self.meta(md, "property metadata")?
            };
            let group = *children
                .get(out.len())
                .ok_or_else(|| bad("compound children", format!("a group for property {name}")))?;
            let kind = match scalar_meta {
                None => PropertyKind::Compound(self.compound(group, depth + 1)?),
                Some((pod, extent, _)) => {
                    let refs = self.group(group, "property samples")?;
                    let step = if kind == 1 { 1 } else { 2 };
                    let mut samples = Vec::new();
                    for pair in refs.chunks(step) {
                        let d = self.data(pair[0], "sample")?;
                        let (key, bytes) = if d.is_empty() {
                            ([0; 16], Vec::new())
                        } else if d.len() < 16 {
                            return Err(bad("sample", "a 16-byte key before the bytes"));
                        } else {
                            (d[..16].try_into().unwrap_or([0; 16]), d[16..].to_vec())
                        };
                        let dims = match pair.get(1) {
                            Some(&r) => self.data(r, "sample dimensions")?,
                            None => &[],
                        };
                        let points = if dims.len() >= 8 {
                            dims.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().unwrap_or([0; 8]))).product()
                        } else if pod == Pod::String {
                            bytes.iter().filter(|&&b| b == 0).count() as u64 / u64::from(extent.max(1))
                        } else {
                            (bytes.len() / (pod.size() * usize::from(extent.max(1)))) as u64
                        };
                        samples.push(Sample { key, bytes, points });
                    }
                    if kind == 1 {
                        PropertyKind::Scalar { pod, extent, samples }
                    } else {
                        PropertyKind::Array { pod, extent, samples }
                    }
                }
            };
            out.push(Property { name, metadata, kind });
        }
        Ok(out)
    }
}

struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
    what: &'static str,
}

impl Cursor<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], ParseError> {
        let s = self.bytes.get(self.pos..self.pos.saturating_add(n)).ok_or_else(|| {
            bad(self.what, format!("{n} more bytes at offset {} of a {}-byte block", self.pos, self.bytes.len()))
        })?;
        self.pos += n;
        Ok(s)
    }

    fn byte(&mut self) -> Result<u8, ParseError> {
        Ok(self.take(1)?[0])
    }

    fn hinted(&mut self, hint: u32) -> Result<u32, ParseError> {
        Ok(match hint {
            0 => u32::from(self.byte()?),
            1 => {
                let b = self.take(2)?;
                u32::from(u16::from_le_bytes([b[0], b[1]]))
            }
            _ => {
                let b = self.take(4)?;
                u32::from_le_bytes([b[0], b[1], b[2], b[3]])
            }
        })
    }

    fn string(&mut self, n: usize) -> Result<String, ParseError> {
        Ok(String::from_utf8_lossy(self.take(n)?).into_owned())
    }
}

/// Parses an Ogawa Alembic archive: objects, properties and their samples.
pub fn read_archive(bytes: &[u8]) -> Result<Archive, ParseError> {
    if bytes.len() < 16 || &bytes[..5] != b"Ogawa" {
        return Err(ParseError::new(0, "Ogawa header", "the magic \"Ogawa\" and 16 header bytes"));
    }
    if bytes[5] != 0xff {
        return Err(ParseError::new(5, "frozen flag", "0xff (a finished archive)"));
    }
    let mut tree = Tree { bytes, indexed_meta: Vec::new() };
    let root = tree.u64_at(8, "root group offset")?;
    let archive = tree.group(root, "archive group")?;
    if archive.len() < 6 {
        return Err(ParseError::new(
            root,
            "archive group",
            "6 children (versions, top object, metadata, times, index)",
        ));
    }
    let version = tree.data(archive[0], "file version")?;
    if version != [0, 0, 0, 0] {
        return Err(bad("Alembic file version", format!("0, found {version:?}")));
    }
    let library = tree.data(archive[1], "library version")?;
    let library_version = i32::from_le_bytes(library.try_into().map_err(|_| bad("library version", "4 bytes"))?);
    let meta = tree.data(archive[5], "indexed metadata")?;
    let mut r = Cursor { bytes: meta, pos: 0, what: "indexed metadata" };
    while r.pos < meta.len() {
        let n = usize::from(r.byte()?);
        let s = r.string(n)?;
        tree.indexed_meta.push(s);
    }
    let metadata = String::from_utf8_lossy(tree.data(archive[3], "archive metadata")?).into_owned();
    let top = tree.object(archive[2], "ABC".into(), metadata.clone(), 0)?;
    Ok(Archive { library_version, metadata, top })
}

/// The object and property hashes Alembic's writer would store for `archive`, recomputed from
/// what was read, for each object depth first: `(path, stored, recomputed)`. Equal pairs mean
/// the file's digests are the ones Alembic computes.
pub fn recompute_hashes(archive: &Archive) -> Vec<(String, [u8; 32], [u8; 32])> {
    fn prop_hash(p: &Property) -> (u64, u64) {
        let mut h = Spooky::new();
        match &p.kind {
            PropertyKind::Compound(children) => {
                for c in children {
                    h.update(&hash_bytes(prop_hash(c)));
                }
                h.update(p.name.as_bytes());
                h.update(p.metadata.as_bytes());
            }
            PropertyKind::Scalar { pod, extent, samples } => {
                h.update(&header_hash_bytes(&p.name, &p.metadata, *pod, *extent, true));
                if let Some(s) = samples.first() {
                    h.update(&s.key);
                }
            }
            PropertyKind::Array { pod, extent, samples } => {
                h.update(&header_hash_bytes(&p.name, &p.metadata, *pod, *extent, false));
                if let Some(s) = samples.first() {
                    let mut d = s.points.to_le_bytes().to_vec();
                    d.extend_from_slice(&s.key);
                    h.update(&hash_bytes(spooky128(&d)));
                }
            }
        }
        h.final_()
    }
    fn object_hashes(o: &Object, path: &str, out: &mut Vec<(String, [u8; 32], [u8; 32])>) -> (u64, u64) {
        let props: Vec<u8> = o.properties.iter().flat_map(|p| hash_bytes(prop_hash(p))).collect();
        let props_hash = spooky128(&props);
        let mut children = Vec::new();
        for c in &o.children {
            let p = format!("{}/{}", path.trim_end_matches('/'), c.name);
            children.extend_from_slice(&hash_bytes(object_hashes(c, &p, out)));
        }
        let (children_hash, object_hash) = object_digests(&children, props_hash, &o.metadata, &o.name);
        let mut computed = [0u8; 32];
        computed[..16].copy_from_slice(&hash_bytes(props_hash));
        computed[16..].copy_from_slice(&hash_bytes(children_hash));
        out.push((path.to_string(), o.stored_hashes, computed));
        object_hash
    }
    let mut out = Vec::new();
    object_hashes(&archive.top, "/", &mut out);
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    #[test]
    fn murmur_matches_reference_vectors() {
        // MurmurHash3_x64_128("hello", seed 0) = cbd8a7b341bd9b02 5b1e906a48ae1d19 (h1, h2).
        let h = murmur3_x64_128(b"hello");
        assert_eq!(u64::from_le_bytes(h[..8].try_into().unwrap()), 0xcbd8_a7b3_41bd_9b02);
        assert_eq!(u64::from_le_bytes(h[8..].try_into().unwrap()), 0x5b1e_906a_48ae_1d19);
        assert_eq!(murmur3_x64_128(b""), [0; 16]);
    }

    #[test]
    fn spooky_incremental_equals_one_shot() {
        let msg: Vec<u8> = (0..1000u32).map(|i| (i * 7 + 3) as u8).collect();
        for len in [0, 1, 15, 16, 31, 32, 95, 96, 191, 192, 193, 300, 1000] {
            let one = spooky128(&msg[..len]);
            let mut s = Spooky::new();
            for chunk in msg[..len].chunks(37) {
                s.update(chunk);
            }
            assert_eq!(s.final_(), one, "length {len}");
        }
    }

    #[test]
    fn writes_skip_short_strands_and_keep_ids() {
        let hair = Hairstyle::from_strands([vec![Vec3::ZERO, Vec3::X], vec![Vec3::Y], vec![], vec![Vec3::Z; 3]]);
        let a = read_archive(&write(&hair).unwrap()).unwrap();
        let c = &a.curves().unwrap()[0];
        assert_eq!(c.path, "/hair/hairShape");
        assert_eq!(c.num_vertices, vec![2, 3]);
        assert_eq!(c.positions[1], Vec3::new(100.0, 0.0, 0.0));
        assert_eq!(c.widths, vec![STRAND_WIDTH_CM; 5]);
        assert_eq!(c.basis_and_type, [1, 0, 0, 0]);
        let geom = a.object("/hair/hairShape").unwrap().property(".geom").unwrap();
        let ids = geom.child(".arbGeomParams").unwrap().child("groom_id").unwrap().first_sample().unwrap();
        assert_eq!(ids.bytes, le_bytes(&[0i32, 3], i32::to_le_bytes));
        for (path, stored, computed) in recompute_hashes(&a) {
            assert_eq!(stored, computed, "{path}");
        }
    }

    #[test]
    fn refuses_non_finite_and_writes_an_empty_groom() {
        assert!(write(&Hairstyle::from_strands([vec![Vec3::NAN, Vec3::ONE]])).unwrap_err().contains("strand 0"));
        assert!(write(&Hairstyle::from_strands([vec![Vec3::splat(1e37), Vec3::ONE]]))
            .unwrap_err()
            .contains("centimetres"));
        let a = read_archive(&write(&Hairstyle::new()).unwrap()).unwrap();
        let c = &a.curves().unwrap()[0];
        assert!(c.num_vertices.is_empty() && c.positions.is_empty());
    }

    #[test]
    fn truncated_and_unfinished_files_are_errors() {
        let bytes = write(&Hairstyle::from_strands([vec![Vec3::ZERO, Vec3::X]])).unwrap();
        for cut in [0, 10, 16, bytes.len() / 2, bytes.len() - 1] {
            assert!(read_archive(&bytes[..cut]).is_err(), "cut at {cut}");
        }
        let mut unfinished = bytes.clone();
        unfinished[5] = 0;
        assert!(read_archive(&unfinished).is_err());
    }
}
