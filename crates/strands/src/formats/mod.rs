//! Strand file formats: detection, reading and writing.
//!
//! | format | read | write | module |
//! |---|---|---|---|
//! | USC-HairSalon `.data` | yes | yes | [`usc`] |
//! | Cem Yuksel `.hair` (`"HAIR"`), lowercase `"hair"` variant, headerless `.hair` | yes | yes | [`cyhair`] |
//! | CT2Hair `.bin` | yes | yes | [`ct2hair`] |
//! | PLY polylines (hairutil `strand`/`nsegs`, Open3D LineSet `edge`), ascii + binary | yes | yes | [`ply`] |
//! | OBJ `v` + `l` | yes | yes | [`obj`] |
//! | DiffLocks `.npz` (`positions [N,P,3]`) | yes | yes | [`npz`] |
//! | USD `.usda` `BasisCurves` | no | yes | [`usda`] |
//! | Alembic `.abc` (Ogawa) `ICurves` groom, Unreal's `groom_*` attributes, cm, y up | no | yes | [`alembic`] |
//!
//! Every reader takes the whole file as bytes and reports problems as a
//! [`ParseError`] with the byte offset; [`read_strands`] attaches the
//! path. Every writer writes to a temporary file next to the target and renames it, so a killed
//! run never leaves a file that looks finished.

use std::io::Read;
use std::path::{Path, PathBuf};

use crate::bytes::ParseError;
use crate::Hairstyle;

pub mod alembic;
pub mod ct2hair;
pub mod cyhair;
pub mod npz;
pub mod obj;
pub mod ply;
pub mod usc;
pub mod usda;

/// A strand file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StrandFormat {
    /// USC-HairSalon `.data`.
    UscData,
    /// Cem Yuksel `.hair` with the `"HAIR"` signature.
    CyHair,
    /// Cem Yuksel layout with a lowercase `"hair"` signature, as some research code writes.
    CyHairLowercase,
    /// Headerless `.hair` of NeuralHDHair / MonoHair / DiffLocks.
    HeaderlessHair,
    /// CT2Hair `.bin`.
    Ct2HairBin,
    /// PLY polylines, either layout, ascii or binary.
    Ply,
    /// Wavefront OBJ `v` + `l`.
    Obj,
    /// DiffLocks `.npz`.
    Npz,
    /// USD ascii `BasisCurves` (write only).
    Usda,
    /// Alembic (Ogawa) `ICurves` groom for Unreal and Blender (write only).
    Alembic,
}

impl StrandFormat {
    /// A human-readable name, as printed by `hairtool info`.
    pub fn describe(self) -> &'static str {
        match self {
            Self::UscData => "USC-HairSalon .data",
            Self::CyHair => "Cem Yuksel .hair (\"HAIR\" signature)",
            Self::CyHairLowercase => "Cem Yuksel .hair (lowercase \"hair\" signature)",
            Self::HeaderlessHair => "headerless .hair (NeuralHDHair/MonoHair/DiffLocks)",
            Self::Ct2HairBin => "CT2Hair .bin",
            Self::Ply => "PLY polylines",
            Self::Obj => "OBJ polylines (v + l)",
            Self::Npz => "DiffLocks .npz",
            Self::Usda => "USD ascii BasisCurves",
            Self::Alembic => "Alembic (Ogawa) ICurves groom",
        }
    }

    /// The format a file of this extension is written in, if any.
    pub fn from_extension(path: &Path) -> Option<Self> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        Some(match ext.as_str() {
            "data" => Self::UscData,
            "hair" => Self::CyHair,
            "bin" => Self::Ct2HairBin,
            "ply" => Self::Ply,
            "obj" => Self::Obj,
            "npz" => Self::Npz,
            "usda" => Self::Usda,
            "abc" => Self::Alembic,
            _ => return None,
        })
    }
}

/// What to do with a strand that has a NaN or infinite coordinate.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum NonFinitePolicy {
    /// Fail with [`FormatError::NonFinite`] naming the strand (the default).
    #[default]
    Error,
    /// Drop such strands and count them in [`ReadReport::dropped_non_finite`].
    Drop,
}

/// Options for [`read_strands`].
#[derive(Debug, Clone, Default)]
pub struct ReadOptions {
    pub non_finite: NonFinitePolicy,
}

/// What a read found besides the strands.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReadReport {
    pub format: StrandFormat,
    /// Strands dropped under [`NonFinitePolicy::Drop`].
    pub dropped_non_finite: usize,
}

/// PLY layout when writing.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum PlyLayout {
    /// hairutil: vertices + element `strand` with `nsegs` (+ `edge`).
    #[default]
    Hairutil,
    /// Open3D LineSet: double vertices + `edge` list.
    LineSet,
}

/// PLY / file encoding when writing.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum PlyEncoding {
    #[default]
    BinaryLittleEndian,
    Ascii,
}

/// Options for [`write_strands`].
#[derive(Debug, Clone, Default)]
pub struct WriteOptions {
    /// Format to write; `None` means from the extension.
    pub format: Option<StrandFormat>,
    pub ply_layout: PlyLayout,
    pub ply_encoding: PlyEncoding,
}

/// Everything that can go wrong reading or writing a strand file. The path comes last; a cause
/// (`cause`) is printed in the message and is not also the error's `source`, so a chain of
/// messages says it once.
#[derive(Debug, thiserror::Error)]
pub enum FormatError {
    /// The bytes do not follow the format.
    #[error("{format:?} file is malformed: {cause}, in {path}")]
    Malformed { format: StrandFormat, cause: ParseError, path: PathBuf },
    /// Neither magic bytes nor extension say which format this is.
    #[error("unknown strand format ({reason}); supported: .data .hair .bin .ply .obj .npz, in {path}")]
    Unknown { reason: String, path: PathBuf },
    /// A coordinate is NaN or infinite: read with [`NonFinitePolicy::Drop`] to drop such strands.
    #[error("strand {strand} has a non-finite coordinate at point {point}, in {path}")]
    NonFinite { strand: usize, point: usize, path: PathBuf },
    /// The format cannot be written (or read), or cannot hold this hairstyle.
    #[error("{format:?} cannot {what}, in {path}")]
    Unsupported { format: StrandFormat, what: String, path: PathBuf },
    #[error("{action} failed: {cause}, in {path}")]
    Io { action: &'static str, cause: std::io::Error, path: PathBuf },
}

/// The first four bytes of a zip archive (a local file header, or the end record of an empty
/// archive): the signature of an `.npz`.
fn is_zip_magic(magic: &[u8]) -> bool {
    magic == b"PK\x03\x04" || magic == b"PK\x05\x06"
}

/// Guesses the format from the first bytes and the extension.
///
/// Signatures win over extensions: `ply`, a zip (`PK\x03\x04`, `PK\x05\x06`), `#usda`, `Ogawa`,
/// `HAIR` (cyHair) and `hair` (the same 128-byte header with a lowercase signature, as
/// NeuralHDHair's `result.hair` has). A `.hair` without either signature is the headerless
/// NeuralHDHair / MonoHair / DiffLocks layout; `.data`, `.bin` and `.obj` carry no signature
/// and go by their extension.
pub fn detect(bytes: &[u8], path: &Path) -> Result<StrandFormat, FormatError> {
    let magic = bytes.get(..4).unwrap_or(bytes);
    let by_ext = StrandFormat::from_extension(path);
    if magic.starts_with(b"ply") {
        return Ok(StrandFormat::Ply);
    }
    if is_zip_magic(magic) {
        return Ok(StrandFormat::Npz);
    }
    if bytes.starts_with(b"#usda") {
        return Ok(StrandFormat::Usda);
    }
    if bytes.starts_with(b"Ogawa") {
        return Ok(StrandFormat::Alembic);
    }
    if magic == b"HAIR" {
        return Ok(StrandFormat::CyHair);
    }
    if magic == b"hair" {
        return Ok(StrandFormat::CyHairLowercase);
    }
    match by_ext {
        Some(StrandFormat::CyHair) => Ok(StrandFormat::HeaderlessHair),
        Some(f) => Ok(f),
        None => Err(FormatError::Unknown {
            reason: format!(
                "extension {:?} not recognised and first bytes {:02x?} match no signature",
                path.extension().map(|e| e.to_string_lossy().into_owned()).unwrap_or_default(),
                magic
            ),
            path: path.to_path_buf(),
        }),
    }
}

/// Reads a strand file of any supported format, detected from its bytes and extension.
pub fn read_strands(path: &Path, opts: &ReadOptions) -> Result<(Hairstyle, ReadReport), FormatError> {
    // A zip archive is first tried as DiffLocks writes it, its array read straight from the
    // file (`npz::read_file`); any other file, and any archive that path declines, is read
    // whole and parsed from its bytes. Only regular files, asked before opening: a pipe's
    // writer, once met by an open or a read, would be gone for the second read.
    let regular = std::fs::metadata(path).is_ok_and(|m| m.is_file());
    if let Some(mut file) = regular.then(|| std::fs::File::open(path).ok()).flatten() {
        let mut magic = [0u8; 4];
        if file.read_exact(&mut magic).is_ok() && is_zip_magic(&magic) {
            if let Some(hair) = npz::read_file(&mut file) {
                let (hair, dropped_non_finite) = apply_non_finite(hair, opts.non_finite, path)?;
                return Ok((hair, ReadReport { format: StrandFormat::Npz, dropped_non_finite }));
            }
        }
    }
    let bytes = std::fs::read(path).map_err(|cause| FormatError::Io {
        action: "reading strands",
        cause,
        path: path.to_path_buf(),
    })?;
    read_strands_from_bytes(&bytes, path, opts)
}

/// Like [`read_strands`] on bytes already in memory; `path` names the file in messages and
/// gives the extension.
pub fn read_strands_from_bytes(
    bytes: &[u8],
    path: &Path,
    opts: &ReadOptions,
) -> Result<(Hairstyle, ReadReport), FormatError> {
    let format = detect(bytes, path)?;
    let malformed = |cause: ParseError| FormatError::Malformed { format, cause, path: path.to_path_buf() };
    let hair = match format {
        StrandFormat::UscData => usc::read(bytes).map_err(malformed)?,
        StrandFormat::CyHair | StrandFormat::CyHairLowercase => cyhair::read(bytes).map_err(malformed)?,
        StrandFormat::HeaderlessHair => cyhair::read_headerless(bytes).map_err(malformed)?,
        StrandFormat::Ct2HairBin => ct2hair::read(bytes).map_err(malformed)?,
        StrandFormat::Ply => ply::read_strands(bytes).map_err(malformed)?,
        StrandFormat::Obj => obj::read(bytes).map_err(malformed)?,
        StrandFormat::Npz => npz::read(bytes).map_err(malformed)?,
        StrandFormat::Usda => {
            return Err(FormatError::Unsupported {
                format,
                what: "be read (USD is an export format here)".into(),
                path: path.to_path_buf(),
            })
        }
        StrandFormat::Alembic => {
            return Err(FormatError::Unsupported {
                format,
                what: "be read (Alembic is an export format here)".into(),
                path: path.to_path_buf(),
            })
        }
    };
    let (hair, dropped_non_finite) = apply_non_finite(hair, opts.non_finite, path)?;
    Ok((hair, ReadReport { format, dropped_non_finite }))
}

fn apply_non_finite(
    mut hair: Hairstyle,
    policy: NonFinitePolicy,
    path: &Path,
) -> Result<(Hairstyle, usize), FormatError> {
    let bad = |s: &[glam::Vec3]| s.iter().position(|p| !p.is_finite());
    match policy {
        NonFinitePolicy::Error => {
            for (i, s) in hair.strands().enumerate() {
                if let Some(point) = bad(s) {
                    return Err(FormatError::NonFinite { strand: i, point, path: path.to_path_buf() });
                }
            }
            Ok((hair, 0))
        }
        NonFinitePolicy::Drop => {
            let before = hair.num_strands();
            hair.par_retain_strands(|_, s| bad(s).is_none());
            let dropped = before - hair.num_strands();
            Ok((hair, dropped))
        }
    }
}

/// Encodes a hairstyle in `format` as bytes.
pub fn encode_strands(hair: &Hairstyle, format: StrandFormat, opts: &WriteOptions) -> Result<Vec<u8>, String> {
    match format {
        StrandFormat::UscData => usc::write(hair),
        StrandFormat::CyHair => cyhair::write(hair, b"HAIR"),
        StrandFormat::CyHairLowercase => cyhair::write(hair, b"hair"),
        StrandFormat::HeaderlessHair => cyhair::write_headerless(hair),
        StrandFormat::Ct2HairBin => ct2hair::write(hair),
        StrandFormat::Ply => ply::write_strands(hair, opts.ply_layout, opts.ply_encoding),
        StrandFormat::Obj => obj::write(hair),
        StrandFormat::Npz => npz::write(hair),
        StrandFormat::Usda => usda::write(hair),
        StrandFormat::Alembic => alembic::write(hair),
    }
}

/// Writes a hairstyle atomically (temporary file + rename). The format comes from
/// `opts.format` or the extension.
pub fn write_strands(path: &Path, hair: &Hairstyle, opts: &WriteOptions) -> Result<StrandFormat, FormatError> {
    let format = match opts.format.or_else(|| StrandFormat::from_extension(path)) {
        Some(f) => f,
        None => {
            return Err(FormatError::Unknown {
                reason: "cannot tell the output format from the extension".into(),
                path: path.to_path_buf(),
            })
        }
    };
    let bytes = encode_strands(hair, format, opts).map_err(|what| FormatError::Unsupported {
        format,
        what,
        path: path.to_path_buf(),
    })?;
    crate::atomic::write_atomic(path, &bytes).map_err(|cause| FormatError::Io {
        action: "writing strands",
        cause,
        path: path.to_path_buf(),
    })?;
    Ok(format)
}
