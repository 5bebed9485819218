//! HairStep's camera file `param.npy` → [`Camera`].
//!
//! HairStep (`scripts/opt_cam.py`, `lib/util/opt_lmk.py`) fits an orthographic camera to the
//! 2D facial landmarks of a portrait and saves it with `np.save(path, dict)`: an `.npy` whose
//! array is a 0-d `object` array holding a pickled dict
//!
//! ```text
//! {'ortho_ratio': 0.2, 'scale': array([362.77], float32),
//!  'center': array([[x], [y], [z]], float32), 'R': array(3×3, float32)}
//! ```
//!
//! [`load_param`] reads it with a small, bounded pickle reader that knows exactly the opcodes
//! such files use (protocols 2–5: numpy 1.x `numpy.core.multiarray._reconstruct` + `BUILD`
//! state, numpy 2.x `numpy._core`, protocol-5 `_frombuffer`, numpy scalars, protocol-2
//! `_codecs.encode` bytes) and refuses every other global, so a hostile file is an error
//! message, never code execution, a panic or an unbounded allocation.
//!
//! # The calibration (verified on the fixture)
//!
//! HairStep's `load_calib` (`scripts/recon3D.py`) builds, for a world point `p` (metres, the
//! USC bust frame),
//!
//! ```text
//! q  = R·(p − center)                                  extrinsic [R | −R·center]
//! uv = diag(s, −s)·q.xy / (calib_size/2),  s = scale/ortho_ratio,  calib_size = 1024
//! ```
//!
//! and samples its 512² input maps at `uv ∈ [−1, 1]` (`grid_sample`, `align_corners=True`).
//! [`HairStepParam::camera`] is that map through
//! [`Camera::from_pifu_orthographic`] with `calib_size =` [`HAIRSTEP_CALIB_SIZE`] (1024):
//! `pixels_per_metre = scale/ortho_ratio · image_size/1024` (≈ 907 px/m at 512² for the
//! fixture), principal point at the image centre. `R` is used **as stored**: HairStep
//! optimises its nine entries freely, so it is in general *not* a rotation (the fixture's has
//! singular values 1.02, 0.37, 0.13), and HairStep's own network and reconstruction used it
//! unchanged; orthonormalising it would move every projected point. The camera is then an
//! affine (not rigid) orthographic camera: image positions are exact, depth is camera-space z
//! of that affine map (ordering along a ray is still correct, its unit is not metres).
//!
//! Oracle (tests/hairstep.rs): HairStep's reconstructed mesh `hairstep_example/mesh.obj`
//! is cut off exactly where its projection leaves the image at u = 0 and v = 0 (HairStep
//! zeroes occupancy outside `uv ∈ [−1, 1]`): with calib_size 1024 and `R` as stored the
//! mesh's projection starts at (−0.4, −0.5) px, within one voxel of the border, while
//! calib_size 512 puts that cut at −257 px and an orthonormalised `R` at −142 px.
//! (SPEC §1 reads "size = the loaded image size, 512 in the example"; HairStep's code and this
//! oracle both say 1024 for 512² images.)
//! The remaining sub-pixel difference: `align_corners=True` maps uv = ±1 to the *centres*
//! of the border pixels, i.e. a scale of (size − 1)/size of ours (0.2 %, ≤ 0.5 px at the
//! border), not reproduced.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::{Mat3, Vec3};
use hairtool_render::camera::CameraFile;
use hairtool_render::{Camera, RenderError};

/// The PIFu `loadSize` HairStep computes its calibration at (`load_calib(…, loadSize=1024)`,
/// `OptLandmark.rendering_load_zize = 1024`), whatever the size of its images (512²).
pub const HAIRSTEP_CALIB_SIZE: u32 = 1024;

/// The size of HairStep's input and output maps (strand map, mask, resized photo).
pub const HAIRSTEP_IMAGE_SIZE: u32 = 512;

/// Largest `param.npy` accepted (the real ones are about 550 bytes).
pub const MAX_PARAM_FILE_BYTES: u64 = 1 << 20;

/// HairStep's fitted orthographic camera, as stored in `param.npy`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HairStepParam {
    /// PIFu's `ortho_ratio` (0.2 in HairStep).
    pub ortho_ratio: f32,
    /// PIFu's `scale` (HairStep stores a one-element array).
    pub scale: f32,
    /// The world point (metres, bust frame) at the image centre: `center` (3×1).
    pub center: Vec3,
    /// HairStep's `R`, applied as `rotation * v` (the stored row-major matrix). Not
    /// necessarily orthonormal; see the module documentation.
    pub rotation: Mat3,
}

/// Errors of this module. Messages name the file last.
#[derive(Debug, thiserror::Error)]
pub enum HairStepError {
    /// The file could not be read.
    #[error("reading HairStep camera parameters {path:?}")]
    Io {
        #[source]
        source: std::io::Error,
        path: PathBuf,
    },

    /// The bytes are not a HairStep `param.npy` (an `.npy` holding a pickled dict of numpy
    /// arrays): truncated, corrupt, or another kind of file. The offset is in bytes from the
    /// start of the file.
    #[error("not a HairStep param.npy: {message} (at byte {offset}) in {path:?}")]
    Format { message: String, offset: usize, path: PathBuf },

    /// The dict lacks a key or holds a value of the wrong kind (e.g. `R` that is not 3×3).
    #[error("HairStep param.npy: {message} in {path:?}")]
    Value { message: String, path: PathBuf },

    /// The parameters do not make a valid camera (zero scale, singular `R`, …).
    #[error("HairStep camera parameters do not make a camera")]
    Camera {
        #[source]
        source: RenderError,
    },
}

/// Reads HairStep's `param.npy` (also accepted: the same pickle without the `.npy` header).
pub fn load_param(path: &Path) -> Result<HairStepParam, HairStepError> {
    let io = |source| HairStepError::Io { source, path: path.to_owned() };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::new();
    use std::io::Read;
    file.take(MAX_PARAM_FILE_BYTES + 1).read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() as u64 > MAX_PARAM_FILE_BYTES {
        return Err(HairStepError::Format {
            message: format!("file is larger than {MAX_PARAM_FILE_BYTES} bytes; a param.npy is about 550 bytes"),
            offset: MAX_PARAM_FILE_BYTES as usize,
            path: path.to_owned(),
        });
    }
    HairStepParam::from_npy_bytes(&bytes, path)
}

/// The camera JSON document ([`CameraFile`], see `hairtool_render::camera`) of HairStep's
/// camera for a square image of `image_size` pixels, for writing with `serde_json`.
pub fn camera_file_from_param(param: &HairStepParam, image_size: u32) -> Result<CameraFile, HairStepError> {
    Ok(param.camera(image_size)?.to_file())
}

impl HairStepParam {
    /// Parses the bytes of a `param.npy`; `path` names the file in messages.
    pub fn from_npy_bytes(bytes: &[u8], path: &Path) -> Result<Self, HairStepError> {
        let format_err =
            |e: PickleError| HairStepError::Format { message: e.message, offset: e.offset, path: path.to_owned() };
        let pickle_start =
            if bytes.first() == Some(&0x80) { 0 } else { npy_payload_start(bytes).map_err(format_err)? };
        let value = Unpickler::new(bytes, pickle_start).run().map_err(format_err)?;
        Self::from_value(value).map_err(|message| HairStepError::Value { message, path: path.to_owned() })
    }

    fn from_value(value: Value) -> Result<Self, String> {
        // np.save(dict) stores a 0-d object array; a plain pickled dict is accepted too.
        let dict = match value {
            Value::Dict(d) => d,
            Value::Array(Array { data: ArrayData::Objects(mut items), .. }) if items.len() == 1 => match items.pop() {
                Some(Value::Dict(d)) => d,
                _ => return Err("the object array does not hold a dict".into()),
            },
            other => {
                return Err(format!("expected a dict (or a 0-d object array holding one), found {}", other.kind()))
            }
        };
        let mut map: HashMap<String, Value> = HashMap::new();
        for (k, v) in dict {
            if let Value::Str(k) = k {
                map.insert(k, v);
            }
        }
        let mut numbers = |key: &str, expected: usize, shape_hint: &str| -> Result<Vec<f64>, String> {
            let v = map.remove(key).ok_or_else(|| {
                let mut keys: Vec<&String> = map.keys().collect();
                keys.sort();
                format!("key '{key}' is missing (keys: {keys:?})")
            })?;
            let (values, shape) =
                v.numbers().ok_or_else(|| format!("'{key}' should be numeric, found {}", v.kind()))?;
            if values.len() != expected {
                return Err(format!("'{key}' should hold {expected} numbers ({shape_hint}), found shape {shape:?}"));
            }
            if let Some(bad) = values.iter().find(|x| !x.is_finite()) {
                return Err(format!("'{key}' holds a non-finite value {bad}"));
            }
            Ok(values)
        };
        let ortho_ratio = numbers("ortho_ratio", 1, "a number")?[0];
        let scale = numbers("scale", 1, "a number or 1-element array")?[0];
        let c = numbers("center", 3, "3×1")?;
        let r = numbers("R", 9, "3×3")?;
        if ortho_ratio <= 0.0 || scale <= 0.0 {
            return Err(format!("'ortho_ratio' ({ortho_ratio}) and 'scale' ({scale}) must be positive"));
        }
        let rows: [f32; 9] = std::array::from_fn(|i| r[i] as f32);
        Ok(Self {
            ortho_ratio: ortho_ratio as f32,
            scale: scale as f32,
            center: Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32),
            // glam is column-major: the stored rows become the columns of the transpose.
            rotation: Mat3::from_cols_array(&rows).transpose(),
        })
    }

    /// HairStep's camera for a square image of `image_size` pixels (512 for HairStep's own
    /// maps), with HairStep's calibration size [`HAIRSTEP_CALIB_SIZE`]. See the module
    /// documentation.
    pub fn camera(&self, image_size: u32) -> Result<Camera, HairStepError> {
        self.camera_with_calib_size(HAIRSTEP_CALIB_SIZE, image_size)
    }

    /// Like [`HairStepParam::camera`] for a PIFu calibration made at another `loadSize`.
    pub fn camera_with_calib_size(&self, calib_size: u32, image_size: u32) -> Result<Camera, HairStepError> {
        Camera::from_pifu_orthographic(self.rotation, self.center, self.scale, self.ortho_ratio, calib_size, image_size)
            .map_err(|source| HairStepError::Camera { source })
    }

    /// `‖R·Rᵀ − I‖` (Frobenius): 0 for a rotation. HairStep's landmark fit does not keep `R`
    /// orthonormal (the fixture's: 1.31).
    pub fn orthonormality_error(&self) -> f32 {
        let m = self.rotation * self.rotation.transpose() - Mat3::IDENTITY;
        m.to_cols_array().iter().map(|x| x * x).sum::<f32>().sqrt()
    }
}

// ---------------------------------------------------------------------------------------
// .npy header

const NPY_MAGIC: &[u8] = b"\x93NUMPY";

/// The offset of the pickle after an `.npy` header whose dtype is `object` (`|O`).
fn npy_payload_start(bytes: &[u8]) -> Result<usize, PickleError> {
    let err = |offset: usize, message: String| PickleError { offset, message };
    if bytes.len() < 10 || &bytes[..6] != NPY_MAGIC {
        return Err(err(
            0,
            format!(
                "expected the .npy magic \\x93NUMPY or a pickle (\\x80), found {:02x?}",
                &bytes[..bytes.len().min(6)]
            ),
        ));
    }
    let major = bytes[6];
    let (header_len, header_start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10usize),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err(err(bytes.len(), "truncated .npy header".into()));
            }
            (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12)
        }
        v => return Err(err(6, format!("unsupported .npy version {v}.{} (expected 1, 2 or 3)", bytes[7]))),
    };
    let end = header_start
        .checked_add(header_len)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| err(bytes.len(), format!("truncated .npy header: it declares {header_len} bytes")))?;
    let header = String::from_utf8_lossy(&bytes[header_start..end]);
    let compact: String = header.chars().filter(|c| !c.is_whitespace()).collect();
    if !(compact.contains("'descr':'|O'") || compact.contains("\"descr\":\"|O\"")) {
        return Err(err(
            header_start,
            format!("expected an object array (descr '|O') holding a pickled dict, header is {}", header.trim()),
        ));
    }
    if end >= bytes.len() {
        return Err(err(end, "the .npy file ends after its header (no pickle)".into()));
    }
    Ok(end)
}

// ---------------------------------------------------------------------------------------
// A bounded pickle reader for numpy arrays in dicts.

/// Most bytes (approximately) one file may make the reader copy through the memo (`BINPUT`,
/// `BINGET`, `DUP`): a few kilobytes for a real file.
const MAX_COPIED_BYTES: usize = 16 << 20;
/// Deepest nesting of containers accepted.
const MAX_DEPTH: usize = 32;
/// Largest memo index accepted.
const MAX_MEMO: usize = 1 << 16;
/// Most array dimensions accepted.
const MAX_NDIM: usize = 8;

#[derive(Debug)]
struct PickleError {
    offset: usize,
    message: String,
}

/// The callables the reader knows; any other `GLOBAL` is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Global {
    /// `numpy.core.multiarray._reconstruct` (numpy 2: `numpy._core.multiarray`).
    Reconstruct,
    /// `numpy.ndarray` (the subtype argument of `_reconstruct`).
    Ndarray,
    /// `numpy.dtype`.
    Dtype,
    /// `numpy.core.multiarray.scalar`: a numpy scalar from a dtype and its bytes.
    Scalar,
    /// `numpy.core.numeric._frombuffer` (protocol 5).
    FromBuffer,
    /// `_codecs.encode` (protocol 2 writes bytes as `encode(str, 'latin1')`).
    CodecsEncode,
}

impl Global {
    fn resolve(module: &str, name: &str) -> Option<Self> {
        let numpy_core = |m: &str, sub: &str| m == format!("numpy.core.{sub}") || m == format!("numpy._core.{sub}");
        Some(match (module, name) {
            (m, "_reconstruct") if numpy_core(m, "multiarray") => Global::Reconstruct,
            (m, "scalar") if numpy_core(m, "multiarray") => Global::Scalar,
            (m, "_frombuffer") if numpy_core(m, "numeric") => Global::FromBuffer,
            ("numpy", "ndarray") => Global::Ndarray,
            ("numpy", "dtype") => Global::Dtype,
            ("_codecs", "encode") => Global::CodecsEncode,
            _ => return None,
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum DtypeKind {
    Float,
    Int,
    Uint,
    Bool,
    Object,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Dtype {
    kind: DtypeKind,
    size: usize,
    big_endian: bool,
}

impl Dtype {
    /// Parses numpy's `dtype(...)` argument: `f4`, `<f8`, `O8`, `i8`, `u1`, `b1`, `?`.
    fn parse(spec: &str) -> Option<Self> {
        let (big_endian, rest) = match spec.as_bytes().first()? {
            b'<' | b'=' | b'|' => (false, &spec[1..]),
            b'>' => (true, &spec[1..]),
            _ => (false, spec),
        };
        if rest == "?" {
            return Some(Self { kind: DtypeKind::Bool, size: 1, big_endian });
        }
        let mut chars = rest.chars();
        let kind = match chars.next()? {
            'f' => DtypeKind::Float,
            'i' => DtypeKind::Int,
            'u' => DtypeKind::Uint,
            'b' => DtypeKind::Bool,
            'O' => DtypeKind::Object,
            _ => return None,
        };
        let size: usize = chars.as_str().parse().ok()?;
        let ok = match kind {
            DtypeKind::Float => matches!(size, 4 | 8),
            DtypeKind::Int | DtypeKind::Uint => matches!(size, 1 | 2 | 4 | 8),
            DtypeKind::Bool => size == 1,
            DtypeKind::Object => size == 8 || size == 4,
        };
        ok.then_some(Self { kind, size, big_endian })
    }

    /// Decodes one element.
    fn decode(&self, b: &[u8]) -> f64 {
        macro_rules! num {
            ($t:ty) => {{
                let mut a = [0u8; std::mem::size_of::<$t>()];
                a.copy_from_slice(b);
                if self.big_endian {
                    <$t>::from_be_bytes(a) as f64
                } else {
                    <$t>::from_le_bytes(a) as f64
                }
            }};
        }
        match (self.kind, self.size) {
            (DtypeKind::Float, 4) => num!(f32),
            (DtypeKind::Float, _) => num!(f64),
            (DtypeKind::Int, 1) => num!(i8),
            (DtypeKind::Int, 2) => num!(i16),
            (DtypeKind::Int, 4) => num!(i32),
            (DtypeKind::Int, _) => num!(i64),
            (DtypeKind::Uint, 1) => num!(u8),
            (DtypeKind::Uint, 2) => num!(u16),
            (DtypeKind::Uint, 4) => num!(u32),
            (DtypeKind::Uint, _) => num!(u64),
            (DtypeKind::Bool, _) => (b[0] != 0) as u8 as f64,
            (DtypeKind::Object, _) => f64::NAN,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
enum ArrayData {
    /// Made by `_reconstruct`, waiting for its `BUILD` state.
    Pending,
    /// Numeric elements in C (row-major) order.
    Numbers(Vec<f64>),
    /// Elements of an object array.
    Objects(Vec<Value>),
}

#[derive(Debug, Clone, PartialEq)]
struct Array {
    shape: Vec<usize>,
    data: ArrayData,
}

#[derive(Debug, Clone, PartialEq)]
enum Value {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    Bytes(Vec<u8>),
    Tuple(Vec<Value>),
    List(Vec<Value>),
    Dict(Vec<(Value, Value)>),
    Global(Global),
    Dtype(Dtype),
    Array(Array),
}

impl Value {
    fn kind(&self) -> &'static str {
        match self {
            Value::None => "None",
            Value::Bool(_) => "a bool",
            Value::Int(_) => "an int",
            Value::Float(_) => "a float",
            Value::Str(_) => "a str",
            Value::Bytes(_) => "bytes",
            Value::Tuple(_) => "a tuple",
            Value::List(_) => "a list",
            Value::Dict(_) => "a dict",
            Value::Global(_) => "a numpy callable",
            Value::Dtype(_) => "a dtype",
            Value::Array(Array { data: ArrayData::Objects(_), .. }) => "an object array",
            Value::Array(_) => "an array",
        }
    }

    /// Numbers and shape of a numeric scalar or array.
    fn numbers(&self) -> Option<(Vec<f64>, Vec<usize>)> {
        match self {
            Value::Bool(b) => Some((vec![*b as u8 as f64], vec![])),
            Value::Int(i) => Some((vec![*i as f64], vec![])),
            Value::Float(x) => Some((vec![*x], vec![])),
            Value::Array(Array { shape, data: ArrayData::Numbers(v) }) => Some((v.clone(), shape.clone())),
            _ => None,
        }
    }

    /// Approximate memory of this value in bytes (for the copy budget), and nesting depth.
    fn size_and_depth(&self) -> (usize, usize) {
        const NODE: usize = 16;
        let children: &[Value] = match self {
            Value::Tuple(v) | Value::List(v) => v,
            Value::Array(Array { data: ArrayData::Objects(v), .. }) => v,
            Value::Dict(d) => {
                let mut size = NODE;
                let mut depth = 0;
                for (k, v) in d {
                    for x in [k, v] {
                        let (s, dd) = x.size_and_depth();
                        size += s;
                        depth = depth.max(dd);
                    }
                }
                return (size, depth + 1);
            }
            Value::Str(s) => return (NODE + s.len(), 0),
            Value::Bytes(b) => return (NODE + b.len(), 0),
            Value::Array(Array { shape, data: ArrayData::Numbers(v) }) => {
                return (NODE + 8 * (v.len() + shape.len()), 0)
            }
            _ => return (NODE, 0),
        };
        children.iter().fold((NODE, 1), |(s, d), c| {
            let (cs, cd) = c.size_and_depth();
            (s + cs, d.max(cd + 1))
        })
    }
}

enum StackItem {
    Mark,
    Value(Value),
}

struct Unpickler<'a> {
    bytes: &'a [u8],
    pos: usize,
    /// Offset of the opcode being executed (for messages).
    op_at: usize,
    stack: Vec<StackItem>,
    memo: HashMap<usize, Value>,
    copied_bytes: usize,
}

impl<'a> Unpickler<'a> {
    fn new(bytes: &'a [u8], start: usize) -> Self {
        Self { bytes, pos: start, op_at: start, stack: Vec::new(), memo: HashMap::new(), copied_bytes: 0 }
    }

    fn err<T>(&self, message: impl Into<String>) -> Result<T, PickleError> {
        Err(PickleError { offset: self.op_at, message: message.into() })
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], PickleError> {
        match self.pos.checked_add(n).filter(|&e| e <= self.bytes.len()) {
            Some(end) => {
                let s = &self.bytes[self.pos..end];
                self.pos = end;
                Ok(s)
            }
            None => Err(PickleError {
                offset: self.bytes.len(),
                message: format!(
                    "truncated pickle: the opcode at byte {} needs {n} more bytes, {} left",
                    self.op_at,
                    self.bytes.len().saturating_sub(self.pos)
                ),
            }),
        }
    }

    fn u8(&mut self) -> Result<u8, PickleError> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16, PickleError> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    fn u32(&mut self) -> Result<u32, PickleError> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Result<u64, PickleError> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
    /// A length that must fit in what is left of the file.
    fn checked_len(&mut self, n: u64) -> Result<usize, PickleError> {
        let left = self.bytes.len().saturating_sub(self.pos) as u64;
        if n > left {
            return Err(PickleError {
                offset: self.bytes.len(),
                message: format!("truncated pickle: the opcode at byte {} declares {n} bytes, {left} left", self.op_at),
            });
        }
        Ok(n as usize)
    }
    fn line(&mut self) -> Result<&'a str, PickleError> {
        let rest = &self.bytes[self.pos..];
        let Some(n) = rest.iter().take(256).position(|&b| b == b'\n') else {
            return self.err("GLOBAL: expected a newline-terminated name within 256 bytes");
        };
        let s = std::str::from_utf8(&rest[..n])
            .map_err(|_| PickleError { offset: self.op_at, message: "GLOBAL: the name is not UTF-8".into() })?;
        self.pos += n + 1;
        Ok(s)
    }
    fn utf8(&self, b: &[u8]) -> Result<String, PickleError> {
        String::from_utf8(b.to_vec())
            .map_err(|_| PickleError { offset: self.op_at, message: "string is not UTF-8".into() })
    }

    fn push(&mut self, v: Value) -> Result<(), PickleError> {
        if v.size_and_depth().1 > MAX_DEPTH {
            return self.err(format!("values nested deeper than {MAX_DEPTH} levels"));
        }
        self.stack.push(StackItem::Value(v));
        Ok(())
    }
    fn pop(&mut self) -> Result<Value, PickleError> {
        match self.stack.pop() {
            Some(StackItem::Value(v)) => Ok(v),
            Some(StackItem::Mark) => self.err("expected a value on the stack, found a MARK"),
            None => self.err("stack underflow"),
        }
    }
    fn top(&mut self) -> Result<&mut Value, PickleError> {
        match self.stack.last_mut() {
            Some(StackItem::Value(v)) => Ok(v),
            _ => Err(PickleError { offset: self.op_at, message: "expected a value on the stack".into() }),
        }
    }
    /// The values above the topmost MARK, which is removed.
    fn pop_mark(&mut self) -> Result<Vec<Value>, PickleError> {
        let Some(mark) = self.stack.iter().rposition(|i| matches!(i, StackItem::Mark)) else {
            return self.err("no MARK on the stack");
        };
        let items = self.stack.split_off(mark + 1);
        self.stack.pop();
        Ok(items
            .into_iter()
            .filter_map(|i| match i {
                StackItem::Value(v) => Some(v),
                StackItem::Mark => None,
            })
            .collect())
    }
    fn memo_put(&mut self, index: usize) -> Result<(), PickleError> {
        if index > MAX_MEMO {
            return self.err(format!("memo index {index} above {MAX_MEMO}"));
        }
        let v = self.top()?.clone();
        self.charge_copy(&v)?;
        self.memo.insert(index, v);
        Ok(())
    }

    /// Counts a copy against [`MAX_COPIED_BYTES`].
    fn charge_copy(&mut self, v: &Value) -> Result<(), PickleError> {
        self.copied_bytes += v.size_and_depth().0;
        if self.copied_bytes > MAX_COPIED_BYTES {
            return self.err(format!("the pickle copies more than {MAX_COPIED_BYTES} bytes of values"));
        }
        Ok(())
    }
    fn memo_get(&mut self, index: usize) -> Result<(), PickleError> {
        let Some(v) = self.memo.get(&index) else {
            return self.err(format!("memo index {index} was never stored"));
        };
        let v = v.clone();
        self.charge_copy(&v)?;
        self.push(v)
    }
    fn tuple(&mut self, n: usize) -> Result<(), PickleError> {
        let mut items = Vec::with_capacity(n);
        for _ in 0..n {
            items.push(self.pop()?);
        }
        items.reverse();
        self.push(Value::Tuple(items))
    }

    fn run(mut self) -> Result<Value, PickleError> {
        loop {
            self.op_at = self.pos;
            let op = match self.bytes.get(self.pos) {
                Some(&op) => op,
                None => return self.err("truncated pickle: no STOP opcode"),
            };
            self.pos += 1;
            match op {
                0x80 => {
                    // PROTO
                    let p = self.u8()?;
                    if !(2..=5).contains(&p) {
                        return self.err(format!("pickle protocol {p} (expected 2 to 5)"));
                    }
                }
                0x95 => {
                    // FRAME: only a size hint.
                    self.u64()?;
                }
                b'.' => {
                    // STOP
                    let v = self.pop()?;
                    return Ok(v);
                }
                b'c' => {
                    // GLOBAL "module\nname\n"
                    let module = self.line()?;
                    let name = self.line()?;
                    self.global(module, name)?;
                }
                0x93 => {
                    // STACK_GLOBAL
                    let name = self.pop()?;
                    let module = self.pop()?;
                    match (module, name) {
                        (Value::Str(m), Value::Str(n)) => self.global(&m, &n)?,
                        _ => return self.err("STACK_GLOBAL: expected two strings"),
                    }
                }
                b'X' => {
                    let n = self.u32()? as u64;
                    let n = self.checked_len(n)?;
                    let raw = self.take(n)?;
                    let s = self.utf8(raw)?;
                    self.push(Value::Str(s))?;
                }
                0x8c => {
                    let n = self.u8()? as usize;
                    let raw = self.take(n)?;
                    let s = self.utf8(raw)?;
                    self.push(Value::Str(s))?;
                }
                0x8d => {
                    let n = self.u64()?;
                    let n = self.checked_len(n)?;
                    let raw = self.take(n)?;
                    let s = self.utf8(raw)?;
                    self.push(Value::Str(s))?;
                }
                b'C' | b'U' => {
                    // SHORT_BINBYTES, SHORT_BINSTRING
                    let n = self.u8()? as usize;
                    let b = self.take(n)?.to_vec();
                    self.push(Value::Bytes(b))?;
                }
                b'B' | b'T' => {
                    // BINBYTES, BINSTRING
                    let n = self.u32()? as u64;
                    let n = self.checked_len(n)?;
                    let b = self.take(n)?.to_vec();
                    self.push(Value::Bytes(b))?;
                }
                0x8e | 0x96 => {
                    // BINBYTES8, BYTEARRAY8
                    let n = self.u64()?;
                    let n = self.checked_len(n)?;
                    let b = self.take(n)?.to_vec();
                    self.push(Value::Bytes(b))?;
                }
                b'q' => {
                    let i = self.u8()? as usize;
                    self.memo_put(i)?;
                }
                b'r' => {
                    let i = self.u32()? as usize;
                    self.memo_put(i)?;
                }
                0x94 => {
                    let i = self.memo.len();
                    self.memo_put(i)?;
                }
                b'h' => {
                    let i = self.u8()? as usize;
                    self.memo_get(i)?;
                }
                b'j' => {
                    let i = self.u32()? as usize;
                    self.memo_get(i)?;
                }
                b'(' => self.stack.push(StackItem::Mark),
                b't' => {
                    let items = self.pop_mark()?;
                    self.push(Value::Tuple(items))?;
                }
                b')' => self.push(Value::Tuple(Vec::new()))?,
                0x85 => self.tuple(1)?,
                0x86 => self.tuple(2)?,
                0x87 => self.tuple(3)?,
                b']' => self.push(Value::List(Vec::new()))?,
                b'}' => self.push(Value::Dict(Vec::new()))?,
                b'a' => {
                    let v = self.pop()?;
                    match self.top()? {
                        Value::List(l) => l.push(v),
                        _ => return self.err("APPEND: not a list"),
                    }
                    self.check_top()?;
                }
                b'e' => {
                    let items = self.pop_mark()?;
                    match self.top()? {
                        Value::List(l) => l.extend(items),
                        _ => return self.err("APPENDS: not a list"),
                    }
                    self.check_top()?;
                }
                b's' => {
                    let v = self.pop()?;
                    let k = self.pop()?;
                    match self.top()? {
                        Value::Dict(d) => d.push((k, v)),
                        _ => return self.err("SETITEM: not a dict"),
                    }
                    self.check_top()?;
                }
                b'u' => {
                    let items = self.pop_mark()?;
                    if items.len() % 2 != 0 {
                        return self.err("SETITEMS: odd number of items");
                    }
                    let mut it = items.into_iter();
                    let mut pairs = Vec::new();
                    while let (Some(k), Some(v)) = (it.next(), it.next()) {
                        pairs.push((k, v));
                    }
                    match self.top()? {
                        Value::Dict(d) => d.extend(pairs),
                        _ => return self.err("SETITEMS: not a dict"),
                    }
                    self.check_top()?;
                }
                b'R' => {
                    let args = self.pop()?;
                    let callable = self.pop()?;
                    let v = self.reduce(callable, args)?;
                    self.push(v)?;
                }
                b'b' => {
                    let state = self.pop()?;
                    let obj = self.pop()?;
                    let v = self.build(obj, state)?;
                    self.push(v)?;
                }
                b'J' => {
                    let b = self.take(4)?;
                    self.push(Value::Int(i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as i64))?;
                }
                b'K' => {
                    let v = self.u8()?;
                    self.push(Value::Int(v as i64))?;
                }
                b'M' => {
                    let v = self.u16()?;
                    self.push(Value::Int(v as i64))?;
                }
                0x8a => {
                    // LONG1: little-endian two's complement of n ≤ 8 bytes.
                    let n = self.u8()? as usize;
                    if n > 8 {
                        return self.err(format!("LONG1 of {n} bytes (at most 8 supported)"));
                    }
                    let b = self.take(n)?;
                    let mut a = [0u8; 8];
                    a[..n].copy_from_slice(b);
                    if n > 0 && n < 8 && b[n - 1] & 0x80 != 0 {
                        a[n..].fill(0xff);
                    }
                    self.push(Value::Int(i64::from_le_bytes(a)))?;
                }
                b'G' => {
                    let b = self.take(8)?;
                    let mut a = [0u8; 8];
                    a.copy_from_slice(b);
                    self.push(Value::Float(f64::from_be_bytes(a)))?;
                }
                0x88 => self.push(Value::Bool(true))?,
                0x89 => self.push(Value::Bool(false))?,
                b'N' => self.push(Value::None)?,
                b'0' => {
                    self.stack.pop().map_or_else(|| self.err("POP: empty stack"), |_| Ok(()))?;
                }
                b'1' => {
                    self.pop_mark()?;
                }
                b'2' => {
                    let v = self.top()?.clone();
                    self.charge_copy(&v)?;
                    self.push(v)?;
                }
                other => {
                    return self.err(format!(
                        "unsupported pickle opcode 0x{other:02x} {:?} (a HairStep param.npy holds a dict of numpy \
                         arrays)",
                        other as char
                    ))
                }
            }
        }
    }

    /// Re-checks the depth of the container on top of the stack after it grew.
    fn check_top(&mut self) -> Result<(), PickleError> {
        if self.top()?.size_and_depth().1 > MAX_DEPTH {
            return self.err(format!("values nested deeper than {MAX_DEPTH} levels"));
        }
        Ok(())
    }

    fn global(&mut self, module: &str, name: &str) -> Result<(), PickleError> {
        match Global::resolve(module, name) {
            Some(g) => self.push(Value::Global(g)),
            None => {
                self.err(format!("refusing global {module}.{name} (only numpy arrays, dtypes and scalars are read)"))
            }
        }
    }

    fn reduce(&self, callable: Value, args: Value) -> Result<Value, PickleError> {
        let Value::Global(g) = callable else {
            return self.err(format!("REDUCE: {} is not callable", callable.kind()));
        };
        let Value::Tuple(args) = args else {
            return self.err("REDUCE: the arguments are not a tuple");
        };
        match (g, args.as_slice()) {
            (Global::Reconstruct, [Value::Global(Global::Ndarray), ..]) => {
                Ok(Value::Array(Array { shape: Vec::new(), data: ArrayData::Pending }))
            }
            (Global::Dtype, [Value::Str(spec), ..]) => match Dtype::parse(spec) {
                Some(d) => Ok(Value::Dtype(d)),
                None => self.err(format!("unsupported dtype {spec:?} (floats, ints, bools, objects)")),
            },
            (Global::Scalar, [Value::Dtype(d), Value::Bytes(b)]) if d.kind != DtypeKind::Object => {
                if b.len() != d.size {
                    return self.err(format!("numpy scalar of {} bytes for a {}-byte dtype", b.len(), d.size));
                }
                Ok(match d.kind {
                    DtypeKind::Float => Value::Float(d.decode(b)),
                    DtypeKind::Bool => Value::Bool(b[0] != 0),
                    _ => Value::Int(d.decode(b) as i64),
                })
            }
            (Global::FromBuffer, [Value::Bytes(b), Value::Dtype(d), Value::Tuple(shape), Value::Str(order)]) => {
                let shape = self.shape(shape)?;
                let fortran = match order.as_str() {
                    "C" => false,
                    "F" => true,
                    o => return self.err(format!("_frombuffer: unknown order {o:?}")),
                };
                Ok(Value::Array(self.numeric_array(*d, shape, fortran, b)?))
            }
            (Global::CodecsEncode, [Value::Str(s), Value::Str(enc)]) if enc == "latin1" || enc == "latin-1" => {
                let mut out = Vec::with_capacity(s.len());
                for c in s.chars() {
                    match u8::try_from(c as u32) {
                        Ok(b) => out.push(b),
                        Err(_) => return self.err("_codecs.encode: character outside latin-1"),
                    }
                }
                Ok(Value::Bytes(out))
            }
            (g, a) => self.err(format!("REDUCE: unexpected arguments for {g:?} ({} values)", a.len())),
        }
    }

    fn build(&self, obj: Value, state: Value) -> Result<Value, PickleError> {
        let Value::Tuple(state) = state else {
            return self.err(format!("BUILD: the state is {}, expected a tuple", state.kind()));
        };
        match obj {
            Value::Dtype(mut d) => {
                // (version, byteorder, subarray, names, fields, elsize, alignment, flags)
                match state.get(1) {
                    Some(Value::Str(o)) if o == ">" => d.big_endian = true,
                    Some(Value::Str(o)) if o == "<" || o == "|" || o == "=" => d.big_endian = false,
                    _ => return self.err("BUILD: dtype state without a byte order"),
                }
                if !matches!(state.get(2), None | Some(Value::None)) {
                    return self.err("BUILD: sub-array dtypes are not supported");
                }
                Ok(Value::Dtype(d))
            }
            Value::Array(Array { data: ArrayData::Pending, .. }) => {
                // (version, shape, dtype, is_fortran, data), or without the version.
                let s = match state.len() {
                    5 => &state[1..],
                    4 => &state[..],
                    n => return self.err(format!("BUILD: ndarray state of {n} items, expected 4 or 5")),
                };
                let (Value::Tuple(shape), Value::Dtype(d), Value::Bool(fortran)) = (&s[0], &s[1], &s[2]) else {
                    return self.err("BUILD: ndarray state is not (shape, dtype, is_fortran, data)");
                };
                let shape = self.shape(shape)?;
                match (&s[3], d.kind) {
                    (Value::Bytes(b), k) if k != DtypeKind::Object => {
                        Ok(Value::Array(self.numeric_array(*d, shape, *fortran, b)?))
                    }
                    (Value::List(items), DtypeKind::Object) => {
                        let n = shape.iter().product::<usize>();
                        if items.len() != n {
                            return self.err(format!("object array of shape {shape:?} holds {} items", items.len()));
                        }
                        Ok(Value::Array(Array { shape, data: ArrayData::Objects(items.clone()) }))
                    }
                    (other, _) => self.err(format!("BUILD: ndarray data is {}", other.kind())),
                }
            }
            other => self.err(format!("BUILD on {}", other.kind())),
        }
    }

    fn shape(&self, dims: &[Value]) -> Result<Vec<usize>, PickleError> {
        if dims.len() > MAX_NDIM {
            return self.err(format!("array of {} dimensions (at most {MAX_NDIM})", dims.len()));
        }
        dims.iter()
            .map(|d| match d {
                Value::Int(n) if *n >= 0 => Ok(*n as usize),
                _ => self.err("array shape is not a tuple of non-negative ints"),
            })
            .collect()
    }

    fn numeric_array(&self, d: Dtype, shape: Vec<usize>, fortran: bool, b: &[u8]) -> Result<Array, PickleError> {
        if d.kind == DtypeKind::Object {
            return self.err("object array given as raw bytes");
        }
        let n = shape.iter().try_fold(1usize, |acc, &x| acc.checked_mul(x));
        let bytes_needed = n.and_then(|n| n.checked_mul(d.size));
        if bytes_needed != Some(b.len()) {
            return self.err(format!(
                "array of shape {shape:?} and {}-byte elements needs {} bytes, found {}",
                d.size,
                bytes_needed.map_or("too many".to_string(), |x| x.to_string()),
                b.len()
            ));
        }
        let stored: Vec<f64> = b.chunks_exact(d.size).map(|c| d.decode(c)).collect();
        let data = if fortran && shape.len() > 1 { fortran_to_c(&stored, &shape) } else { stored };
        Ok(Array { shape, data: ArrayData::Numbers(data) })
    }
}

/// Reorders column-major (Fortran) elements into row-major order.
fn fortran_to_c(values: &[f64], shape: &[usize]) -> Vec<f64> {
    let n = values.len();
    let mut out = vec![0.0; n];
    let mut index = vec![0usize; shape.len()];
    for (c_pos, slot) in out.iter_mut().enumerate() {
        // Multi-index of C position c_pos.
        let mut rem = c_pos;
        for (k, &dim) in shape.iter().enumerate().rev() {
            index[k] = rem % dim.max(1);
            rem /= dim.max(1);
        }
        // Fortran offset: first index varies fastest.
        let mut f_pos = 0;
        let mut stride = 1;
        for (k, &dim) in shape.iter().enumerate() {
            f_pos += index[k] * stride;
            stride *= dim;
        }
        *slot = values[f_pos];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fortran_reorder_matches_numpy() {
        // np.asfortranarray(np.arange(6).reshape(2, 3)) stores 0 3 1 4 2 5.
        let f = [0.0, 3.0, 1.0, 4.0, 2.0, 5.0];
        assert_eq!(fortran_to_c(&f, &[2, 3]), vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
    }

    #[test]
    fn dtype_specs() {
        assert_eq!(Dtype::parse("f4"), Some(Dtype { kind: DtypeKind::Float, size: 4, big_endian: false }));
        assert_eq!(Dtype::parse(">f8").map(|d| d.big_endian), Some(true));
        assert_eq!(Dtype::parse("O8").map(|d| d.kind), Some(DtypeKind::Object));
        assert!(Dtype::parse("f2").is_none());
        assert!(Dtype::parse("U10").is_none());
        assert!(Dtype::parse("").is_none());
    }
}
