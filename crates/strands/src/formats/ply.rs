//! PLY: a general reader and writer, and the two strand layouts found in the wild.
//!
//! # The general reader
//!
//! [`parse`] reads any PLY 1.0 file — `format ascii`, `binary_little_endian` or
//! `binary_big_endian`, lines ending in `\n` or `\r\n` — into a [`PlyData`] that keeps every
//! element and every property in file order: scalar properties as one `f64` column each (every
//! PLY type converts to `f64` exactly), list properties as offsets plus one flat `f64` value
//! array. All type names are understood, including the sized aliases (`char uchar short ushort
//! int uint float double` and `int8 uint8 int16 uint16 int32 uint32 float32 float64`). Strands
//! (here) and meshes (`hairtool-geometry`) both read through it.
//!
//! Errors are [`ParseError`]s naming the byte offset: for the header the offset of the
//! offending line, for ascii data the offset of the offending token (or line), for binary data
//! the offset of the value that could not be read. A count in the header is checked against the
//! bytes left in the file before anything is allocated for it, so a lying count fails fast
//! instead of allocating. Non-blank data after the last element is an error (it usually means a
//! count in the header is wrong); trailing whitespace is accepted.
//!
//! In ascii files each element row must be one line; blank lines are skipped. Integer
//! properties accept integral decimal text (`3`, `3.0`); `float` properties are parsed as `f32`
//! directly, so shortest-representation text round-trips bit for bit.
//!
//! [`write`] writes a [`PlyData`] back in any of the three encodings.
//!
//! # Strand layouts
//!
//! * **hairutil** (kenshi84/hairutil, hapPLY): element `vertex` with `x, y, z` (any numeric type;
//!   extra properties such as colours are ignored) and element `strand` with `nsegs`: strand `i`
//!   is the next `nsegs + 1` consecutive vertices. The sum over strands must equal the vertex
//!   count. An `edge` element, if present, is redundant and ignored. Holds single-point strands
//!   (`nsegs = 0`) but not empty ones.
//! * **Open3D LineSet**: element `vertex` with `x, y, z` (Open3D writes `double`) and element
//!   `edge`, either with scalar `vertex1, vertex2` or with one list property of vertex indices
//!   (a list of more than two indices is a path). Edges are chained **in file order**: an edge
//!   whose first index is the previous edge's last index continues the current strand,
//!   anything else starts a new strand. This recovers strands written edge after edge, strand
//!   after strand. Vertices that no edge uses are dropped. A branching graph is not
//!   reconstructed as a graph: each branch that does not continue the previous edge becomes
//!   its own strand, starting with a copy of the branch vertex; edges are never reversed or
//!   reordered. A LineSet cannot hold an empty or single-point strand: writing one is an error.
//!
//! Coordinates are taken as they are in the file (no unit conversion: hairutil's files are in
//! millimetres); `double` coordinates are rounded to `f32`.
//!
//! When a file has a `strand` element it is read as hairutil, otherwise an `edge` element
//! makes it a LineSet.

use glam::Vec3;

use super::{PlyEncoding, PlyLayout};
use crate::bytes::{ByteReader, ParseError};
use crate::Hairstyle;

/// How the data after the header is encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Encoding {
    /// `format ascii 1.0`: whitespace-separated decimal text, one element row per line.
    Ascii,
    /// `format binary_little_endian 1.0`.
    BinaryLittleEndian,
    /// `format binary_big_endian 1.0`.
    BinaryBigEndian,
}

impl Encoding {
    /// The word used on the `format` line.
    pub fn keyword(self) -> &'static str {
        match self {
            Self::Ascii => "ascii",
            Self::BinaryLittleEndian => "binary_little_endian",
            Self::BinaryBigEndian => "binary_big_endian",
        }
    }

    fn from_keyword(word: &str) -> Option<Self> {
        Some(match word {
            "ascii" => Self::Ascii,
            "binary_little_endian" => Self::BinaryLittleEndian,
            "binary_big_endian" => Self::BinaryBigEndian,
            _ => return None,
        })
    }
}

impl From<PlyEncoding> for Encoding {
    fn from(e: PlyEncoding) -> Self {
        match e {
            PlyEncoding::Ascii => Self::Ascii,
            PlyEncoding::BinaryLittleEndian => Self::BinaryLittleEndian,
        }
    }
}

/// A PLY scalar type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ScalarType {
    /// `char` / `int8`.
    I8,
    /// `uchar` / `uint8`.
    U8,
    /// `short` / `int16`.
    I16,
    /// `ushort` / `uint16`.
    U16,
    /// `int` / `int32`.
    I32,
    /// `uint` / `uint32`.
    U32,
    /// `float` / `float32`.
    F32,
    /// `double` / `float64`.
    F64,
}

impl ScalarType {
    /// Parses a type name, either the classic (`uchar`) or the sized (`uint8`) spelling.
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    /// The classic type name, as written by [`write`].
    pub fn name(self) -> &'static str {
        match self {
            Self::I8 => "char",
            Self::U8 => "uchar",
            Self::I16 => "short",
            Self::U16 => "ushort",
            Self::I32 => "int",
            Self::U32 => "uint",
            Self::F32 => "float",
            Self::F64 => "double",
        }
    }

    /// Size in bytes in a binary file.
    pub fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    /// True for the six integer types.
    pub fn is_integer(self) -> bool {
        !matches!(self, Self::F32 | Self::F64)
    }

    /// The range of an integer type, `None` for floats.
    fn int_range(self) -> Option<(f64, f64)> {
        Some(match self {
            Self::I8 => (i8::MIN as f64, i8::MAX as f64),
            Self::U8 => (0.0, u8::MAX as f64),
            Self::I16 => (i16::MIN as f64, i16::MAX as f64),
            Self::U16 => (0.0, u16::MAX as f64),
            Self::I32 => (i32::MIN as f64, i32::MAX as f64),
            Self::U32 => (0.0, u32::MAX as f64),
            Self::F32 | Self::F64 => return None,
        })
    }

    /// True when `v` is exactly representable in this type (floats accept anything; `f32`
    /// rounds).
    fn holds(self, v: f64) -> bool {
        match self.int_range() {
            Some((lo, hi)) => v.fract() == 0.0 && v >= lo && v <= hi,
            None => true,
        }
    }
}

/// The values of one property of one element.
#[derive(Debug, Clone, PartialEq)]
pub enum PropertyData {
    /// `property TYPE NAME`: one value per row.
    Scalar {
        /// The declared type.
        ty: ScalarType,
        /// One value per row, converted to `f64` (exact for every PLY type).
        values: Vec<f64>,
    },
    /// `property list COUNT_TYPE ITEM_TYPE NAME`: a variable-length list per row.
    List {
        /// Type of the per-row length (an integer type).
        count_ty: ScalarType,
        /// Type of the items.
        item_ty: ScalarType,
        /// Row `i` is `values[offsets[i]..offsets[i + 1]]`; `offsets.len() == rows + 1`.
        offsets: Vec<usize>,
        /// All items, row after row.
        values: Vec<f64>,
    },
}

impl PropertyData {
    /// Number of rows held.
    pub fn rows(&self) -> usize {
        match self {
            Self::Scalar { values, .. } => values.len(),
            Self::List { offsets, .. } => offsets.len().saturating_sub(1),
        }
    }

    fn type_text(&self) -> String {
        match self {
            Self::Scalar { ty, .. } => ty.name().to_string(),
            Self::List { count_ty, item_ty, .. } => format!("list {} {}", count_ty.name(), item_ty.name()),
        }
    }
}

/// A list property, borrowed: row `i` is [`PlyList::row`]`(i)`.
#[derive(Debug, Clone, Copy)]
pub struct PlyList<'a> {
    /// Row `i` is `values[offsets[i]..offsets[i + 1]]`.
    pub offsets: &'a [usize],
    /// All items, row after row.
    pub values: &'a [f64],
}

impl<'a> PlyList<'a> {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The items of row `i`. Panics when `i >= len()`.
    pub fn row(&self, i: usize) -> &'a [f64] {
        &self.values[self.offsets[i]..self.offsets[i + 1]]
    }
}

/// One property of an element: its name and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct PlyProperty {
    /// Property name, e.g. `x` or `vertex_indices`.
    pub name: String,
    /// Declared type and values.
    pub data: PropertyData,
}

impl PlyProperty {
    /// The values, when this is a scalar property.
    pub fn scalars(&self) -> Option<&[f64]> {
        match &self.data {
            PropertyData::Scalar { values, .. } => Some(values),
            PropertyData::List { .. } => None,
        }
    }

    /// The lists, when this is a list property.
    pub fn list(&self) -> Option<PlyList<'_>> {
        match &self.data {
            PropertyData::List { offsets, values, .. } => Some(PlyList { offsets, values }),
            PropertyData::Scalar { .. } => None,
        }
    }
}

/// Where the rows of a parsed element start in the file.
#[derive(Debug, Clone, PartialEq)]
enum RowOffsets {
    /// Binary rows of one size.
    Fixed { start: u64, stride: u64 },
    /// Each row's offset (ascii lines, binary rows with lists).
    PerRow(Vec<u64>),
}

/// One element (`element NAME COUNT`) with all its properties.
#[derive(Debug, Clone, PartialEq)]
pub struct PlyElement {
    /// Element name, e.g. `vertex`, `face`, `strand`, `edge`.
    pub name: String,
    /// Number of rows.
    pub count: usize,
    /// Properties in file order; each holds `count` rows.
    pub properties: Vec<PlyProperty>,
    header_offset: u64,
    rows: RowOffsets,
}

impl PlyElement {
    /// An element with `count` rows and no properties yet (for writing).
    pub fn new(name: impl Into<String>, count: usize) -> Self {
        Self {
            name: name.into(),
            count,
            properties: Vec::new(),
            header_offset: 0,
            rows: RowOffsets::Fixed { start: 0, stride: 0 },
        }
    }

    /// Adds a scalar property (builder style, for writing).
    pub fn with_scalar(mut self, name: impl Into<String>, ty: ScalarType, values: Vec<f64>) -> Self {
        self.properties.push(PlyProperty { name: name.into(), data: PropertyData::Scalar { ty, values } });
        self
    }

    /// Adds a list property from one slice per row (builder style, for writing).
    pub fn with_list<'a>(
        mut self,
        name: impl Into<String>,
        count_ty: ScalarType,
        item_ty: ScalarType,
        rows: impl IntoIterator<Item = &'a [f64]>,
    ) -> Self {
        let mut offsets = vec![0];
        let mut values = Vec::new();
        for row in rows {
            values.extend_from_slice(row);
            offsets.push(values.len());
        }
        let data = PropertyData::List { count_ty, item_ty, offsets, values };
        self.properties.push(PlyProperty { name: name.into(), data });
        self
    }

    /// The property called `name`.
    pub fn property(&self, name: &str) -> Option<&PlyProperty> {
        self.properties.iter().find(|p| p.name == name)
    }

    /// The values of the scalar property called `name`.
    pub fn scalar(&self, name: &str) -> Option<&[f64]> {
        self.property(name)?.scalars()
    }

    /// The list property called `name`.
    pub fn list(&self, name: &str) -> Option<PlyList<'_>> {
        self.property(name)?.list()
    }

    /// Byte offset of this element's `element` line in the header (0 when built in memory).
    pub fn header_offset(&self) -> u64 {
        self.header_offset
    }

    /// Byte offset in the parsed file where row `row` starts (for error messages about a row;
    /// 0 for elements built in memory).
    pub fn row_offset(&self, row: usize) -> u64 {
        match &self.rows {
            RowOffsets::Fixed { start, stride } => start + stride * row as u64,
            RowOffsets::PerRow(v) => v.get(row).or(v.last()).copied().unwrap_or(0),
        }
    }
}

/// A whole PLY file: encoding, comments and every element in file order.
#[derive(Debug, Clone, PartialEq)]
pub struct PlyData {
    /// Encoding of the data section.
    pub encoding: Encoding,
    /// `comment` lines, without the keyword.
    pub comments: Vec<String>,
    /// `obj_info` lines, without the keyword.
    pub obj_info: Vec<String>,
    /// Elements in file order.
    pub elements: Vec<PlyElement>,
}

impl PlyData {
    /// An empty file in `encoding` (for writing).
    pub fn new(encoding: Encoding) -> Self {
        Self { encoding, comments: Vec::new(), obj_info: Vec::new(), elements: Vec::new() }
    }

    /// The element called `name` (the first, if several share it).
    pub fn element(&self, name: &str) -> Option<&PlyElement> {
        self.elements.iter().find(|e| e.name == name)
    }
}

// ---------------------------------------------------------------------------------------------
// Header

#[derive(Debug)]
struct ElementDecl {
    name: String,
    count: u64,
    props: Vec<(String, PropType)>,
    offset: u64,
}

#[derive(Debug, Clone, Copy)]
enum PropType {
    Scalar(ScalarType),
    List(ScalarType, ScalarType),
}

impl ElementDecl {
    /// Fewest bytes a binary row can take (lists of length 0).
    fn min_binary_row(&self) -> u64 {
        self.props
            .iter()
            .map(|(_, t)| match t {
                PropType::Scalar(s) | PropType::List(s, _) => s.size() as u64,
            })
            .sum()
    }

    fn has_lists(&self) -> bool {
        self.props.iter().any(|(_, t)| matches!(t, PropType::List(..)))
    }
}

#[derive(Debug)]
struct Header {
    encoding: Encoding,
    comments: Vec<String>,
    obj_info: Vec<String>,
    elements: Vec<ElementDecl>,
    data_start: usize,
}

/// Splits the next line off `bytes[pos..]`: (line without `\r\n`/`\n`, offset after the end).
fn next_line(bytes: &[u8], pos: usize) -> Option<(&[u8], usize)> {
    if pos >= bytes.len() {
        return None;
    }
    let rest = &bytes[pos..];
    let (line, next) = match rest.iter().position(|&b| b == b'\n') {
        Some(i) => (&rest[..i], pos + i + 1),
        None => (rest, bytes.len()),
    };
    Some((line.strip_suffix(b"\r").unwrap_or(line), next))
}

fn header_err(offset: usize, what: &str, expected: impl Into<String>) -> ParseError {
    ParseError::new(offset as u64, what, expected)
}

fn parse_header(bytes: &[u8]) -> Result<Header, ParseError> {
    match next_line(bytes, 0) {
        Some((b"ply", _)) => {}
        _ => return Err(header_err(0, "PLY signature", "a first line reading exactly `ply`")),
    }
    let mut pos = next_line(bytes, 0).map_or(bytes.len(), |(_, n)| n);
    let mut encoding = None;
    let (mut comments, mut obj_info, mut elements) = (Vec::new(), Vec::new(), Vec::<ElementDecl>::new());
    loop {
        let Some((raw, next)) = next_line(bytes, pos) else {
            return Err(header_err(pos, "PLY header", "an `end_header` line before the end of the file"));
        };
        let line = std::str::from_utf8(raw)
            .map_err(|_| header_err(pos, "PLY header line", "ascii text (found non-UTF-8 bytes)"))?;
        let mut words = line.split_whitespace();
        match words.next() {
            None => {}
            Some("end_header") => {
                let encoding =
                    encoding.ok_or_else(|| header_err(pos, "PLY header", "a `format` line before `end_header`"))?;
                return Ok(Header { encoding, comments, obj_info, elements, data_start: next });
            }
            Some("comment") => comments.push(rest_after(line, "comment")),
            Some("obj_info") => obj_info.push(rest_after(line, "obj_info")),
            Some("format") => encoding = Some(parse_format_line(words, pos, encoding.is_some())?),
            Some("element") => elements.push(parse_element_line(words, pos)?),
            Some("property") => {
                let element = elements
                    .last_mut()
                    .ok_or_else(|| header_err(pos, "PLY property line", "an `element` line before it"))?;
                let (name, ty) = parse_property_line(words, pos)?;
                if element.props.iter().any(|(n, _)| *n == name) {
                    return Err(header_err(
                        pos,
                        "PLY property line",
                        format!(
                            "a property name not yet used in element `{}` (`{name}` is declared twice)",
                            element.name
                        ),
                    ));
                }
                element.props.push((name, ty));
            }
            Some(word) => {
                return Err(header_err(
                    pos,
                    "PLY header line",
                    format!("one of format, comment, obj_info, element, property, end_header (found `{word}`)"),
                ))
            }
        }
        pos = next;
    }
}

/// The text of a `comment`/`obj_info` line after its keyword and one space.
fn rest_after(line: &str, keyword: &str) -> String {
    let t = line.trim_start();
    let rest = t.strip_prefix(keyword).unwrap_or(t);
    rest.strip_prefix(' ').unwrap_or(rest).to_string()
}

fn parse_format_line<'a>(
    mut words: impl Iterator<Item = &'a str>,
    pos: usize,
    seen: bool,
) -> Result<Encoding, ParseError> {
    let what = "PLY format line";
    if seen {
        return Err(header_err(pos, what, "a single `format` line (found a second one)"));
    }
    let expected = "`format ascii|binary_little_endian|binary_big_endian 1.0`";
    let encoding = words.next().and_then(Encoding::from_keyword).ok_or_else(|| header_err(pos, what, expected))?;
    match (words.next(), words.next()) {
        (Some("1.0") | Some("1"), None) => Ok(encoding),
        _ => Err(header_err(pos, what, format!("{expected} (only version 1.0 exists)"))),
    }
}

fn parse_element_line<'a>(mut words: impl Iterator<Item = &'a str>, pos: usize) -> Result<ElementDecl, ParseError> {
    let expected = "`element NAME COUNT` with a non-negative integer COUNT";
    let (Some(name), Some(count), None) = (words.next(), words.next(), words.next()) else {
        return Err(header_err(pos, "PLY element line", expected));
    };
    let count = count.parse::<u64>().map_err(|_| header_err(pos, "PLY element line", expected))?;
    Ok(ElementDecl { name: name.to_string(), count, props: Vec::new(), offset: pos as u64 })
}

fn parse_property_line<'a>(
    mut words: impl Iterator<Item = &'a str>,
    pos: usize,
) -> Result<(String, PropType), ParseError> {
    let what = "PLY property line";
    let type_of = |w: Option<&str>| {
        w.and_then(ScalarType::from_name).ok_or_else(|| {
            header_err(
                pos,
                what,
                format!(
                    "a type name: char uchar short ushort int uint float double or int8 uint8 int16 uint16 int32 uint32 float32 float64 (found `{}`)",
                    w.unwrap_or("")
                ),
            )
        })
    };
    let first = words.next();
    let ty = if first == Some("list") {
        let count = type_of(words.next())?;
        if !count.is_integer() {
            return Err(header_err(pos, what, format!("an integer list count type (found `{}`)", count.name())));
        }
        PropType::List(count, type_of(words.next())?)
    } else {
        PropType::Scalar(type_of(first)?)
    };
    match (words.next(), words.next()) {
        (Some(name), None) => Ok((name.to_string(), ty)),
        _ => Err(header_err(pos, what, "`property TYPE NAME` or `property list COUNT_TYPE ITEM_TYPE NAME`")),
    }
}

// ---------------------------------------------------------------------------------------------
// Data

/// Parses a whole PLY file (any encoding), keeping every element and property.
pub fn parse(bytes: &[u8]) -> Result<PlyData, ParseError> {
    let header = parse_header(bytes)?;
    let mut elements = Vec::with_capacity(header.elements.len());
    let mut pos = header.data_start;
    for decl in &header.elements {
        let (element, next) = match header.encoding {
            Encoding::Ascii => parse_ascii_element(bytes, pos, decl)?,
            Encoding::BinaryLittleEndian => parse_binary_element(bytes, pos, decl, false)?,
            Encoding::BinaryBigEndian => parse_binary_element(bytes, pos, decl, true)?,
        };
        elements.push(element);
        pos = next;
    }
    check_trailing(bytes, pos, header.elements.last())?;
    Ok(PlyData { encoding: header.encoding, comments: header.comments, obj_info: header.obj_info, elements })
}

fn check_trailing(bytes: &[u8], pos: usize, last: Option<&ElementDecl>) -> Result<(), ParseError> {
    let rest = bytes.get(pos..).unwrap_or_default();
    match rest.iter().position(|b| !b.is_ascii_whitespace()) {
        None => Ok(()),
        Some(i) => Err(ParseError::new(
            (pos + i) as u64,
            "data after the last element",
            format!(
                "the end of the file after element `{}` (found {} more bytes; is a count in the header too small?)",
                last.map_or("(none)", |e| e.name.as_str()),
                rest.len()
            ),
        )),
    }
}

fn columns_for(decl: &ElementDecl, rows: usize) -> Vec<PropertyData> {
    decl.props
        .iter()
        .map(|(_, t)| match *t {
            PropType::Scalar(ty) => PropertyData::Scalar { ty, values: Vec::with_capacity(rows) },
            PropType::List(count_ty, item_ty) => {
                let mut offsets = Vec::with_capacity(rows + 1);
                offsets.push(0);
                PropertyData::List { count_ty, item_ty, offsets, values: Vec::new() }
            }
        })
        .collect()
}

fn finish_element(decl: &ElementDecl, count: usize, columns: Vec<PropertyData>, rows: RowOffsets) -> PlyElement {
    let properties =
        decl.props.iter().zip(columns).map(|((name, _), data)| PlyProperty { name: name.clone(), data }).collect();
    PlyElement { name: decl.name.clone(), count, properties, header_offset: decl.offset, rows }
}

fn count_as_usize(decl: &ElementDecl, pos: usize) -> Result<usize, ParseError> {
    usize::try_from(decl.count).map_err(|_| {
        ParseError::new(pos as u64, format!("row count of element `{}`", decl.name), "a count that fits in memory")
    })
}

fn read_binary(r: &mut ByteReader<'_>, ty: ScalarType, big: bool) -> Result<f64, ParseError> {
    let b = r.take(ty.size(), "")?;
    macro_rules! num {
        ($t:ty, $n:literal) => {{
            let mut a = [0u8; $n];
            a.copy_from_slice(b);
            if big {
                <$t>::from_be_bytes(a) as f64
            } else {
                <$t>::from_le_bytes(a) as f64
            }
        }};
    }
    Ok(match ty {
        ScalarType::I8 => b[0] as i8 as f64,
        ScalarType::U8 => b[0] as f64,
        ScalarType::I16 => num!(i16, 2),
        ScalarType::U16 => num!(u16, 2),
        ScalarType::I32 => num!(i32, 4),
        ScalarType::U32 => num!(u32, 4),
        ScalarType::F32 => num!(f32, 4),
        ScalarType::F64 => num!(f64, 8),
    })
}

fn value_what(decl: &ElementDecl, prop: usize, row: usize) -> String {
    format!("property `{}` of element `{}` row {row}", decl.props[prop].0, decl.name)
}

fn parse_binary_element(
    bytes: &[u8],
    pos: usize,
    decl: &ElementDecl,
    big: bool,
) -> Result<(PlyElement, usize), ParseError> {
    let mut r = ByteReader::new(bytes);
    r.seek(pos, "start of element data")?;
    let min_row = decl.min_binary_row();
    if decl.props.is_empty() {
        let count = count_as_usize(decl, pos)?;
        let rows = RowOffsets::Fixed { start: pos as u64, stride: 0 };
        return Ok((finish_element(decl, count, Vec::new(), rows), pos));
    }
    r.require(decl.count, min_row, &format!("rows of element `{}` (header count {})", decl.name, decl.count))?;
    let count = count_as_usize(decl, pos)?;
    let mut columns = columns_for(decl, count);
    let mut per_row = decl.has_lists().then(|| Vec::with_capacity(count));
    for row in 0..count {
        if let Some(v) = per_row.as_mut() {
            v.push(r.offset() as u64);
        }
        for (p, col) in columns.iter_mut().enumerate() {
            read_binary_value(&mut r, col, big).map_err(|e| ParseError { what: value_what(decl, p, row), ..e })?;
        }
    }
    let rows = match per_row {
        Some(v) => RowOffsets::PerRow(v),
        None => RowOffsets::Fixed { start: pos as u64, stride: min_row },
    };
    Ok((finish_element(decl, count, columns, rows), r.offset()))
}

fn read_binary_value(r: &mut ByteReader<'_>, col: &mut PropertyData, big: bool) -> Result<(), ParseError> {
    match col {
        PropertyData::Scalar { ty, values } => values.push(read_binary(r, *ty, big)?),
        PropertyData::List { count_ty, item_ty, offsets, values } => {
            let at = r.offset() as u64;
            let n = read_binary(r, *count_ty, big)?;
            if n < 0.0 {
                return Err(ParseError::new(at, "", format!("a non-negative list length (found {n})")));
            }
            r.require(n as u64, item_ty.size() as u64, "")?;
            for _ in 0..n as u64 {
                values.push(read_binary(r, *item_ty, big)?);
            }
            offsets.push(values.len());
        }
    }
    Ok(())
}

/// The non-blank lines of an ascii data section, with their offsets.
struct AsciiLines<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> AsciiLines<'a> {
    /// The next line holding something other than whitespace: (offset, line).
    fn next_nonblank(&mut self) -> Option<(usize, &'a [u8])> {
        while let Some((line, next)) = next_line(self.bytes, self.pos) {
            let start = self.pos;
            self.pos = next;
            if line.iter().any(|b| !b.is_ascii_whitespace()) {
                return Some((start, line));
            }
        }
        None
    }
}

/// Whitespace-separated tokens of one line, with their file offsets.
struct Tokens<'a> {
    line: &'a [u8],
    line_start: usize,
    pos: usize,
}

impl<'a> Tokens<'a> {
    fn next_token(&mut self) -> Option<(usize, &'a [u8])> {
        let rest = &self.line[self.pos..];
        let skip = rest.iter().position(|b| !b.is_ascii_whitespace())?;
        let start = self.pos + skip;
        let len = self.line[start..].iter().position(|b| b.is_ascii_whitespace()).unwrap_or(self.line.len() - start);
        self.pos = start + len;
        Some((self.line_start + start, &self.line[start..start + len]))
    }

    fn end_offset(&self) -> usize {
        self.line_start + self.line.len()
    }
}

/// Parses one ascii token as a value of type `ty`.
fn parse_ascii_value(token: &[u8], ty: ScalarType) -> Option<f64> {
    let text = std::str::from_utf8(token).ok()?;
    match ty {
        ScalarType::F32 => text.parse::<f32>().ok().map(f64::from),
        ScalarType::F64 => text.parse::<f64>().ok(),
        _ => {
            let v = match text.parse::<i64>() {
                Ok(i) => i as f64,
                Err(_) => text.parse::<f64>().ok()?,
            };
            ty.holds(v).then_some(v)
        }
    }
}

fn parse_ascii_element(bytes: &[u8], pos: usize, decl: &ElementDecl) -> Result<(PlyElement, usize), ParseError> {
    let count = count_as_usize(decl, pos)?;
    if decl.props.is_empty() {
        let rows = RowOffsets::Fixed { start: pos as u64, stride: 0 };
        return Ok((finish_element(decl, count, Vec::new(), rows), pos));
    }
    // Every row is at least one 1-byte token per property, separated by single bytes.
    let min_bytes = decl.count.saturating_mul(2 * decl.props.len() as u64).saturating_sub(1);
    let mut r = ByteReader::new(bytes);
    r.seek(pos, "start of element data")?;
    r.require(1, min_bytes, &format!("rows of element `{}` (header count {})", decl.name, decl.count))?;
    let mut columns = columns_for(decl, count);
    let mut offsets = Vec::with_capacity(count);
    let mut lines = AsciiLines { bytes, pos };
    for row in 0..count {
        let (line_start, line) = lines.next_nonblank().ok_or_else(|| {
            ParseError::new(
                bytes.len() as u64,
                format!("row {row} of element `{}`", decl.name),
                format!("{} rows, but the file ends", decl.count),
            )
        })?;
        offsets.push(line_start as u64);
        parse_ascii_row(Tokens { line, line_start, pos: 0 }, decl, row, &mut columns)?;
    }
    let rows = RowOffsets::PerRow(offsets);
    Ok((finish_element(decl, count, columns, rows), lines.pos))
}

fn parse_ascii_row(
    mut tokens: Tokens<'_>,
    decl: &ElementDecl,
    row: usize,
    columns: &mut [PropertyData],
) -> Result<(), ParseError> {
    for (p, col) in columns.iter_mut().enumerate() {
        // Reads the next token as a `ty`; returns it with its offset.
        let mut value = |ty: ScalarType, item: Option<usize>| -> Result<(f64, usize), ParseError> {
            let what = match item {
                Some(k) => format!("item {k} of {}", value_what(decl, p, row)),
                None => value_what(decl, p, row),
            };
            let Some((at, token)) = tokens.next_token() else {
                return Err(ParseError::new(
                    tokens.end_offset() as u64,
                    what,
                    format!("a {} value before the end of the line", ty.name()),
                ));
            };
            let v = parse_ascii_value(token, ty).ok_or_else(|| {
                ParseError::new(
                    at as u64,
                    what,
                    format!("a {} value (found `{}`)", ty.name(), String::from_utf8_lossy(token)),
                )
            })?;
            Ok((v, at))
        };
        match col {
            PropertyData::Scalar { ty, values } => values.push(value(*ty, None)?.0),
            PropertyData::List { count_ty, item_ty, offsets, values } => {
                let (n, at) = value(*count_ty, None)?;
                if n < 0.0 {
                    return Err(ParseError::new(
                        at as u64,
                        value_what(decl, p, row),
                        format!("a non-negative list length (found {n})"),
                    ));
                }
                for k in 0..n as u64 {
                    values.push(value(*item_ty, Some(k as usize))?.0);
                }
                offsets.push(values.len());
            }
        }
    }
    match tokens.next_token() {
        None => Ok(()),
        Some((at, token)) => Err(ParseError::new(
            at as u64,
            format!("row {row} of element `{}`", decl.name),
            format!(
                "the end of the line after {} properties (found `{}`; each row must be one line)",
                decl.props.len(),
                String::from_utf8_lossy(token)
            ),
        )),
    }
}

// ---------------------------------------------------------------------------------------------
// Writer

/// Encodes `data` as a PLY file in `data.encoding`.
///
/// Fails when a property does not hold `count` rows, when a name or comment cannot be written
/// (empty, whitespace, newline), or when a value does not fit its declared integer type.
/// `float` properties round `f64` values to `f32`.
pub fn write(data: &PlyData) -> Result<Vec<u8>, String> {
    let mut out = write_header(data)?;
    for element in &data.elements {
        for row in 0..element.count {
            write_row(&mut out, element, row, data.encoding)?;
        }
    }
    Ok(out)
}

fn check_name(name: &str, what: &str) -> Result<(), String> {
    if name.is_empty() || name.chars().any(|c| c.is_whitespace() || c.is_control()) {
        return Err(format!("{what} name {name:?} must be non-empty without whitespace"));
    }
    Ok(())
}

fn check_element(element: &PlyElement) -> Result<(), String> {
    check_name(&element.name, "element")?;
    for p in &element.properties {
        check_name(&p.name, "property")?;
        let rows_ok = match &p.data {
            PropertyData::Scalar { values, .. } => values.len() == element.count,
            PropertyData::List { count_ty, offsets, values, .. } => {
                count_ty.is_integer()
                    && offsets.len() == element.count + 1
                    && offsets.first() == Some(&0)
                    && offsets.last() == Some(&values.len())
                    && offsets.windows(2).all(|w| w[0] <= w[1])
            }
        };
        if !rows_ok {
            return Err(format!(
                "property `{}` ({}) of element `{}` does not hold {} rows (or its list offsets / count type are invalid)",
                p.name,
                p.data.type_text(),
                element.name,
                element.count
            ));
        }
    }
    Ok(())
}

fn write_header(data: &PlyData) -> Result<Vec<u8>, String> {
    let mut h = format!("ply\nformat {} 1.0\n", data.encoding.keyword());
    for (keyword, lines) in [("comment", &data.comments), ("obj_info", &data.obj_info)] {
        for line in lines {
            if line.contains(['\n', '\r']) {
                return Err(format!("{keyword} {line:?} must be a single line"));
            }
            h.push_str(&format!("{keyword} {line}\n"));
        }
    }
    for e in &data.elements {
        check_element(e)?;
        h.push_str(&format!("element {} {}\n", e.name, e.count));
        for p in &e.properties {
            h.push_str(&format!("property {} {}\n", p.data.type_text(), p.name));
        }
    }
    h.push_str("end_header\n");
    Ok(h.into_bytes())
}

fn write_row(out: &mut Vec<u8>, element: &PlyElement, row: usize, encoding: Encoding) -> Result<(), String> {
    let mut first = true;
    for p in &element.properties {
        let bad = |v: f64, ty: ScalarType| {
            format!(
                "value {v} of property `{}` of element `{}` row {row} does not fit type {}",
                p.name,
                element.name,
                ty.name()
            )
        };
        let mut put = |v: f64, ty: ScalarType| -> Result<(), String> {
            if !ty.holds(v) {
                return Err(bad(v, ty));
            }
            if encoding == Encoding::Ascii && !std::mem::take(&mut first) {
                out.push(b' ');
            }
            write_value(out, v, ty, encoding);
            Ok(())
        };
        match &p.data {
            PropertyData::Scalar { ty, values } => put(values[row], *ty)?,
            PropertyData::List { count_ty, item_ty, offsets, values } => {
                let items = &values[offsets[row]..offsets[row + 1]];
                put(items.len() as f64, *count_ty)?;
                for &v in items {
                    put(v, *item_ty)?;
                }
            }
        }
    }
    if encoding == Encoding::Ascii {
        out.push(b'\n');
    }
    Ok(())
}

/// Appends one value (already checked to fit `ty`).
fn write_value(out: &mut Vec<u8>, v: f64, ty: ScalarType, encoding: Encoding) {
    let big = encoding == Encoding::BinaryBigEndian;
    macro_rules! bin {
        ($x:expr) => {
            if big {
                out.extend_from_slice(&$x.to_be_bytes())
            } else {
                out.extend_from_slice(&$x.to_le_bytes())
            }
        };
    }
    if encoding == Encoding::Ascii {
        let text = match ty {
            ScalarType::F32 => (v as f32).to_string(),
            ScalarType::F64 => v.to_string(),
            _ => (v as i64).to_string(),
        };
        out.extend_from_slice(text.as_bytes());
        return;
    }
    match ty {
        ScalarType::I8 => bin!(v as i8),
        ScalarType::U8 => bin!(v as u8),
        ScalarType::I16 => bin!(v as i16),
        ScalarType::U16 => bin!(v as u16),
        ScalarType::I32 => bin!(v as i32),
        ScalarType::U32 => bin!(v as u32),
        ScalarType::F32 => bin!(v as f32),
        ScalarType::F64 => bin!(v),
    }
}

// ---------------------------------------------------------------------------------------------
// Shared helpers for readers built on PlyData (strands here, meshes in hairtool-geometry)

/// The `x, y, z` of element `element` (any numeric types), rounded to `f32`.
pub fn positions(ply: &PlyData, element: &str) -> Result<Vec<Vec3>, ParseError> {
    let e = ply
        .element(element)
        .ok_or_else(|| ParseError::new(0, "PLY header", format!("an element `{element}` with x, y, z")))?;
    let column = |name: &str| {
        e.scalar(name).ok_or_else(|| {
            ParseError::new(e.header_offset(), format!("element `{element}`"), format!("a scalar property `{name}`"))
        })
    };
    let (x, y, z) = (column("x")?, column("y")?, column("z")?);
    Ok(x.iter().zip(y).zip(z).map(|((&x, &y), &z)| Vec3::new(x as f32, y as f32, z as f32)).collect())
}

/// Checks that `v` (row `row` of `element`) is an integral index below `len`.
pub fn checked_index(v: f64, len: usize, element: &PlyElement, row: usize, what: &str) -> Result<usize, ParseError> {
    if v.fract() == 0.0 && v >= 0.0 && v < len as f64 {
        Ok(v as usize)
    } else {
        Err(ParseError::new(
            element.row_offset(row),
            format!("{what} of element `{}` row {row}", element.name),
            format!("an index in 0..{len} (found {v})"),
        ))
    }
}

// ---------------------------------------------------------------------------------------------
// Strands

/// Which strand layout a parsed PLY file follows: a `strand` element makes it hairutil,
/// otherwise an `edge` element makes it an Open3D LineSet.
pub fn detect_layout(ply: &PlyData) -> Option<PlyLayout> {
    if ply.element("strand").is_some() {
        Some(PlyLayout::Hairutil)
    } else if ply.element("edge").is_some() {
        Some(PlyLayout::LineSet)
    } else {
        None
    }
}

/// Reads strands from a PLY file in either layout (see the module docs).
pub fn read_strands(bytes: &[u8]) -> Result<Hairstyle, ParseError> {
    strands_from_ply(&parse(bytes)?)
}

/// Extracts strands from parsed PLY data in either layout.
pub fn strands_from_ply(ply: &PlyData) -> Result<Hairstyle, ParseError> {
    let points = positions(ply, "vertex")?;
    match detect_layout(ply) {
        Some(PlyLayout::Hairutil) => hairutil_strands(ply, &points),
        Some(PlyLayout::LineSet) => lineset_strands(ply, &points),
        None => Err(ParseError::new(
            0,
            "PLY strand layout",
            "an element `strand` with `nsegs` (hairutil) or an element `edge` (Open3D LineSet)",
        )),
    }
}

fn hairutil_strands(ply: &PlyData, points: &[Vec3]) -> Result<Hairstyle, ParseError> {
    let strand = ply.element("strand").ok_or_else(|| ParseError::new(0, "PLY header", "an element `strand`"))?;
    let nsegs = strand
        .scalar("nsegs")
        .ok_or_else(|| ParseError::new(strand.header_offset(), "element `strand`", "a scalar property `nsegs`"))?;
    let mut hair = Hairstyle::with_capacity(strand.count, points.len());
    let mut next = 0usize;
    for (i, &n) in nsegs.iter().enumerate() {
        let len = checked_index(n, usize::MAX, strand, i, "nsegs")?.saturating_add(1);
        let end = next.checked_add(len).filter(|&e| e <= points.len()).ok_or_else(|| {
            ParseError::new(
                strand.row_offset(i),
                format!("nsegs of element `strand` row {i}"),
                format!(
                    "strands that fit in the {} vertices (this one needs vertices {next}..{})",
                    points.len(),
                    next.saturating_add(len)
                ),
            )
        })?;
        hair.push_strand(&points[next..end]);
        next = end;
    }
    if next != points.len() {
        let offset = ply.element("vertex").map_or(0, |e| e.header_offset());
        return Err(ParseError::new(
            offset,
            "vertex count",
            format!("the sum of nsegs + 1 over all strands ({next}), found {} vertices", points.len()),
        ));
    }
    Ok(hair)
}

/// Calls `f` with the vertex indices of every edge row, checked to be below `n_points`.
fn for_each_edge(edge: &PlyElement, n_points: usize, mut f: impl FnMut(&[usize])) -> Result<(), ParseError> {
    let mut buf = Vec::new();
    if let (Some(a), Some(b)) = (edge.scalar("vertex1"), edge.scalar("vertex2")) {
        for (row, (&a, &b)) in a.iter().zip(b).enumerate() {
            let pair =
                [checked_index(a, n_points, edge, row, "vertex1")?, checked_index(b, n_points, edge, row, "vertex2")?];
            f(&pair);
        }
        return Ok(());
    }
    let list = edge.properties.iter().find_map(|p| p.list()).ok_or_else(|| {
        ParseError::new(
            edge.header_offset(),
            "element `edge`",
            "scalar properties `vertex1`, `vertex2` or a list property of vertex indices",
        )
    })?;
    for row in 0..list.len() {
        buf.clear();
        for &v in list.row(row) {
            buf.push(checked_index(v, n_points, edge, row, "vertex index")?);
        }
        if buf.len() < 2 {
            return Err(ParseError::new(
                edge.row_offset(row),
                format!("element `edge` row {row}"),
                format!("at least 2 vertex indices (found {})", buf.len()),
            ));
        }
        f(&buf);
    }
    Ok(())
}

fn lineset_strands(ply: &PlyData, points: &[Vec3]) -> Result<Hairstyle, ParseError> {
    let edge = ply.element("edge").ok_or_else(|| ParseError::new(0, "PLY header", "an element `edge`"))?;
    let mut hair = Hairstyle::new();
    let mut current: Vec<usize> = Vec::new();
    for_each_edge(edge, points.len(), |idx| {
        if !current.is_empty() && current.last() == idx.first() {
            current.extend_from_slice(&idx[1..]);
        } else {
            if !current.is_empty() {
                hair.push_strand_iter(current.iter().map(|&i| points[i]));
            }
            current.clear();
            current.extend_from_slice(idx);
        }
    })?;
    if !current.is_empty() {
        hair.push_strand_iter(current.iter().map(|&i| points[i]));
    }
    Ok(hair)
}

/// Builds the PLY data of `hair` in `layout` (see the module docs for what each can hold).
pub fn strands_to_ply(hair: &Hairstyle, layout: PlyLayout, encoding: Encoding) -> Result<PlyData, String> {
    if i32::try_from(hair.num_points()).is_err() {
        return Err(format!("PLY with int vertex indices cannot hold {} points", hair.num_points()));
    }
    let mut ply = PlyData::new(encoding);
    let coord_ty = match layout {
        PlyLayout::Hairutil => ScalarType::F32,
        PlyLayout::LineSet => ScalarType::F64,
    };
    let axis = |k: usize| hair.points().iter().map(|p| p[k] as f64).collect::<Vec<_>>();
    ply.elements.push(
        PlyElement::new("vertex", hair.num_points())
            .with_scalar("x", coord_ty, axis(0))
            .with_scalar("y", coord_ty, axis(1))
            .with_scalar("z", coord_ty, axis(2)),
    );
    match layout {
        PlyLayout::Hairutil => {
            ply.comments.push("written by hairtool (hairutil strand layout)".into());
            ply.elements.push(hairutil_strand_element(hair)?);
        }
        PlyLayout::LineSet => {
            ply.comments.push("written by hairtool (Open3D LineSet layout)".into());
            if let Some((i, n)) = hair.strand_lengths().enumerate().find(|&(_, n)| n < 2) {
                return Err(format!(
                    "strand {i} has {n} points: an Open3D LineSet holds only strands of 2 or more points (use the hairutil layout)"
                ));
            }
        }
    }
    ply.elements.push(edge_element(hair));
    Ok(ply)
}

fn hairutil_strand_element(hair: &Hairstyle) -> Result<PlyElement, String> {
    if let Some(i) = hair.strand_lengths().position(|n| n == 0) {
        return Err(format!("strand {i} is empty: the hairutil layout (nsegs = points - 1) cannot hold empty strands"));
    }
    let nsegs: Vec<f64> = hair.strand_lengths().map(|n| (n - 1) as f64).collect();
    let ty = if nsegs.iter().all(|&n| ScalarType::U16.holds(n)) { ScalarType::U16 } else { ScalarType::U32 };
    if !nsegs.iter().all(|&n| ty.holds(n)) {
        return Err("a strand has more than 2^32 segments".into());
    }
    Ok(PlyElement::new("strand", hair.num_strands()).with_scalar("nsegs", ty, nsegs))
}

/// `edge` with `vertex1, vertex2`: the segments of every strand.
fn edge_element(hair: &Hairstyle) -> PlyElement {
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for w in hair.offsets().windows(2) {
        for i in w[0]..w[1].saturating_sub(1) {
            a.push(i as f64);
            b.push((i + 1) as f64);
        }
    }
    PlyElement::new("edge", a.len()).with_scalar("vertex1", ScalarType::I32, a).with_scalar(
        "vertex2",
        ScalarType::I32,
        b,
    )
}

/// Encodes `hair` as a PLY file in `layout` and `encoding`.
pub fn write_strands(hair: &Hairstyle, layout: PlyLayout, encoding: PlyEncoding) -> Result<Vec<u8>, String> {
    write(&strands_to_ply(hair, layout, encoding.into())?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::fixture;
    use proptest::prelude::*;

    /// USC `.data`, parsed here so this test does not depend on the USC reader.
    fn read_usc_data(bytes: &[u8]) -> Hairstyle {
        let mut r = ByteReader::new(bytes);
        let n = r.i32("strand count").unwrap();
        let mut hair = Hairstyle::new();
        for _ in 0..n {
            let k = r.i32("point count").unwrap() as usize;
            let mut v = Vec::new();
            r.f32s_into(3 * k, &mut v, "points").unwrap();
            hair.push_strand_iter(v.chunks_exact(3).map(|c| Vec3::new(c[0], c[1], c[2])));
        }
        assert_eq!(r.remaining(), 0);
        hair
    }

    fn bits(h: &Hairstyle) -> (Vec<usize>, Vec<[u32; 3]>) {
        let pts = h.points().iter().map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]).collect();
        (h.offsets().to_vec(), pts)
    }

    /// Elements compared by name, count and values (not by file offsets).
    fn same_content(a: &PlyData, b: &PlyData) {
        assert_eq!(a.comments, b.comments);
        assert_eq!(a.obj_info, b.obj_info);
        assert_eq!(a.elements.len(), b.elements.len());
        for (x, y) in a.elements.iter().zip(&b.elements) {
            assert_eq!((&x.name, x.count), (&y.name, y.count));
            assert_eq!(x.properties, y.properties, "element {}", x.name);
        }
    }

    const ALL_TYPES: &str = "ply\r\nformat ascii 1.0\r\ncomment hello world\r\nobj_info made by hand\r\n\
        element thing 2\r\nproperty char a\r\nproperty uchar b\r\nproperty short c\r\nproperty ushort d\r\n\
        property int e\r\nproperty uint f\r\nproperty float g\r\nproperty double h\r\n\
        property int8 i\r\nproperty uint8 j\r\nproperty int16 k\r\nproperty uint16 l\r\n\
        property int32 m\r\nproperty uint32 n\r\nproperty float32 o\r\nproperty float64 p\r\n\
        property list uint8 int32 q\r\nend_header\r\n\
        -128 255 -32768 65535 -2147483648 4294967295 0.1 0.1 -1 1 -2 2 -3 3 1.5 -2.5 3 7 8 -9\r\n\
        \r\n\
        127 0 32767 0 2147483647 0 -0 1e300 0 0 0 0 0 0 0 0 0\r\n";

    #[test]
    fn ascii_header_with_every_type_name_and_crlf() {
        let ply = parse(ALL_TYPES.as_bytes()).unwrap();
        assert_eq!(ply.encoding, Encoding::Ascii);
        assert_eq!(ply.comments, ["hello world"]);
        assert_eq!(ply.obj_info, ["made by hand"]);
        let e = ply.element("thing").unwrap();
        assert_eq!(e.count, 2);
        assert_eq!(e.properties.len(), 17);
        assert_eq!(e.scalar("a").unwrap(), &[-128.0, 127.0]);
        assert_eq!(e.scalar("f").unwrap(), &[4294967295.0, 0.0]);
        assert_eq!(e.scalar("g").unwrap()[0], 0.1f32 as f64, "float parsed as f32");
        assert_eq!(e.scalar("h").unwrap(), &[0.1, 1e300]);
        assert!(e.scalar("g").unwrap()[1].is_sign_negative());
        let q = e.list("q").unwrap();
        assert_eq!(q.row(0), &[7.0, 8.0, -9.0]);
        assert!(q.row(1).is_empty());
        let types: Vec<_> = e.properties.iter().map(|p| p.data.type_text()).collect();
        assert_eq!(types[..8], ["char", "uchar", "short", "ushort", "int", "uint", "float", "double"]);
        assert_eq!(types[8..16], types[..8]);
        assert_eq!(types[16], "list uchar int");
        // Row offsets point at the lines (the blank line is skipped).
        let second = ALL_TYPES.find("127 0 32767").unwrap() as u64;
        assert_eq!(e.row_offset(1), second);
    }

    #[test]
    fn general_data_round_trips_in_all_three_encodings() {
        let ascii = parse(ALL_TYPES.as_bytes()).unwrap();
        for encoding in [Encoding::Ascii, Encoding::BinaryLittleEndian, Encoding::BinaryBigEndian] {
            let mut data = ascii.clone();
            data.encoding = encoding;
            let bytes = write(&data).unwrap();
            let back = parse(&bytes).unwrap();
            assert_eq!(back.encoding, encoding);
            same_content(&data, &back);
        }
    }

    #[test]
    fn binary_big_endian_reads_known_bytes() {
        let mut b =
            b"ply\nformat binary_big_endian 1.0\nelement v 1\nproperty ushort a\nproperty float b\nend_header\n"
                .to_vec();
        b.extend_from_slice(&[0x01, 0x02]);
        b.extend_from_slice(&1.5f32.to_be_bytes());
        let ply = parse(&b).unwrap();
        assert_eq!(ply.element("v").unwrap().scalar("a").unwrap(), &[258.0]);
        assert_eq!(ply.element("v").unwrap().scalar("b").unwrap(), &[1.5]);
    }

    fn err(bytes: &[u8]) -> ParseError {
        parse(bytes).unwrap_err()
    }

    #[test]
    fn header_errors_name_the_line() {
        assert_eq!(err(b"").offset, 0);
        assert!(err(b"plyx\n").to_string().contains("ply"));
        let e = err(b"ply\nformat ascii 1.0\nelement v 1\n");
        assert!(e.expected.contains("end_header"), "{e}");
        let e = err(b"ply\nformat ascii 1.0\nelement v 1\nproperty half x\nend_header\n");
        assert_eq!(e.offset, 33);
        assert!(e.expected.contains("found `half`"), "{e}");
        let e = err(b"ply\nformat ascii 2.0\nend_header\n");
        assert_eq!(e.offset, 4);
        let e = err(b"ply\nformat ascii 1.0\nproperty float x\nend_header\n");
        assert!(e.expected.contains("element"), "{e}");
        let e = err(b"ply\nformat ascii 1.0\nelement v 1\nproperty list float int x\nend_header\n");
        assert!(e.expected.contains("integer list count"), "{e}");
        let e = err(b"ply\nformat ascii 1.0\nelement v -1\nend_header\n");
        assert_eq!(e.offset, 21);
        let e = err(b"ply\nformat ascii 1.0\nelemnt v 1\nend_header\n");
        assert!(e.expected.contains("found `elemnt`"), "{e}");
        assert!(err(b"ply\nend_header\n").expected.contains("format"));
    }

    #[test]
    fn ascii_errors_name_the_token() {
        let text = b"ply\nformat ascii 1.0\nelement v 2\nproperty float x\nproperty uchar c\nend_header\n1 2\n3 x\n";
        let e = err(text);
        assert_eq!(e.offset as usize, text.len() - 2, "{e}");
        assert!(e.to_string().contains("`c`") && e.to_string().contains("row 1"), "{e}");
        let text = b"ply\nformat ascii 1.0\nelement v 2\nproperty float x\nproperty uchar c\nend_header\n1 2\n3 256\n";
        assert!(err(text).expected.contains("uchar"));
        let text = b"ply\nformat ascii 1.0\nelement v 2\nproperty float x\nproperty uchar c\nend_header\n1 2\n3     \n";
        assert!(err(text).expected.contains("before the end of the line"));
        let text = b"ply\nformat ascii 1.0\nelement v 2\nproperty float x\nproperty uchar c\nend_header\n1 2\n3\n";
        assert!(err(text).expected.contains("only 6 bytes remain"), "too short for 2 rows");
        let text = b"ply\nformat ascii 1.0\nelement v 2\nproperty float x\nproperty uchar c\nend_header\n1 2 3\n3 4\n";
        let e = err(text);
        assert!(e.expected.contains("end of the line"), "{e}");
        let text = b"ply\nformat ascii 1.0\nelement v 1\nproperty float x\nend_header\n1\n2\n";
        assert!(err(text).what.contains("after the last element"));
        let text = b"ply\nformat ascii 1.0\nelement v 1\nproperty list char int i\nend_header\n-1 5\n";
        let e = err(text);
        assert!(e.expected.contains("non-negative list length"), "{e}");
        assert_eq!(e.offset as usize, text.len() - 5);
        let ok = b"ply\nformat ascii 1.0\nelement v 1\nproperty float x\nend_header\n1\n\n  \n";
        assert!(parse(ok).is_ok());
    }

    #[test]
    fn lying_counts_fail_before_allocating() {
        let e = err(b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000000000000\nproperty double x\nend_header\n");
        assert!(e.expected.contains("only 0 bytes remain"), "{e}");
        let e = err(b"ply\nformat ascii 1.0\nelement vertex 4000000000000000000\nproperty double x\nend_header\n1\n");
        assert!(e.what.contains("rows of element `vertex`"), "{e}");
        let mut b =
            b"ply\nformat binary_little_endian 1.0\nelement f 1\nproperty list uint int v\nend_header\n".to_vec();
        let start = b.len();
        b.extend_from_slice(&u32::MAX.to_le_bytes());
        let e = err(&b);
        assert_eq!(e.offset as usize, start + 4);
        assert!(e.what.contains("property `v`"), "{e}");
        // An element without properties and a huge count takes no time or memory.
        let ply = parse(b"ply\nformat binary_little_endian 1.0\nelement nothing 18446744073709551615\nend_header\n");
        assert_eq!(ply.unwrap().elements[0].count, usize::MAX);
    }

    #[test]
    fn truncated_binary_names_the_value() {
        let mut b = b"ply\nformat binary_little_endian 1.0\nelement v 2\nproperty float x\nproperty list uchar int i\nend_header\n".to_vec();
        let start = b.len();
        b.extend_from_slice(&1.0f32.to_le_bytes());
        b.push(2);
        b.extend_from_slice(&7i32.to_le_bytes());
        b.extend_from_slice(&8i32.to_le_bytes());
        b.extend_from_slice(&2.0f32.to_le_bytes());
        b.push(3);
        b.extend_from_slice(&7i32.to_le_bytes());
        let e = err(&b);
        assert_eq!(e.offset as usize, start + 13 + 4 + 1, "{e}");
        assert!(e.what.contains("row 1"), "{e}");
        b.extend_from_slice(&[0; 8]);
        let ply = parse(&b).unwrap();
        let v = ply.element("v").unwrap();
        assert_eq!(v.list("i").unwrap().row(1), &[7.0, 0.0, 0.0]);
        assert_eq!(v.row_offset(1), (start + 13) as u64);
        b.extend_from_slice(&[1, 2, 3]);
        assert!(err(&b).expected.contains("3 more bytes"));
    }

    #[test]
    fn writer_refuses_what_it_cannot_write() {
        let mut ply = PlyData::new(Encoding::Ascii);
        ply.elements.push(PlyElement::new("v", 2).with_scalar("x", ScalarType::F32, vec![1.0]));
        assert!(write(&ply).unwrap_err().contains("does not hold 2 rows"));
        ply.elements[0] = PlyElement::new("v", 1).with_scalar("x", ScalarType::U8, vec![300.0]);
        assert!(write(&ply).unwrap_err().contains("does not fit type uchar"));
        ply.elements[0] = PlyElement::new("v w", 0);
        assert!(write(&ply).is_err());
    }

    // ---- strands

    fn hairutil_ascii(nsegs: &[u32], vertices: usize) -> Vec<u8> {
        let mut s = format!(
            "ply\nformat ascii 1.0\nelement vertex {vertices}\nproperty float x\nproperty float y\nproperty float z\nelement strand {}\nproperty ushort nsegs\nend_header\n",
            nsegs.len()
        );
        for i in 0..vertices {
            s.push_str(&format!("{i} 0 0\n"));
        }
        for n in nsegs {
            s.push_str(&format!("{n}\n"));
        }
        s.into_bytes()
    }

    #[test]
    fn hairutil_counts_must_match_the_vertices() {
        let h = read_strands(&hairutil_ascii(&[1, 0, 2], 6)).unwrap();
        assert_eq!(h.strand_lengths().collect::<Vec<_>>(), [2, 1, 3]);
        assert_eq!(h.strand(2)[0].x, 3.0);
        let e = read_strands(&hairutil_ascii(&[1, 5], 6)).unwrap_err();
        assert!(e.what.contains("row 1"), "{e}");
        let e = read_strands(&hairutil_ascii(&[1, 1], 6)).unwrap_err();
        assert!(e.expected.contains("sum of nsegs"), "{e}");
    }

    fn lineset_ascii(vertices: usize, edges: &[[u32; 2]]) -> Vec<u8> {
        let mut s = format!(
            "ply\nformat ascii 1.0\nelement vertex {vertices}\nproperty double x\nproperty double y\nproperty double z\nelement edge {}\nproperty int vertex1\nproperty int vertex2\nend_header\n",
            edges.len()
        );
        for i in 0..vertices {
            s.push_str(&format!("{i} 0 0\n"));
        }
        for [a, b] in edges {
            s.push_str(&format!("{a} {b}\n"));
        }
        s.into_bytes()
    }

    fn xs(h: &Hairstyle) -> Vec<Vec<u32>> {
        h.strands().map(|s| s.iter().map(|p| p.x as u32).collect()).collect()
    }

    #[test]
    fn lineset_edges_chain_in_file_order() {
        let h = read_strands(&lineset_ascii(7, &[[0, 1], [1, 2], [3, 4], [4, 5], [5, 6]])).unwrap();
        assert_eq!(xs(&h), [vec![0, 1, 2], vec![3, 4, 5, 6]]);
        // Disjoint segments (HairStep's hair3D.ply) stay two-point strands.
        let h = read_strands(&lineset_ascii(4, &[[0, 1], [2, 3]])).unwrap();
        assert_eq!(xs(&h), [vec![0, 1], vec![2, 3]]);
        // A branch at vertex 1 starts a new strand with a copy of the branch vertex.
        let h = read_strands(&lineset_ascii(5, &[[0, 1], [1, 2], [1, 3], [3, 4]])).unwrap();
        assert_eq!(xs(&h), [vec![0, 1, 2], vec![1, 3, 4]]);
        let e = read_strands(&lineset_ascii(2, &[[0, 1], [1, 2]])).unwrap_err();
        assert!(e.expected.contains("index in 0..2 (found 2)"), "{e}");
        assert!(e.what.contains("row 1"), "{e}");
    }

    #[test]
    fn lineset_with_a_list_property_reads_paths() {
        let text = b"ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\n\
            element edge 3\nproperty list uchar int vertex_indices\nend_header\n\
            0 0 0\n1 0 0\n2 0 0\n3 0 0\n4 0 0\n2 0 1\n3 1 2 3\n2 3 4\n";
        let h = read_strands(text).unwrap();
        assert_eq!(xs(&h), [vec![0, 1, 2, 3, 4]]);
        let text = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n\
            element edge 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0\n";
        assert!(read_strands(text).unwrap_err().expected.contains("at least 2"));
    }

    #[test]
    fn no_strand_layout_is_an_error() {
        let text = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n";
        assert!(read_strands(text).unwrap_err().expected.contains("LineSet"));
        let text = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n0 0\n";
        assert!(read_strands(text).unwrap_err().expected.contains("`z`"));
    }

    #[test]
    fn layouts_refuse_strands_they_cannot_hold() {
        let one = Hairstyle::from_strands([vec![Vec3::ONE]]);
        let empty = Hairstyle::from_strands([Vec::<Vec3>::new()]);
        for enc in [PlyEncoding::Ascii, PlyEncoding::BinaryLittleEndian] {
            let e = write_strands(&one, PlyLayout::LineSet, enc).unwrap_err();
            assert!(e.contains("strand 0 has 1 points"), "{e}");
            assert!(write_strands(&empty, PlyLayout::LineSet, enc).is_err());
            assert!(write_strands(&empty, PlyLayout::Hairutil, enc).unwrap_err().contains("empty"));
            assert!(write_strands(&one, PlyLayout::Hairutil, enc).is_ok());
        }
    }

    #[test]
    fn hairutil_bangs_ascii_and_binary_equal_the_usc_data() {
        let (Some(a), Some(b), Some(d)) = (
            fixture("hairutil/Bangs_100_ascii.ply"),
            fixture("hairutil/Bangs_100_binary.ply"),
            fixture("hairutil/Bangs_100.data"),
        ) else {
            return;
        };
        let data = read_usc_data(&std::fs::read(d).unwrap());
        assert_eq!((data.num_strands(), data.num_points()), (100, 1165));
        for path in [a, b] {
            let bytes = std::fs::read(&path).unwrap();
            let ply = parse(&bytes).unwrap();
            assert_eq!(detect_layout(&ply), Some(PlyLayout::Hairutil));
            let vertex = ply.element("vertex").unwrap();
            assert!(vertex.scalar("red").is_some(), "colours are kept");
            assert_eq!(ply.element("edge").unwrap().count, 1065);
            let hair = strands_from_ply(&ply).unwrap();
            assert_eq!(bits(&hair), bits(&data), "{}", path.display());
        }
    }

    #[test]
    fn hairutil_curly_with_colours_reads() {
        let Some(path) = fixture("hairutil/Curly_100.ply") else { return };
        let hair = read_strands(&std::fs::read(path).unwrap()).unwrap();
        assert_eq!((hair.num_strands(), hair.num_points()), (100, 2528));
        assert!(hair.points().iter().all(|p| p.is_finite()));
        assert!(hair.strand_lengths().all(|n| n >= 2));
    }

    #[test]
    fn open3d_lineset_hair3d_reads() {
        let Some(path) = fixture("hairstep_example/hair3D.ply") else { return };
        let ply = parse(&std::fs::read(path).unwrap()).unwrap();
        assert_eq!(detect_layout(&ply), Some(PlyLayout::LineSet));
        let hair = strands_from_ply(&ply).unwrap();
        // HairStep writes every segment with its own two vertices, so nothing chains.
        assert_eq!((hair.num_strands(), hair.num_points()), (10_000, 20_000));
        assert!(hair.strand_lengths().all(|n| n == 2));
        let (lo, hi) = hair.bounds().unwrap();
        assert!(lo.cmpge(Vec3::new(-0.3, 1.3, -0.3)).all() && hi.cmple(Vec3::new(0.3, 2.1, 0.3)).all(), "{lo} {hi}");
        let seg = |s: &[Vec3]| s[1].distance(s[0]);
        let long = hair.strands().filter(|s| seg(s) > 0.02).count();
        assert_eq!(long, 0, "segments are at most a grower step long");
    }

    fn strand_strategy(min_points: usize) -> impl Strategy<Value = Hairstyle> {
        let coord = any::<u32>().prop_map(f32::from_bits).prop_filter("finite", |v| v.is_finite());
        let point = (coord.clone(), coord.clone(), coord).prop_map(|(x, y, z)| Vec3::new(x, y, z));
        let strand = prop::collection::vec(point, min_points..8);
        prop::collection::vec(strand, 0..6).prop_map(Hairstyle::from_strands)
    }

    fn round_trip(hair: &Hairstyle, layout: PlyLayout) {
        for enc in [PlyEncoding::Ascii, PlyEncoding::BinaryLittleEndian] {
            let bytes = write_strands(hair, layout, enc).unwrap();
            let ply = parse(&bytes).unwrap();
            assert_eq!(detect_layout(&ply), Some(layout));
            let back = strands_from_ply(&ply).unwrap();
            assert_eq!(bits(&back), bits(hair), "{layout:?} {enc:?}");
        }
    }

    proptest! {
        #[test]
        fn hairutil_round_trips_bit_identical(hair in strand_strategy(1)) {
            round_trip(&hair, PlyLayout::Hairutil);
        }

        #[test]
        fn lineset_round_trips_bit_identical(hair in strand_strategy(2)) {
            round_trip(&hair, PlyLayout::LineSet);
        }
    }
}
