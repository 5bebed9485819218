//! Mesh files: OBJ, PLY and STL in; OBJ and binary PLY out.
//!
//! * **OBJ**: `v x y z` (a fourth `w` or trailing colours are ignored) and `f` with corners
//!   `v`, `v/vt`, `v//vn` or `v/vt/vn`; indices are 1-based, negative ones count back from the
//!   last `v` so far. `vt`, `vn`, `o`, `g`, `usemtl`, `mtllib`, `s`, `l`, `p` and unknown
//!   keywords are ignored (texture coordinates and normals carry no geometry here); `#` starts
//!   a comment. Line continuations (`\` at the end of a line) are not supported.
//! * **PLY** (through [`hairtool_strands::formats::ply`]): element `vertex` with `x, y, z` of
//!   any type and element `face` with a list property `vertex_indices` or `vertex_index` of
//!   any count/index types; other elements and properties are ignored. A PLY without `face`
//!   element reads as vertices without faces.
//! * **STL**, binary or ascii. A file is binary when its length is exactly `84 + 50·n` for the
//!   triangle count `n` at byte 80, unless it is entirely ascii text starting with `solid`
//!   (binary STLs may start with `solid` too). STL has no shared vertices: every triangle gets
//!   three vertices of its own, so [`crate::weld`] it before any topology test.
//!
//! Polygons are triangulated as fans around their first corner (right for convex polygons).
//! Every reader returns faces that index existing vertices: an index out of range is an error
//! naming the face, its line (OBJ) and byte offset. Readers never panic on bad input.
//!
//! Writers ([`write_obj`], [`write_ply`], [`write_mesh`]) write to a temporary file next to
//! the target and rename it ([`hairtool_strands::atomic`]). OBJ coordinates are written in
//! the shortest text that reads back as the same `f32`, so both writers round-trip exactly.

use std::path::{Path, PathBuf};

use glam::Vec3;
use hairtool_strands::bytes::{ByteReader, ParseError};
use hairtool_strands::formats::ply::{self, Encoding, PlyData, PlyElement, ScalarType};

use crate::Mesh;

/// A mesh file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MeshFormat {
    /// Wavefront OBJ.
    Obj,
    /// Stanford PLY (ascii or binary).
    Ply,
    /// STL (ascii or binary); read only.
    Stl,
}

impl MeshFormat {
    /// A human-readable name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Obj => "OBJ",
            Self::Ply => "PLY",
            Self::Stl => "STL",
        }
    }

    /// The format of a file with this extension (case-insensitive), if any.
    pub fn from_extension(path: &Path) -> Option<Self> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        Some(match ext.as_str() {
            "obj" => Self::Obj,
            "ply" => Self::Ply,
            "stl" => Self::Stl,
            _ => return None,
        })
    }
}

/// Everything that can go wrong reading or writing a mesh file. The path comes last; a cause
/// (`cause`) is printed in the message and is not also the error's `source`.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file could not be read (missing, no permission, …).
    #[error("reading mesh failed: {cause}, in {path}")]
    Read { cause: std::io::Error, path: PathBuf },
    /// The file could not be written; no partial file is left behind.
    #[error("writing mesh failed: {cause}, in {path}")]
    Write { cause: std::io::Error, path: PathBuf },
    /// The bytes do not follow the format; the message names the byte (and line for OBJ).
    #[error("{} mesh is malformed: {cause}, in {path}", format.name())]
    Malformed { format: MeshFormat, cause: ParseError, path: PathBuf },
    /// Neither the first bytes nor the extension tell the format; rename the file to
    /// `.obj`, `.ply` or `.stl`.
    #[error("unknown mesh format ({reason}); supported: .obj .ply .stl, in {path}")]
    UnknownFormat { reason: String, path: PathBuf },
    /// The format cannot be written, or cannot hold this mesh.
    #[error("{} cannot {what}, in {path}", format.name())]
    Unsupported { format: MeshFormat, what: String, path: PathBuf },
}

/// Which format `bytes` are in: a `ply` signature wins, then the extension, then an STL
/// signature (`solid` or a binary size that matches its triangle count).
pub fn detect(bytes: &[u8], path: &Path) -> Result<MeshFormat, MeshError> {
    if bytes.starts_with(b"ply\n") || bytes.starts_with(b"ply\r\n") {
        return Ok(MeshFormat::Ply);
    }
    if let Some(f) = MeshFormat::from_extension(path) {
        return Ok(f);
    }
    if stl_is_binary(bytes) || bytes.trim_ascii_start().starts_with(b"solid") {
        return Ok(MeshFormat::Stl);
    }
    Err(MeshError::UnknownFormat {
        reason: format!(
            "extension {:?} not recognised and first bytes {:02x?} match no signature",
            path.extension().map(|e| e.to_string_lossy().into_owned()).unwrap_or_default(),
            bytes.get(..8).unwrap_or(bytes)
        ),
        path: path.to_path_buf(),
    })
}

/// Reads a mesh file (OBJ, PLY or STL, see [`detect`]).
pub fn read_mesh(path: &Path) -> Result<Mesh, MeshError> {
    let bytes = std::fs::read(path).map_err(|cause| MeshError::Read { cause, path: path.to_path_buf() })?;
    read_mesh_from_bytes(&bytes, path)
}

/// Like [`read_mesh`] on bytes already in memory; `path` names the file in messages and
/// gives the extension.
pub fn read_mesh_from_bytes(bytes: &[u8], path: &Path) -> Result<Mesh, MeshError> {
    let format = detect(bytes, path)?;
    let malformed = |cause| MeshError::Malformed { format, cause, path: path.to_path_buf() };
    if bytes.is_empty() {
        return Err(malformed(ParseError::new(0, "mesh file", "some content (the file is empty)")));
    }
    match format {
        MeshFormat::Obj => parse_obj(bytes),
        MeshFormat::Ply => parse_ply(bytes),
        MeshFormat::Stl => parse_stl(bytes),
    }
    .map_err(malformed)
}

// ---------------------------------------------------------------------------------------------
// OBJ

/// A positive index that pointed past the vertices read so far, checked at the end.
struct ForwardRef {
    index: u64,
    face: usize,
    line: usize,
    offset: usize,
}

/// Parser state while reading an OBJ file.
#[derive(Default)]
struct ObjState {
    vertices: Vec<Vec3>,
    faces: Vec<[u32; 3]>,
    polygons: usize,
    forward: Vec<ForwardRef>,
    corners: Vec<u32>,
}

/// The lines of a text file: (1-based number, byte offset, line without its terminator).
fn text_lines(bytes: &[u8]) -> impl Iterator<Item = (usize, usize, &[u8])> {
    let mut offset = 0;
    bytes.split(|&b| b == b'\n').enumerate().map(move |(i, line)| {
        let start = offset;
        offset += line.len() + 1;
        (i + 1, start, line.strip_suffix(b"\r").unwrap_or(line))
    })
}

/// Whitespace-separated tokens of a line with their offsets in the line.
fn tokens(line: &[u8]) -> impl Iterator<Item = (usize, &[u8])> {
    let mut pos = 0;
    std::iter::from_fn(move || {
        let start = pos + line.get(pos..)?.iter().position(|b| !b.is_ascii_whitespace())?;
        let len = line[start..].iter().position(|b| b.is_ascii_whitespace()).unwrap_or(line.len() - start);
        pos = start + len;
        Some((start, &line[start..start + len]))
    })
}

fn text(token: &[u8]) -> &str {
    std::str::from_utf8(token).unwrap_or("\u{fffd}")
}

/// Parses an OBJ file into a triangle mesh (see the module docs for what is understood).
pub fn parse_obj(bytes: &[u8]) -> Result<Mesh, ParseError> {
    if let Some(nul) = bytes.iter().position(|&b| b == 0) {
        return Err(ParseError::new(nul as u64, "OBJ text", "a text file (found a NUL byte: binary data?)"));
    }
    let mut st = ObjState::default();
    for (line_no, offset, line) in text_lines(bytes) {
        let line = line.split(|&b| b == b'#').next().unwrap_or_default();
        let mut toks = tokens(line).map(|(at, t)| (offset + at, t));
        match toks.next() {
            Some((_, b"v")) => obj_vertex(&mut st, toks, line_no, offset)?,
            Some((_, b"f")) => obj_face(&mut st, toks, line_no, offset)?,
            _ => {}
        }
    }
    obj_check_forward(&st)?;
    if st.vertices.is_empty() {
        return Err(ParseError::new(0, "OBJ file", "at least one `v x y z` line (is this an OBJ file?)"));
    }
    Ok(Mesh::new(st.vertices, st.faces))
}

fn obj_vertex<'a>(
    st: &mut ObjState,
    mut toks: impl Iterator<Item = (usize, &'a [u8])>,
    line: usize,
    offset: usize,
) -> Result<(), ParseError> {
    let mut xyz = [0f32; 3];
    for (k, c) in xyz.iter_mut().enumerate() {
        let (at, t) = toks.next().ok_or_else(|| {
            ParseError::new(offset as u64, format!("vertex on line {line}"), "`v x y z` with three numbers")
        })?;
        *c = text(t).parse::<f32>().map_err(|_| {
            ParseError::new(
                at as u64,
                format!("coordinate {} of vertex on line {line}", ["x", "y", "z"][k]),
                format!("a number (found `{}`)", String::from_utf8_lossy(t)),
            )
        })?;
    }
    st.vertices.push(Vec3::from_array(xyz));
    Ok(())
}

fn obj_face<'a>(
    st: &mut ObjState,
    toks: impl Iterator<Item = (usize, &'a [u8])>,
    line: usize,
    offset: usize,
) -> Result<(), ParseError> {
    let face = st.polygons;
    st.polygons += 1;
    let mut corners = std::mem::take(&mut st.corners);
    corners.clear();
    for (at, t) in toks {
        corners.push(obj_corner(st, t, face, line, at)?);
    }
    if corners.len() < 3 {
        return Err(ParseError::new(
            offset as u64,
            format!("face {face} on line {line}"),
            format!("at least 3 corners (found {})", corners.len()),
        ));
    }
    for k in 1..corners.len() - 1 {
        st.faces.push([corners[0], corners[k], corners[k + 1]]);
    }
    st.corners = corners;
    Ok(())
}

/// Resolves one corner (`v`, `v/vt`, `v//vn`, `v/vt/vn`) to a 0-based vertex index.
fn obj_corner(st: &mut ObjState, token: &[u8], face: usize, line: usize, at: usize) -> Result<u32, ParseError> {
    let n = st.vertices.len();
    let head = token.split(|&b| b == b'/').next().unwrap_or_default();
    let what = || format!("vertex index of face {face} on line {line}");
    let raw = text(head).parse::<i64>().map_err(|_| {
        ParseError::new(
            at as u64,
            what(),
            format!("an integer vertex index (found `{}`)", String::from_utf8_lossy(token)),
        )
    })?;
    let out_of_range = || {
        ParseError::new(
            at as u64,
            what(),
            format!("an index in 1..={n} or -{n}..=-1 ({n} vertices so far), found {raw}"),
        )
    };
    let index = match raw {
        0 => return Err(out_of_range()),
        r if r < 0 => n.checked_sub(r.unsigned_abs() as usize).ok_or_else(out_of_range)? as u64,
        r => r as u64 - 1,
    };
    if index >= u32::MAX as u64 {
        return Err(out_of_range());
    }
    if index as usize >= n {
        st.forward.push(ForwardRef { index, face, line, offset: at });
    }
    Ok(index as u32)
}

/// Positive indices may point at vertices defined later in the file; check them at the end.
fn obj_check_forward(st: &ObjState) -> Result<(), ParseError> {
    let n = st.vertices.len() as u64;
    match st.forward.iter().find(|f| f.index >= n) {
        None => Ok(()),
        Some(f) => Err(ParseError::new(
            f.offset as u64,
            format!("vertex index of face {} on line {}", f.face, f.line),
            format!("an index in 1..={n} (the file has {n} vertices), found {}", f.index + 1),
        )),
    }
}

/// Encodes `mesh` as OBJ text (`v` and `f` lines, 1-based).
pub fn encode_obj(mesh: &Mesh) -> Vec<u8> {
    use std::fmt::Write;
    let mut s = String::with_capacity(32 * mesh.vertices.len() + 24 * mesh.faces.len() + 64);
    let _ = writeln!(s, "# written by hairtool: {} vertices, {} triangles", mesh.vertices.len(), mesh.faces.len());
    for v in &mesh.vertices {
        let _ = writeln!(s, "v {} {} {}", v.x, v.y, v.z);
    }
    for [a, b, c] in &mesh.faces {
        let _ = writeln!(s, "f {} {} {}", *a as u64 + 1, *b as u64 + 1, *c as u64 + 1);
    }
    s.into_bytes()
}

// ---------------------------------------------------------------------------------------------
// PLY

/// Parses a PLY mesh (see the module docs).
pub fn parse_ply(bytes: &[u8]) -> Result<Mesh, ParseError> {
    mesh_from_ply(&ply::parse(bytes)?)
}

/// Extracts the mesh from parsed PLY data: `vertex` x, y, z and `face` `vertex_indices` (or
/// `vertex_index`), polygons fan-triangulated.
pub fn mesh_from_ply(data: &PlyData) -> Result<Mesh, ParseError> {
    let vertices = ply::positions(data, "vertex")?;
    let Some(face) = data.element("face") else {
        return Ok(Mesh::new(vertices, Vec::new()));
    };
    if u32::try_from(vertices.len()).is_err() {
        return Err(ParseError::new(0, "element `vertex`", "at most 2^32 - 1 vertices (u32 face indices)"));
    }
    let list = face.list("vertex_indices").or_else(|| face.list("vertex_index")).ok_or_else(|| {
        ParseError::new(face.header_offset(), "element `face`", "a list property `vertex_indices` or `vertex_index`")
    })?;
    let mut faces = Vec::with_capacity(face.count);
    let mut corners = Vec::new();
    for row in 0..list.len() {
        corners.clear();
        for &v in list.row(row) {
            corners.push(ply::checked_index(v, vertices.len(), face, row, "vertex index")? as u32);
        }
        if corners.len() < 3 {
            return Err(ParseError::new(
                face.row_offset(row),
                format!("element `face` row {row}"),
                format!("at least 3 vertex indices (found {})", corners.len()),
            ));
        }
        for k in 1..corners.len() - 1 {
            faces.push([corners[0], corners[k], corners[k + 1]]);
        }
    }
    Ok(Mesh::new(vertices, faces))
}

/// Encodes `mesh` as binary little-endian PLY: `vertex` float x, y, z and `face`
/// `list uchar int vertex_indices`.
pub fn encode_ply(mesh: &Mesh) -> Result<Vec<u8>, String> {
    if i32::try_from(mesh.vertices.len()).is_err() {
        return Err(format!("hold {} vertices with int indices", mesh.vertices.len()));
    }
    let axis = |k: usize| mesh.vertices.iter().map(|v| v[k] as f64).collect::<Vec<_>>();
    let faces: Vec<[f64; 3]> = mesh.faces.iter().map(|f| f.map(f64::from)).collect();
    let mut data = PlyData::new(Encoding::BinaryLittleEndian);
    data.comments.push("written by hairtool".into());
    data.elements.push(
        PlyElement::new("vertex", mesh.vertices.len())
            .with_scalar("x", ScalarType::F32, axis(0))
            .with_scalar("y", ScalarType::F32, axis(1))
            .with_scalar("z", ScalarType::F32, axis(2)),
    );
    data.elements.push(PlyElement::new("face", faces.len()).with_list(
        "vertex_indices",
        ScalarType::U8,
        ScalarType::I32,
        faces.iter().map(|f| f.as_slice()),
    ));
    ply::write(&data)
}

// ---------------------------------------------------------------------------------------------
// STL

/// True when `bytes` are a binary STL: the length is `84 + 50·n` for the count `n` at byte 80,
/// and the file is not ascii text starting with `solid`.
pub fn stl_is_binary(bytes: &[u8]) -> bool {
    let Some(count) = bytes.get(80..84) else { return false };
    let n = u32::from_le_bytes([count[0], count[1], count[2], count[3]]) as u64;
    84 + 50 * n == bytes.len() as u64 && !is_ascii_stl(bytes)
}

/// Ascii text (no NUL, no byte above 127) starting with `solid`.
fn is_ascii_stl(bytes: &[u8]) -> bool {
    bytes.trim_ascii_start().starts_with(b"solid") && bytes.iter().all(|&b| b.is_ascii() && b != 0)
}

/// Parses a binary or ascii STL (each triangle with three vertices of its own).
pub fn parse_stl(bytes: &[u8]) -> Result<Mesh, ParseError> {
    if stl_is_binary(bytes) {
        return parse_binary_stl(bytes);
    }
    if is_ascii_stl(bytes) {
        return parse_ascii_stl(bytes);
    }
    let expected = match bytes.get(80..84) {
        Some(c) => {
            let n = u32::from_le_bytes([c[0], c[1], c[2], c[3]]) as u64;
            format!(
                "ascii text starting with `solid`, or a binary STL of 84 + 50·n bytes (the count at byte 80 says n = {n}, i.e. {} bytes; the file has {}: truncated?)",
                84 + 50 * n,
                bytes.len()
            )
        }
        None => format!(
            "ascii text starting with `solid`, or a binary STL of at least 84 bytes (the file has {})",
            bytes.len()
        ),
    };
    Err(ParseError::new(0, "STL file", expected))
}

fn parse_binary_stl(bytes: &[u8]) -> Result<Mesh, ParseError> {
    let mut r = ByteReader::new(bytes);
    r.seek(80, "STL triangle count")?;
    let n = r.u32("STL triangle count")? as usize;
    r.require(n as u64, 50, "STL triangles")?;
    let mut vertices = Vec::with_capacity(3 * n);
    let mut faces = Vec::with_capacity(n);
    let mut xyz = Vec::with_capacity(12);
    for t in 0..n {
        xyz.clear();
        r.f32s_into(12, &mut xyz, &format!("STL triangle {t}"))?;
        r.take(2, "STL attribute bytes")?;
        let base = vertices.len() as u32;
        vertices.extend(xyz[3..].chunks_exact(3).map(|c| Vec3::new(c[0], c[1], c[2])));
        faces.push([base, base + 1, base + 2]);
    }
    Ok(Mesh::new(vertices, faces))
}

fn parse_ascii_stl(bytes: &[u8]) -> Result<Mesh, ParseError> {
    let (mut vertices, mut faces) = (Vec::new(), Vec::new());
    let mut polygon: Vec<u32> = Vec::new();
    let mut facet = 0usize;
    for (line_no, offset, line) in text_lines(bytes) {
        let mut toks = tokens(line).map(|(at, t)| (offset + at, t));
        let Some((at, keyword)) = toks.next() else { continue };
        match keyword {
            b"vertex" => {
                let mut xyz = [0f32; 3];
                for c in &mut xyz {
                    let (at, t) = toks.next().unwrap_or((at, b""));
                    *c = text(t).parse().map_err(|_| {
                        ParseError::new(
                            at as u64,
                            format!("vertex of facet {facet} on line {line_no}"),
                            format!("`vertex x y z` with three numbers (found `{}`)", String::from_utf8_lossy(t)),
                        )
                    })?;
                }
                polygon.push(vertices.len() as u32);
                vertices.push(Vec3::from_array(xyz));
            }
            b"endloop" => {
                if polygon.len() < 3 {
                    return Err(ParseError::new(
                        at as u64,
                        format!("facet {facet} on line {line_no}"),
                        format!("at least 3 vertices in the loop (found {})", polygon.len()),
                    ));
                }
                for k in 1..polygon.len() - 1 {
                    faces.push([polygon[0], polygon[k], polygon[k + 1]]);
                }
                polygon.clear();
                facet += 1;
            }
            b"solid" | b"facet" | b"outer" | b"endfacet" | b"endsolid" => {}
            other => {
                return Err(ParseError::new(
                    at as u64,
                    format!("ascii STL keyword on line {line_no}"),
                    format!(
                        "solid, facet, outer, vertex, endloop, endfacet or endsolid (found `{}`)",
                        String::from_utf8_lossy(other)
                    ),
                ))
            }
        }
    }
    if !polygon.is_empty() {
        return Err(ParseError::new(
            bytes.len() as u64,
            format!("facet {facet}"),
            "`endloop` before the end of the file",
        ));
    }
    Ok(Mesh::new(vertices, faces))
}

// ---------------------------------------------------------------------------------------------
// Writing

/// Writes `mesh` as OBJ, atomically.
pub fn write_obj(path: &Path, mesh: &Mesh) -> Result<(), MeshError> {
    write_bytes(path, &encode_obj(mesh))
}

/// Writes `mesh` as binary little-endian PLY, atomically.
pub fn write_ply(path: &Path, mesh: &Mesh) -> Result<(), MeshError> {
    let bytes = encode_ply(mesh).map_err(|what| MeshError::Unsupported {
        format: MeshFormat::Ply,
        what,
        path: path.to_path_buf(),
    })?;
    write_bytes(path, &bytes)
}

/// Writes `mesh` in the format of the extension (`.obj` or `.ply`), atomically.
pub fn write_mesh(path: &Path, mesh: &Mesh) -> Result<MeshFormat, MeshError> {
    match MeshFormat::from_extension(path) {
        Some(MeshFormat::Obj) => write_obj(path, mesh).map(|_| MeshFormat::Obj),
        Some(MeshFormat::Ply) => write_ply(path, mesh).map(|_| MeshFormat::Ply),
        Some(MeshFormat::Stl) => Err(MeshError::Unsupported {
            format: MeshFormat::Stl,
            what: "be written (write .obj or .ply)".into(),
            path: path.to_path_buf(),
        }),
        None => Err(MeshError::UnknownFormat {
            reason: "cannot tell the output format from the extension".into(),
            path: path.to_path_buf(),
        }),
    }
}

fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), MeshError> {
    hairtool_strands::atomic::write_atomic(path, bytes)
        .map_err(|cause| MeshError::Write { cause, path: path.to_path_buf() })
}

/// Test support shared by this crate's mesh tests.
#[cfg(test)]
pub(crate) mod test_support {

    use crate::Mesh;
    use glam::Vec3;
    pub use hairtool_strands::fixtures::fixture;

    /// The unit cube [0,1]³: 8 vertices, 12 outward counter-clockwise triangles.
    pub fn cube() -> Mesh {
        cube_at(Vec3::ZERO)
    }

    /// The unit cube with its minimum corner at `o`.
    pub fn cube_at(o: Vec3) -> Mesh {
        let vertices =
            (0..8).map(|i| o + Vec3::new((i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32)).collect();
        // Quads as seen from outside, counter-clockwise; vertex i = x + 2y + 4z.
        let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
        let faces = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
        Mesh::new(vertices, faces)
    }
}

#[cfg(test)]
mod tests {
    use super::test_support::{cube, fixture};
    use super::*;
    use rand::{Rng, SeedableRng};

    fn obj(text: &str) -> Result<Mesh, ParseError> {
        parse_obj(text.as_bytes())
    }

    #[test]
    fn obj_corner_forms_negative_indices_and_fans() {
        let m = obj("# c\no thing\ng g1\nusemtl m\ns 1\nmtllib x.mtl\n\
            v 0 0 0\nv 1 0 0\r\nv 1 1 0 1.0\nv 0 1 0 0.5 0.5 0.5\nvt 0 0\nvn 0 0 1\n\
            f 1 2 3\nf 1/1 3/1 4/1\nf 1//1 2//1 3//1\nf 1/1/1 2/1/1 3/1/1 # comment\nf -4 -3 -2 -1\nl 1 2\n")
        .unwrap();
        assert_eq!(m.vertices.len(), 4);
        assert_eq!(m.vertices[2], Vec3::new(1.0, 1.0, 0.0));
        assert_eq!(m.faces, [[0, 1, 2], [0, 2, 3], [0, 1, 2], [0, 1, 2], [0, 1, 2], [0, 2, 3]]);
        // A forward reference to a vertex defined later is accepted.
        assert_eq!(obj("f 1 2 3\nv 0 0 0\nv 1 0 0\nv 0 1 0\n").unwrap().faces, [[0, 1, 2]]);
    }

    #[test]
    fn obj_errors_name_face_line_and_byte() {
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 4\n";
        let e = obj(text).unwrap_err();
        assert_eq!(e.offset as usize, text.len() - 2, "{e}");
        assert!(e.what.contains("face 1 on line 5"), "{e}");
        assert!(e.expected.contains("found 4"), "{e}");
        let e = obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n").unwrap_err();
        assert!(e.what.contains("face 0 on line 4"), "{e}");
        let e = obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -4 1 2\n").unwrap_err();
        assert!(e.expected.contains("-3..=-1"), "{e}");
        assert!(obj("v 0 0 0\nv 1 0 0\nf 1 2\n").unwrap_err().expected.contains("at least 3 corners"));
        let e = obj("v 0 0 0\nv 1 zero 0\n").unwrap_err();
        assert_eq!(e.offset, 12, "{e}");
        assert!(e.what.contains("y") && e.what.contains("line 2"), "{e}");
        assert!(obj("v 0 0\n").unwrap_err().expected.contains("three numbers"));
        assert!(obj("f 1 2 3\nv 0 0 0\n").unwrap_err().expected.contains("the file has 1 vertices"));
        assert!(obj("").unwrap_err().expected.contains("at least one `v"));
        assert!(parse_obj(b"v 0 0 0\0").unwrap_err().expected.contains("NUL"));
    }

    fn tmp(name: &str) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(name);
        (dir, path)
    }

    fn random_mesh(seed: u64) -> Mesh {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let vertices: Vec<Vec3> =
            (0..50).map(|_| Vec3::new(rng.random(), rng.random::<f32>() * 1e-6, rng.random::<f32>() * -3e4)).collect();
        let faces =
            (0..80).map(|_| [rng.random_range(0..50), rng.random_range(0..50), rng.random_range(0..50)]).collect();
        Mesh::new(vertices, faces)
    }

    #[test]
    fn obj_and_ply_round_trip_exactly() {
        for mesh in [cube(), random_mesh(1), random_mesh(2), Mesh::new(vec![Vec3::splat(-0.0)], vec![])] {
            for name in ["m.obj", "m.ply"] {
                let (_dir, path) = tmp(name);
                write_mesh(&path, &mesh).unwrap();
                let back = read_mesh(&path).unwrap();
                let bits = |m: &Mesh| m.vertices.iter().map(|v| v.to_array().map(f32::to_bits)).collect::<Vec<_>>();
                assert_eq!(bits(&back), bits(&mesh), "{name}");
                assert_eq!(back.faces, mesh.faces, "{name}");
            }
        }
    }

    #[test]
    fn write_refuses_stl_and_unknown_extensions_and_leaves_no_file() {
        let (dir, path) = tmp("m.stl");
        assert!(matches!(write_mesh(&path, &cube()), Err(MeshError::Unsupported { .. })));
        assert!(matches!(write_mesh(&dir.path().join("m.xyz"), &cube()), Err(MeshError::UnknownFormat { .. })));
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    const PLY_QUADS: &str = "ply\nformat ascii 1.0\nelement vertex 4\nproperty double x\nproperty double y\n\
        property double z\nproperty uchar red\nelement face 1\nproperty list uint8 uint32 vertex_index\n\
        property float quality\nend_header\n0 0 0 1\n1 0 0 1\n1 1 0 1\n0 1 0 1\n4 0 1 2 3 0.5\n";

    #[test]
    fn ply_meshes_of_any_types_with_polygons() {
        let m = parse_ply(PLY_QUADS.as_bytes()).unwrap();
        assert_eq!(m.vertices.len(), 4);
        assert_eq!(m.faces, [[0, 1, 2], [0, 2, 3]]);
        let bad = PLY_QUADS.replace("4 0 1 2 3 0.5", "4 0 1 2 4 0.5");
        let e = parse_ply(bad.as_bytes()).unwrap_err();
        assert!(e.what.contains("element `face` row 0"), "{e}");
        assert!(e.expected.contains("0..4 (found 4)"), "{e}");
        assert_eq!(e.offset as usize, bad.find("4 0 1 2 4").unwrap());
        let two = PLY_QUADS.replace("4 0 1 2 3 0.5", "2 0 1 0.5");
        assert!(parse_ply(two.as_bytes()).unwrap_err().expected.contains("at least 3"));
    }

    #[test]
    fn truncated_ply_fails_at_every_length_without_panicking() {
        let bytes = encode_ply(&cube()).unwrap();
        let header_end = bytes.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        for len in 0..bytes.len() {
            let e = parse_ply(&bytes[..len]).unwrap_err();
            if len > header_end {
                assert!(e.offset as usize >= header_end && e.offset as usize <= len, "{len}: {e}");
            }
        }
        let e = read_mesh_from_bytes(&bytes[..bytes.len() - 3], Path::new("cube.ply")).unwrap_err().to_string();
        assert!(
            e.starts_with("PLY mesh is malformed: bad vertex index") || e.contains("property `vertex_indices`"),
            "{e}"
        );
        assert!(e.ends_with("in cube.ply"), "{e}");
    }

    fn binary_stl(mesh: &Mesh, header: &[u8; 80]) -> Vec<u8> {
        let mut b = header.to_vec();
        b.extend_from_slice(&(mesh.faces.len() as u32).to_le_bytes());
        for f in 0..mesh.faces.len() {
            b.extend_from_slice(&[0; 12]);
            for v in mesh.triangle(f) {
                for c in v.to_array() {
                    b.extend_from_slice(&c.to_le_bytes());
                }
            }
            b.extend_from_slice(&[0, 0]);
        }
        b
    }

    fn ascii_stl(mesh: &Mesh) -> String {
        let mut s = String::from("solid cube\n");
        for f in 0..mesh.faces.len() {
            s.push_str("  facet normal 0 0 0\n    outer loop\n");
            for v in mesh.triangle(f) {
                s.push_str(&format!("      vertex {} {} {}\n", v.x, v.y, v.z));
            }
            s.push_str("    endloop\n  endfacet\n");
        }
        s + "endsolid cube\n"
    }

    #[test]
    fn stl_binary_starting_with_solid_and_ascii() {
        let mut header = [b' '; 80];
        header[..5].copy_from_slice(b"solid");
        let bin = binary_stl(&cube(), &header);
        assert!(stl_is_binary(&bin));
        let asc = ascii_stl(&cube());
        assert!(!stl_is_binary(asc.as_bytes()));
        for bytes in [bin.clone(), asc.into_bytes()] {
            let m = read_mesh_from_bytes(&bytes, Path::new("cube.stl")).unwrap();
            assert_eq!((m.vertices.len(), m.faces.len()), (36, 12));
            assert!((m.signed_volume() - 1.0).abs() < 1e-6);
        }
        let e = parse_stl(&bin[..bin.len() - 1]).unwrap_err();
        assert!(e.expected.contains("i.e. 684 bytes; the file has 683"), "{e}");
        assert!(parse_stl(b"solid \xff\n").is_err(), "not text");
        assert!(parse_stl(b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nendloop\n").is_err());
        assert!(parse_stl(b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 zero\n").is_err());
        assert!(detect(&bin, Path::new("noext")).is_ok_and(|f| f == MeshFormat::Stl));
    }

    #[test]
    fn empty_and_garbage_files_are_errors_not_panics() {
        for name in ["e.obj", "e.ply", "e.stl"] {
            let e = read_mesh_from_bytes(b"", Path::new(name)).unwrap_err().to_string();
            assert!(e.contains("empty") && e.ends_with(name), "{e}");
        }
        assert!(matches!(read_mesh_from_bytes(b"hello", Path::new("x.txt")), Err(MeshError::UnknownFormat { .. })));
        let missing = read_mesh(Path::new("/nonexistent/mesh.obj")).unwrap_err().to_string();
        assert!(missing.ends_with("in /nonexistent/mesh.obj"), "{missing}");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for len in [1usize, 10, 83, 84, 134, 1000, 5000] {
            for name in ["g.obj", "g.ply", "g.stl", "g"] {
                let mut bytes: Vec<u8> = (0..len).map(|_| rng.random()).collect();
                let _ = read_mesh_from_bytes(&bytes, Path::new(name));
                bytes[..4.min(len)].copy_from_slice(&b"ply\n"[..4.min(len)]);
                let _ = read_mesh_from_bytes(&bytes, Path::new(name));
            }
        }
        // Text that is no OBJ: no vertex at all.
        let e = read_mesh_from_bytes(b"hello world\nthis is not a mesh\n", Path::new("g.obj")).unwrap_err();
        assert!(e.to_string().contains("at least one `v"), "{e}");
    }

    #[test]
    fn hairstep_mesh_obj_reads() {
        let Some(path) = fixture("hairstep_example/mesh.obj") else { return };
        let m = read_mesh(&path).unwrap();
        assert_eq!((m.vertices.len(), m.faces.len()), (55_189, 109_988));
    }
}
