//! Wavefront OBJ polylines: `v x y z` vertex lines and `l i j k …` line elements.
//!
//! Reading:
//! - indices are 1-based; negative indices count back from the last vertex defined so far
//!   (`-1` is the latest); `v/vt` corner syntax is accepted (the part after `/` is ignored);
//! - an index must refer to a vertex defined above its `l` line;
//! - an `l` line whose first vertex is the last vertex of the previous `l` line continues that
//!   strand, so edge-by-edge exports (`l 1 2`, `l 2 3`, … as Blender writes an edge mesh) come
//!   back as one strand;
//! - vertices used by no `l` line are ignored, and so are all other statements (`vt`, `vn`,
//!   `f`, `o`, `g`, comments…); extra numbers on a `v` line (w, colours) are ignored;
//! - `\` line continuation is not supported.
//!
//! Errors give the byte offset of the offending line and its 1-based line number.
//!
//! Writing: each strand's vertices, then one `l` line for it. Floats are written in Rust's
//! shortest round-trip form, so reading gives back the same f32 bits. An empty strand cannot be
//! written (an `l` line needs a vertex); a single-point strand is written as `l i`, which this
//! reader accepts although the OBJ specification asks for two vertices.

use std::fmt::Write as _;

use glam::Vec3;

use crate::bytes::ParseError;
use crate::Hairstyle;

/// Parses OBJ polylines.
pub fn read(bytes: &[u8]) -> Result<Hairstyle, ParseError> {
    let mut parser = Parser::default();
    let mut offset = 0usize;
    for (number, raw) in bytes.split(|&b| b == b'\n').enumerate() {
        let line = Line { offset, number: number + 1, text: raw.strip_suffix(b"\r").unwrap_or(raw) };
        parser.line(&line)?;
        offset += raw.len() + 1;
    }
    Ok(parser.finish())
}

/// One line of the file and where it is.
struct Line<'a> {
    offset: usize,
    number: usize,
    text: &'a [u8],
}

impl Line<'_> {
    fn error(&self, what: &str, expected: impl Into<String>) -> ParseError {
        ParseError::new(self.offset as u64, format!("{what} on line {}", self.number), expected)
    }
}

/// Reader state: vertices so far, finished strands and the strand being built.
#[derive(Default)]
struct Parser {
    vertices: Vec<Vec3>,
    hair: Hairstyle,
    /// Vertex indices of the strand being built (it may still continue).
    current: Vec<usize>,
}

impl Parser {
    fn line(&mut self, line: &Line<'_>) -> Result<(), ParseError> {
        let (keyword, rest) = split_keyword(line.text);
        match keyword {
            b"v" => self.vertex(line, rest),
            b"l" => self.polyline(line, rest),
            _ => Ok(()),
        }
    }

    fn vertex(&mut self, line: &Line<'_>, rest: &[u8]) -> Result<(), ParseError> {
        let text = std::str::from_utf8(rest).map_err(|_| line.error("vertex", "ASCII numbers"))?;
        let mut numbers = text.split_ascii_whitespace().map(str::parse::<f32>);
        let mut coord = [0.0f32; 3];
        for c in &mut coord {
            *c = match numbers.next() {
                Some(Ok(x)) => x,
                _ => return Err(line.error("vertex", format!("three numbers x y z after `v`, found {text:?}"))),
            };
        }
        self.vertices.push(Vec3::from_array(coord));
        Ok(())
    }

    fn polyline(&mut self, line: &Line<'_>, rest: &[u8]) -> Result<(), ParseError> {
        let text = std::str::from_utf8(rest).map_err(|_| line.error("line element", "ASCII indices"))?;
        let mut indices = Vec::new();
        for token in text.split_ascii_whitespace() {
            indices.push(self.resolve(line, token)?);
        }
        let Some(&first) = indices.first() else {
            return Err(line.error("line element", "at least one vertex index after `l`"));
        };
        if self.current.last() == Some(&first) {
            self.current.extend_from_slice(&indices[1..]);
        } else {
            self.flush();
            self.current = indices;
        }
        Ok(())
    }

    /// Turns one `l` token (`i`, `-i` or `i/t`) into a 0-based vertex index.
    fn resolve(&self, line: &Line<'_>, token: &str) -> Result<usize, ParseError> {
        let n = self.vertices.len();
        let head = token.split('/').next().unwrap_or(token);
        let expected = || format!("a vertex index in 1..={n} or -{n}..=-1 (vertices defined so far), found {token:?}");
        let i: i64 = head.parse().map_err(|_| line.error("vertex index", expected()))?;
        let index = if i > 0 { i - 1 } else { n as i64 + i };
        if i == 0 || index < 0 || index >= n as i64 {
            return Err(line.error("vertex index", expected()));
        }
        Ok(index as usize)
    }

    fn flush(&mut self) {
        if !self.current.is_empty() {
            let vertices = &self.vertices;
            self.hair.push_strand_iter(self.current.iter().map(|&i| vertices[i]));
            self.current.clear();
        }
    }

    fn finish(mut self) -> Hairstyle {
        self.flush();
        self.hair
    }
}

/// Splits a line into its first token and the rest.
fn split_keyword(text: &[u8]) -> (&[u8], &[u8]) {
    let start = text.iter().position(|b| !b.is_ascii_whitespace()).unwrap_or(text.len());
    let text = &text[start..];
    let end = text.iter().position(|b| b.is_ascii_whitespace()).unwrap_or(text.len());
    (&text[..end], &text[end..])
}

/// Encodes a hairstyle as OBJ polylines. Fails on empty strands.
pub fn write(hair: &Hairstyle) -> Result<Vec<u8>, String> {
    let mut out = String::with_capacity(40 * hair.num_points() + 16 * hair.num_strands());
    // Writing to a String cannot fail.
    let _ =
        writeln!(out, "# hairtool: {} strands, {} points (polylines, metres)", hair.num_strands(), hair.num_points());
    let mut next = 1usize;
    for (i, s) in hair.strands().enumerate() {
        if s.is_empty() {
            return Err(format!("store strand {i}: it has no points and an OBJ `l` line needs at least one vertex (drop empty strands first)"));
        }
        for p in s {
            let _ = writeln!(out, "v {} {} {}", p.x, p.y, p.z);
        }
        out.push('l');
        for k in next..next + s.len() {
            let _ = write!(out, " {k}");
        }
        out.push('\n');
        next += s.len();
    }
    Ok(out.into_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_corner_and_chained_indices() {
        let text =
            b"# c\nv 0 0 0\nv 1 0 0\nv 2 0 0 1.0\nvt 0 0\nl 1/1 2\r\nl 2 3\nv 9 9 9\nv 5 5 5\nl -1 -1\nf 1 2 3\n";
        let hair = read(text).unwrap();
        assert_eq!(hair.num_strands(), 2);
        assert_eq!(hair.strand(0), &[Vec3::ZERO, Vec3::X, Vec3::X * 2.0]);
        assert_eq!(hair.strand(1), &[Vec3::splat(5.0); 2]);
    }

    #[test]
    fn errors_name_the_line_offset() {
        let text = b"v 0 0 0\nv 1 0\n";
        let e = read(text).unwrap_err();
        assert_eq!(e.offset, 8);
        assert!(e.what.contains("line 2"), "{e}");
        let e = read(b"v 0 0 0\nl 1 2\n").unwrap_err();
        assert_eq!(e.offset, 8);
        assert!(e.expected.contains("1..=1"), "{e}");
        assert!(read(b"l 0\n").is_err());
    }

    #[test]
    fn writes_what_it_reads() {
        let hair = Hairstyle::from_strands([vec![Vec3::new(0.1, -0.0, 1e-40), Vec3::ONE], vec![Vec3::Y]]);
        let back = read(&write(&hair).unwrap()).unwrap();
        assert_eq!(back, hair);
        assert!(back.strand(0)[0].y.is_sign_negative());
        assert!(write(&Hairstyle::from_strands([Vec::<Vec3>::new()])).is_err());
    }
}
