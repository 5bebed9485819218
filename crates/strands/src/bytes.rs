//! A bounds-checked little-endian reader over a byte slice that knows its offset, so that
//! every parse error can name the byte where the file stopped making sense.

use std::fmt;

use glam::Vec3;

/// A parse error without a path: the byte offset, what was being read and what was expected.
/// [`crate::formats`] attaches the file path when it turns this into a [`crate::FormatError`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseError {
    /// Byte offset in the file where the problem is.
    pub offset: u64,
    /// What was being read, e.g. `"point count of strand 12"`.
    pub what: String,
    /// What the reader expected there, e.g. `"4 bytes, file ends at byte 5000"`.
    pub expected: String,
}

impl ParseError {
    pub fn new(offset: u64, what: impl Into<String>, expected: impl Into<String>) -> Self {
        Self { offset, what: what.into(), expected: expected.into() }
    }

    /// Appends context to `what` (`"point count"` → `"point count of strand 12"`), so hot loops
    /// format their messages only when something fails.
    pub fn of(mut self, context: impl fmt::Display) -> Self {
        self.what = format!("{} {context}", self.what);
        self
    }
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "bad {} at byte {}: expected {}", self.what, self.offset, self.expected)
    }
}

impl std::error::Error for ParseError {}

/// Reads little-endian values from a slice, never past its end.
#[derive(Debug, Clone)]
pub struct ByteReader<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> ByteReader<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        Self { data, pos: 0 }
    }

    /// Current byte offset.
    pub fn offset(&self) -> usize {
        self.pos
    }

    /// Bytes left after the current offset.
    pub fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    /// Total length of the underlying data.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Moves to an absolute offset (clamped errors if past the end).
    pub fn seek(&mut self, offset: usize, what: &str) -> Result<(), ParseError> {
        if offset > self.data.len() {
            return Err(ParseError::new(
                offset as u64,
                what,
                format!("an offset within the file, which ends at byte {}", self.data.len()),
            ));
        }
        self.pos = offset;
        Ok(())
    }

    /// Takes `n` bytes, or fails naming `what` and the offset.
    pub fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], ParseError> {
        if n > self.remaining() {
            return Err(ParseError::new(
                self.pos as u64,
                what,
                format!("{n} bytes, but the file ends at byte {}", self.data.len()),
            ));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    /// Fails unless at least `count * item_bytes` bytes remain: call this before allocating
    /// `count` items read from a header, so a lying count never allocates more than the file
    /// can hold.
    pub fn require(&self, count: u64, item_bytes: u64, what: &str) -> Result<(), ParseError> {
        let need = count.checked_mul(item_bytes);
        match need {
            Some(n) if n <= self.remaining() as u64 => Ok(()),
            _ => Err(ParseError::new(
                self.pos as u64,
                what,
                format!(
                    "{count} items of {item_bytes} bytes, but only {} bytes remain (file ends at byte {})",
                    self.remaining(),
                    self.data.len()
                ),
            )),
        }
    }

    /// Reads an `i32` count of items that each take at least `min_item_bytes` in the rest of
    /// the file. Fails, naming the count's own offset, when the count is negative or the file
    /// is too short to hold that many items: the result is safe to allocate from.
    pub fn i32_count(&mut self, min_item_bytes: u64, what: &str) -> Result<usize, ParseError> {
        let at = self.pos;
        let n = self.i32(what)?;
        if n < 0 {
            return Err(ParseError::new(at as u64, what, format!("a count >= 0, found {n}")));
        }
        self.count_fits(at, n as u64, min_item_bytes, what)
    }

    /// Like [`Self::i32_count`] for an unsigned 32-bit count.
    pub fn u32_count(&mut self, min_item_bytes: u64, what: &str) -> Result<usize, ParseError> {
        let at = self.pos;
        let n = self.u32(what)?;
        self.count_fits(at, u64::from(n), min_item_bytes, what)
    }

    /// Checks that `count` items of `item_bytes` fit in the rest of the file; errors name
    /// `count_at`, the offset where the count was read.
    fn count_fits(&self, count_at: usize, count: u64, item_bytes: u64, what: &str) -> Result<usize, ParseError> {
        self.require(count, item_bytes, what).map_err(|e| ParseError { offset: count_at as u64, ..e })?;
        usize::try_from(count).map_err(|_| ParseError::new(count_at as u64, what, "a count that fits in memory"))
    }

    /// Reads `n` records of `stride` bytes each and yields the first three little-endian f32
    /// of every record as a point (`stride == 12` for packed xyz).
    pub fn vec3s(
        &mut self,
        n: usize,
        stride: usize,
        what: &str,
    ) -> Result<impl ExactSizeIterator<Item = Vec3> + 'a, ParseError> {
        debug_assert!(stride >= 12, "a record must hold three f32");
        let bytes = n
            .checked_mul(stride)
            .ok_or_else(|| ParseError::new(self.pos as u64, what, "a count that fits in memory"))?;
        let b = self.take(bytes, what)?;
        Ok(b.chunks_exact(stride).map(|c| {
            let f = |i: usize| f32::from_le_bytes([c[i], c[i + 1], c[i + 2], c[i + 3]]);
            Vec3::new(f(0), f(4), f(8))
        }))
    }

    /// Fails unless the whole input has been consumed (for formats without trailing data).
    pub fn expect_end(&self, what: &str) -> Result<(), ParseError> {
        if self.remaining() == 0 {
            Ok(())
        } else {
            Err(ParseError::new(
                self.pos as u64,
                what,
                format!("the end of the file, but {} more bytes follow", self.remaining()),
            ))
        }
    }

    pub fn u8(&mut self, what: &str) -> Result<u8, ParseError> {
        Ok(self.take(1, what)?[0])
    }

    pub fn u16(&mut self, what: &str) -> Result<u16, ParseError> {
        let b = self.take(2, what)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    pub fn u32(&mut self, what: &str) -> Result<u32, ParseError> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    pub fn i32(&mut self, what: &str) -> Result<i32, ParseError> {
        let b = self.take(4, what)?;
        Ok(i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    pub fn f32(&mut self, what: &str) -> Result<f32, ParseError> {
        let b = self.take(4, what)?;
        Ok(f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    pub fn f64(&mut self, what: &str) -> Result<f64, ParseError> {
        let b = self.take(8, what)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(f64::from_le_bytes(a))
    }

    /// Reads `n` little-endian f32 values into `out` (appending).
    pub fn f32s_into(&mut self, n: usize, out: &mut Vec<f32>, what: &str) -> Result<(), ParseError> {
        let bytes =
            n.checked_mul(4).ok_or_else(|| ParseError::new(self.pos as u64, what, "a count that fits in memory"))?;
        let b = self.take(bytes, what)?;
        out.extend(b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_and_refuses_past_the_end() {
        let data = [1u8, 0, 0, 0, 2];
        let mut r = ByteReader::new(&data);
        assert_eq!(r.u32("count").unwrap(), 1);
        let e = r.u32("value").unwrap_err();
        assert_eq!(e.offset, 4);
        assert!(e.to_string().contains("file ends at byte 5"), "{e}");
        assert!(r.require(u64::MAX, 12, "points").is_err());
        assert!(r.require(1, 1, "one byte").is_ok());
    }
}
