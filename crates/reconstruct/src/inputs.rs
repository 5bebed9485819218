//! The inputs of one reconstruction, in memory ([`Inputs`]), and how they are read from files
//! ([`InputFiles`]): an LRM mesh (any frame and units the fit can handle), a HairStep strand
//! map, a hair mask, a camera (JSON or HairStep's `param.npy`), and optionally user strokes,
//! 3D landmarks and scalp roots.

use std::path::{Path, PathBuf};

use glam::Vec3;
use hairtool_geometry::mesh_io::read_mesh;
use hairtool_geometry::Mesh;
use hairtool_infer::lift::Strokes;
use hairtool_render::orientation::StrandMapAxes;
use hairtool_render::{Camera, Mask, OrientationMap};
use serde::{Deserialize, Serialize};

use crate::error::{ReconstructError, Result};

/// The 2D labels and the camera they were seen from.
#[derive(Debug, Clone)]
pub struct Labels {
    /// Hair directions (root → tip) and the hair / body masks of the strand map.
    pub map: OrientationMap,
    /// The hair mask (Table 2's silhouette); often the strand map's own hair mask.
    pub mask: Mask,
    pub camera: Camera,
}

impl Labels {
    /// Checks that the map, the mask and the camera have one image size, and that the mask and
    /// the strand map hold hair (a black mask would reconstruct nothing, slowly).
    pub fn check(&self) -> Result<()> {
        let (w, h) = (self.map.width, self.map.height);
        if (self.mask.width, self.mask.height) != (w, h) {
            return Err(ReconstructError::Invalid(format!(
                "the mask is {}×{} but the strand map is {w}×{h}",
                self.mask.width, self.mask.height
            )));
        }
        if (self.camera.width, self.camera.height) != (w, h) {
            return Err(ReconstructError::Invalid(format!(
                "the camera is {}×{} but the strand map is {w}×{h}",
                self.camera.width, self.camera.height
            )));
        }
        if self.mask.count() == 0 {
            return Err(ReconstructError::Invalid("the mask has no hair pixel".into()));
        }
        if self.map.hair.count() == 0 {
            return Err(ReconstructError::Invalid("the strand map has no hair pixel".into()));
        }
        Ok(())
    }

    /// Reads a strand map (HairStep encoding), a mask (default: the map's hair mask) and a
    /// camera (JSON, or HairStep's `param.npy` sized by the map).
    pub fn load(strand_map: &Path, mask: Option<&Path>, camera: &Path) -> Result<Self> {
        let map = OrientationMap::load_strand_map(strand_map, StrandMapAxes::default())
            .map_err(|cause| ReconstructError::Render { what: "reading the strand map", cause })?;
        let mask_image = match mask {
            Some(p) => Mask::load(p).map_err(|cause| ReconstructError::Render { what: "reading the mask", cause })?,
            None => map.hair.clone(),
        };
        if (mask_image.width, mask_image.height) != (map.width, map.height) {
            return Err(ReconstructError::BadFile {
                what: format!(
                    "the mask is {}×{} but the strand map {} is {}×{}",
                    mask_image.width,
                    mask_image.height,
                    strand_map.display(),
                    map.width,
                    map.height
                ),
                path: mask.map(Path::to_path_buf).unwrap_or_default(),
            });
        }
        let cam = if camera.extension().is_some_and(|e| e.eq_ignore_ascii_case("npy")) {
            hairtool_infer::hairstep::load_param(camera)?.camera(map.width)?
        } else {
            Camera::load(camera).map_err(|cause| ReconstructError::Render { what: "reading the camera", cause })?
        };
        if (cam.width, cam.height) != (map.width, map.height) {
            return Err(ReconstructError::BadFile {
                what: format!(
                    "the camera is {}×{} but the strand map is {}×{}",
                    cam.width, cam.height, map.width, map.height
                ),
                path: camera.to_path_buf(),
            });
        }
        Ok(Self { map, mask: mask_image, camera: cam })
    }
}

/// Corresponding 3D points on the input mesh and on the template bust (by index), for the
/// coarse fit.
#[derive(Debug, Clone, PartialEq)]
pub struct Landmarks {
    pub mesh: Vec<Vec3>,
    pub template: Vec<Vec3>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LandmarksDocument {
    mesh: Vec<[f32; 3]>,
    template: Vec<[f32; 3]>,
}

impl Landmarks {
    /// At least three pairs, as many mesh as template points, all finite.
    pub fn check(&self) -> std::result::Result<(), String> {
        if self.mesh.len() != self.template.len() || self.mesh.len() < 3 {
            return Err(format!(
                "landmarks need ≥ 3 pairs with as many mesh as template points (got {} and {})",
                self.mesh.len(),
                self.template.len()
            ));
        }
        if !self.mesh.iter().chain(&self.template).all(|p| p.is_finite()) {
            return Err("a landmark is not finite".into());
        }
        Ok(())
    }

    /// Reads `{"mesh": [[x,y,z],…], "template": [[x,y,z],…]}`.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|cause| ReconstructError::Read {
            what: "the landmarks",
            cause,
            path: path.to_path_buf(),
        })?;
        let bad = |what: String| ReconstructError::BadFile { what, path: path.to_path_buf() };
        let doc: LandmarksDocument =
            serde_json::from_str(&text).map_err(|e| bad(format!("bad landmarks JSON: {e}")))?;
        let l = Self {
            mesh: doc.mesh.into_iter().map(Vec3::from).collect(),
            template: doc.template.into_iter().map(Vec3::from).collect(),
        };
        l.check().map_err(bad)?;
        Ok(l)
    }
}

/// The vertices of a point file: OBJ `v` lines (a file without faces is fine), or any mesh
/// format [`read_mesh`] reads.
pub fn read_points(path: &Path) -> Result<Vec<Vec3>> {
    if !path.extension().is_some_and(|e| e.eq_ignore_ascii_case("obj")) {
        let mesh = read_mesh(path).map_err(|cause| ReconstructError::Mesh { what: "the roots", cause })?;
        return Ok(mesh.vertices);
    }
    let bytes = std::fs::read(path).map_err(|cause| ReconstructError::Read {
        what: "the roots",
        cause,
        path: path.to_path_buf(),
    })?;
    let text = String::from_utf8_lossy(&bytes);
    let bad = |what: String| ReconstructError::BadFile { what, path: path.to_path_buf() };
    let mut points = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let mut it = line.split_whitespace();
        if it.next() == Some("v") {
            let v: Vec<f32> = it
                .take(3)
                .map(|t| t.parse::<f32>())
                .collect::<std::result::Result<_, _>>()
                .map_err(|e| bad(format!("line {}: bad vertex ({e})", n + 1)))?;
            if v.len() != 3 || v.iter().any(|c| !c.is_finite()) {
                return Err(bad(format!("line {}: a vertex needs three finite numbers", n + 1)));
            }
            points.push(Vec3::new(v[0], v[1], v[2]));
        }
    }
    if points.is_empty() {
        return Err(bad("no vertices".into()));
    }
    Ok(points)
}

/// Everything one reconstruction works on, in memory.
#[derive(Debug, Clone)]
pub struct Inputs {
    /// The LRM mesh: hair + head (+ shoulders), any similarity away from the bust frame.
    /// Welded before use (real meshes repeat vertices per face corner).
    pub mesh: Mesh,
    pub labels: Labels,
    /// User strokes (2D polylines with their cameras), weighted by `stroke_weight`.
    pub strokes: Option<Strokes>,
    pub landmarks: Option<Landmarks>,
    /// Scalp roots in the bust frame (default: sampled on the bust's scalp).
    pub roots: Option<Vec<Vec3>>,
    /// Ground-truth strands (bust frame) for the oracle ablation: their field replaces the
    /// decoded one (see [`hairtool_infer::oracle`]); no optimisation, no refinement.
    pub oracle_strands: Option<hairtool_strands::hairstyle::Hairstyle>,
    /// Where the inputs came from, for the report (`None` for inputs made in memory).
    pub files: Option<InputFiles>,
}

impl Inputs {
    /// A mesh and its labels, nothing optional.
    pub fn new(mesh: Mesh, labels: Labels) -> Self {
        Self { mesh, labels, strokes: None, landmarks: None, roots: None, oracle_strands: None, files: None }
    }
}

/// The input files of one reconstruction (what `hairtool infer` takes).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct InputFiles {
    /// OBJ, PLY or STL.
    pub mesh: PathBuf,
    /// PNG in HairStep's encoding: R = hair + 0.5·body, G,B = 2D direction.
    pub strand_map: PathBuf,
    /// Hair mask PNG (default: the strand map's hair).
    pub mask: Option<PathBuf>,
    /// Camera JSON, or HairStep's `param.npy`.
    pub camera: PathBuf,
    /// Strokes JSON: `{"strokes": [{"camera": {...} | "cam.json", "points": [[x, y], ...]}]}`.
    pub strokes: Option<PathBuf>,
    /// Landmarks JSON: `{"mesh": [[x,y,z],…], "template": [[x,y,z],…]}`.
    pub landmarks: Option<PathBuf>,
    /// Scalp roots (OBJ/PLY vertices), e.g. HairStep's `roots10k.obj`.
    pub roots: Option<PathBuf>,
    /// Ground-truth strands for the oracle ablation (any strand format, bust frame).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub oracle_strands: Option<PathBuf>,
}

impl InputFiles {
    /// Reads every file; the first bad one is named in the error.
    pub fn load(&self) -> Result<Inputs> {
        let mesh = read_mesh(&self.mesh).map_err(|cause| ReconstructError::Mesh { what: "the mesh", cause })?;
        if mesh.faces.is_empty() {
            return Err(ReconstructError::BadFile { what: "the mesh has no faces".into(), path: self.mesh.clone() });
        }
        let labels = Labels::load(&self.strand_map, self.mask.as_deref(), &self.camera)?;
        let strokes = match &self.strokes {
            Some(p) => {
                Some(Strokes::load(p).map_err(|cause| ReconstructError::Lift { what: "reading the strokes", cause })?)
            }
            None => None,
        };
        let landmarks = self.landmarks.as_deref().map(Landmarks::load).transpose()?;
        let roots = self.roots.as_deref().map(read_points).transpose()?;
        let oracle_strands = match &self.oracle_strands {
            Some(p) => {
                let (hair, _) =
                    hairtool_strands::read_strands(p, &hairtool_strands::ReadOptions::default()).map_err(|e| {
                        ReconstructError::BadFile { what: format!("reading the oracle strands: {e}"), path: p.clone() }
                    })?;
                if hair.is_empty() {
                    return Err(ReconstructError::BadFile {
                        what: "the oracle strands file has no strands".into(),
                        path: p.clone(),
                    });
                }
                Some(hair)
            }
            None => None,
        };
        Ok(Inputs { mesh, labels, strokes, landmarks, roots, oracle_strands, files: Some(self.clone()) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_and_landmarks_are_checked_and_named() {
        let dir = tempfile::tempdir().expect("tempdir");
        let obj = dir.path().join("roots.obj");
        std::fs::write(&obj, "# roots\nv 0 1.8 0\nv 0.01 1.8 0.02\n").expect("write");
        assert_eq!(read_points(&obj).expect("points").len(), 2);
        std::fs::write(&obj, "v 0 nan 0\n").expect("write");
        let e = read_points(&obj).expect_err("nan");
        assert!(e.to_string().contains("line 1") && e.to_string().contains("roots.obj"), "{e}");
        std::fs::write(&obj, "f 1 2 3\n").expect("write");
        assert!(read_points(&obj).expect_err("empty").to_string().contains("no vertices"));

        let lm = dir.path().join("lm.json");
        std::fs::write(&lm, r#"{"mesh": [[0,0,0],[1,0,0]], "template": [[0,0,0],[1,0,0]]}"#).expect("write");
        let e = Landmarks::load(&lm).expect_err("two pairs");
        assert!(e.to_string().contains("≥ 3 pairs") && e.to_string().contains("lm.json"), "{e}");
        std::fs::write(&lm, r#"{"mesh": [[0,0,0],[1,0,0],[0,1,0]], "template": [[0,0,0],[1,0,0],[0,1,0]]}"#)
            .expect("write");
        assert_eq!(Landmarks::load(&lm).expect("three pairs").mesh.len(), 3);
        let missing = dir.path().join("nope.json");
        assert!(Landmarks::load(&missing).expect_err("missing").to_string().contains("nope.json"));
    }
}
