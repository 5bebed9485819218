//! HairStep's `param.npy`: the pickle reader against files written by numpy (the real
//! fixture, numpy 1.x protocol 3; numpy 2.x `np.save`, protocol 4; protocol 2 with
//! `_codecs.encode` bytes and a Fortran-order `R`; protocol 5 with `_frombuffer`, numpy
//! scalars and big-endian arrays), malformed and hostile input, and the calibration convention
//! against HairStep's own reconstruction (`mesh.obj`).

#![allow(clippy::unwrap_used)] // helpers outside #[test] functions

use std::path::{Path, PathBuf};

use glam::{DVec3, Mat3, Vec2, Vec3};
use hairtool_geometry::mesh_io::read_mesh;
use hairtool_infer::hairstep::{camera_file_from_param, load_param, HairStepError, HairStepParam};
use hairtool_render::{iou, render_face_map, Camera, Mask, OrientationMap, StrandMapAxes};
use hairtool_strands::fixtures::fixture;

// Written by numpy 2.4 (`pickle.dumps(np.array(dict, dtype=object), protocol=…)` and
// `np.save`); the dict values are listed with each test.
const P2: &[u8] = b"\x80\x02cnumpy._core.multiarray\x0a_reconstruct\x0aq\x00cnumpy\x0andarray\x0aq\x01K\x00\x85q\
    \x02c_codecs\x0aencode\x0aq\x03X\x01\x00\x00\x00bq\x04X\x06\x00\x00\x00latin1q\x05\x86q\x06R\
    q\x07\x87q\x08Rq\x09(K\x01)cnumpy\x0adtype\x0aq\x0aX\x02\x00\x00\x00O8q\x0b\x89\x88\x87q\x0c\
    Rq\x0d(K\x03X\x01\x00\x00\x00|q\x0eNNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK?tq\x0fb\x89]q\x10}\
    q\x11(X\x0b\x00\x00\x00ortho_ratioq\x12G?\xc9\x99\x99\x99\x99\x99\x9aX\x05\x00\x00\x00scaleq\
    \x13G@v\xb1\x99\x99\x99\x99\x9aX\x06\x00\x00\x00centerq\x14h\x00h\x01K\x00\x85q\x15h\x07\x87\
    q\x16Rq\x17(K\x01K\x03K\x01\x86q\x18h\x0aX\x02\x00\x00\x00f8q\x19\x89\x88\x87q\x1aRq\x1b(K\
    \x03X\x01\x00\x00\x00<q\x1cNNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tq\x1db\x89h\x03X&\x00\
    \x00\x00\xc3\xbc\xc2\xa9\xc3\xb1\xc3\x92MbP\xc2\xbf=\x0a\xc3\x97\xc2\xa3p=\xc3\xba?\xc2\xb8\
    \x1e\xc2\x85\xc3\xabQ\xc2\xb8\xc2\x9e\xc2\xbfq\x1eh\x05\x86q\x1fRq\x20tq!bX\x01\x00\x00\x00R\
    q\x22h\x00h\x01K\x00\x85q#h\x07\x87q$Rq%(K\x01K\x03K\x03\x86q&h\x1b\x88h\x03Xm\x00\x00\x00\
    \xc3\x8d\xc3\x8c\xc3\x8c\xc3\x8c\xc3\x8c\xc3\x8c\xc3\xac?\xc3\xbc\xc2\xa9\xc3\xb1\xc3\x92MbP\
    ?\xc2\x8bl\xc3\xa7\xc3\xbb\xc2\xa9\xc3\xb1\xc2\xa2?\x00\x00\x00\x00\x00\x00\x00\x00\xc2\xaeG\
    \xc3\xa1z\x14\xc2\xae\xc3\xaf?9\xc2\xb4\xc3\x88v\xc2\xbe\xc2\x9f\xc2\x9a\xc2\xbf{\x14\xc2\
    \xaeG\xc3\xa1z\xc2\xa4\xc2\xbfZd;\xc3\x9fO\xc2\x8d\xc2\x97?{\x14\xc2\xaeG\xc3\xa1z\xc3\xac?q\
    'h\x05\x86q(Rq)tq*buatq+b.";
const P5: &[u8] = b"\x80\x05\x95\xd0\x01\x00\x00\x00\x00\x00\x00\x8c\x16numpy._core.multiarray\x94\x8c\x0c_recon\
    struct\x94\x93\x94\x8c\x05numpy\x94\x8c\x07ndarray\x94\x93\x94K\x00\x85\x94C\x01b\x94\x87\
    \x94R\x94(K\x01)h\x03\x8c\x05dtype\x94\x93\x94\x8c\x02O8\x94\x89\x88\x87\x94R\x94(K\x03\x8c\
    \x01|\x94NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK?t\x94b\x89]\x94}\x94(\x8c\x0bortho_ratio\x94\
    h\x00\x8c\x06scalar\x94\x93\x94h\x0b\x8c\x02f8\x94\x89\x88\x87\x94R\x94(K\x03\x8c\x01<\x94NN\
    NJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94bC\x08\x9a\x99\x99\x99\x99\x99\xc9?\x94\x86\x94\
    R\x94\x8c\x05scale\x94h\x15h\x0b\x8c\x02f4\x94\x89\x88\x87\x94R\x94(K\x03h\x19NNNJ\xff\xff\
    \xff\xffJ\xff\xff\xff\xffK\x00t\x94bC\x04\xcd\x8c\xb5C\x94\x86\x94R\x94\x8c\x06center\x94\
    \x8c\x13numpy._core.numeric\x94\x8c\x0b_frombuffer\x94\x93\x94(\x96\x0c\x00\x00\x00\x00\x00\
    \x00\x00\xba\x83\x12o?\xd1\xeb\x85\xbc\xf5\xc2\x8f\x94h\x0b\x8c\x02f4\x94\x89\x88\x87\x94R\
    \x94(K\x03\x8c\x01>\x94NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94bK\x03\x85\x94\x8c\x01\
    C\x94t\x94R\x94\x8c\x01R\x94h)(\x96$\x00\x00\x00\x00\x00\x00\x00fff?o\x12\x83:P\x8d\x17=\x00\
    \x00\x00\x00\xa4p}?\xf4\xfd\xd4\xbc\x0a\xd7#\xbd\x7fj\xbc<\x0a\xd7c?\x94h!K\x03K\x03\x86\x94\
    \x8c\x01F\x94t\x94R\x94uat\x94b.";
const NPY_NUMPY2: &[u8] = b"\x93NUMPY\x01\x00v\x00{'descr':\x20'|O',\x20'fortran_order':\x20False,\x20'shape':\x20(),\
    \x20}\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\
    \x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\
    \x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x20\x0a\x80\x04\x95\
    l\x01\x00\x00\x00\x00\x00\x00\x8c\x16numpy._core.multiarray\x94\x8c\x0c_reconstruct\x94\x93\
    \x94\x8c\x05numpy\x94\x8c\x07ndarray\x94\x93\x94K\x00\x85\x94C\x01b\x94\x87\x94R\x94(K\x01)h\
    \x03\x8c\x05dtype\x94\x93\x94\x8c\x02O8\x94\x89\x88\x87\x94R\x94(K\x03\x8c\x01|\x94NNNJ\xff\
    \xff\xff\xffJ\xff\xff\xff\xffK?t\x94b\x89]\x94}\x94(\x8c\x0bortho_ratio\x94G?\xc9\x99\x99\
    \x99\x99\x99\x9a\x8c\x05scale\x94h\x02h\x05K\x00\x85\x94h\x07\x87\x94R\x94(K\x01K\x01\x85\
    \x94h\x0b\x8c\x02f4\x94\x89\x88\x87\x94R\x94(K\x03\x8c\x01<\x94NNNJ\xff\xff\xff\xffJ\xff\xff\
    \xff\xffK\x00t\x94b\x89C\x04\xcd\x8c\xb5C\x94t\x94b\x8c\x06center\x94h\x02h\x05K\x00\x85\x94\
    h\x07\x87\x94R\x94(K\x01K\x03K\x01\x86\x94h\x1b\x89C\x0co\x12\x83\xba\x85\xeb\xd1?\x8f\xc2\
    \xf5\xbc\x94t\x94b\x8c\x01R\x94h\x02h\x05K\x00\x85\x94h\x07\x87\x94R\x94(K\x01K\x03K\x03\x86\
    \x94h\x1b\x89C$fff?\x00\x00\x00\x00\x0a\xd7#\xbdo\x12\x83:\xa4p}?\x7fj\xbc<P\x8d\x17=\xf4\
    \xfd\xd4\xbc\x0a\xd7c?\x94t\x94buat\x94b.";
const EVIL: &[u8] = b"\x80\x02}q\x00(X\x0b\x00\x00\x00ortho_ratioq\x01G?\xc9\x99\x99\x99\x99\x99\x9aX\x01\x00\x00\
    \x00xq\x02cposix\x0asystem\x0aq\x03X\x04\x00\x00\x00trueq\x04\x85q\x05Rq\x06u.";

fn parse(bytes: &[u8]) -> Result<HairStepParam, HairStepError> {
    HairStepParam::from_npy_bytes(bytes, Path::new("mem/param.npy"))
}

/// HairStep's initial camera in `opt_lmk.py`, the values of the embedded pickles.
const R_INIT: [[f64; 3]; 3] = [[0.9, 0.0, -0.04], [0.001, 0.99, 0.023], [0.037, -0.026, 0.89]];
const CENTER_INIT: [f64; 3] = [-0.001, 1.64, -0.03];

fn assert_param(p: &HairStepParam, r: [[f64; 3]; 3], center: [f64; 3], scale: f64, ortho: f64, tol: f32) {
    assert!((p.ortho_ratio - ortho as f32).abs() <= tol, "{p:?}");
    assert!((p.scale - scale as f32).abs() <= tol * scale as f32, "{p:?}");
    for i in 0..3 {
        assert!((p.center[i] - center[i] as f32).abs() <= tol, "{p:?}");
        // `rotation * e_j` is column j; row i of the stored matrix is (R[i][0], R[i][1], R[i][2]).
        let row = p.rotation.row(i);
        for j in 0..3 {
            assert!((row[j] - r[i][j] as f32).abs() <= tol, "row {i} col {j}: {p:?}");
        }
    }
}

#[test]
fn protocol_2_float64_fortran_r_python_float_scale() {
    // {'ortho_ratio': 0.2, 'scale': 363.1, 'center': float64 (3, 1),
    //  'R': np.asfortranarray(float64 3×3)}, bytes as _codecs.encode(…, 'latin1').
    let p = parse(P2).unwrap();
    assert_param(&p, R_INIT, CENTER_INIT, 363.1, 0.2, 1e-7);
}

#[test]
fn protocol_5_frombuffer_big_endian_and_numpy_scalars() {
    // {'ortho_ratio': np.float64(0.2), 'scale': np.float32(363.1),
    //  'center': '>f4' (3,), 'R': Fortran-order '<f4' 3×3}.
    let p = parse(P5).unwrap();
    assert_param(&p, R_INIT, CENTER_INIT, 363.1, 0.2, 1e-6);
}

#[test]
fn numpy_2_np_save_protocol_4() {
    // np.save of {'ortho_ratio': 0.2, 'scale': float32 [363.1], 'center': float32 (3, 1),
    //  'R': float32 3×3}: module `numpy._core.multiarray`, FRAME, MEMOIZE, STACK_GLOBAL.
    let p = parse(NPY_NUMPY2).unwrap();
    assert_param(&p, R_INIT, CENTER_INIT, 363.1, 0.2, 1e-6);
    // The same with a version 2.0 .npy header (u32 header length).
    let header_len = u16::from_le_bytes([NPY_NUMPY2[8], NPY_NUMPY2[9]]) as u32;
    let mut v2 = b"\x93NUMPY\x02\x00".to_vec();
    v2.extend_from_slice(&header_len.to_le_bytes());
    v2.extend_from_slice(&NPY_NUMPY2[10..]);
    assert_eq!(parse(&v2).unwrap(), p);
    // And the bare pickle, without the .npy header.
    let start = 10 + header_len as usize;
    assert_eq!(parse(&NPY_NUMPY2[start..]).unwrap(), p);
}

fn fixture_param() -> Option<(PathBuf, HairStepParam)> {
    let path = fixture("hairstep_example/param.npy")?;
    let p = load_param(&path).unwrap();
    Some((path, p))
}

#[test]
fn real_fixture_values_match_numpy() {
    let Some((_, p)) = fixture_param() else { return };
    // np.load(..., allow_pickle=True).item(), printed as float32 → float64.
    let r = [
        [0.23554778099060059, -0.09029295295476913, -0.3606603443622589],
        [-0.17063599824905396, 0.2839168310165405, 0.2944203019142151],
        [0.03700000047683716, -0.026000000536441803, 0.8899999856948853],
    ];
    let center = [0.2275174856185913, 1.4242156744003296, -0.4671323597431183];
    assert_param(&p, r, center, 362.7747802734375, 0.2, 0.0);
    // Not a rotation: HairStep optimises R's nine entries freely.
    assert!((p.orthonormality_error() - 1.31).abs() < 0.01, "{}", p.orthonormality_error());
}

#[test]
fn camera_reproduces_hairsteps_calibration() {
    let Some((_, p)) = fixture_param() else { return };
    let camera = p.camera(512).unwrap();
    // load_calib(loadSize=1024), in f64: uv = diag(s, −s)·(R·(x − c)).xy / 512, s = scale/ortho,
    // then uv ∈ [−1, 1] across the 512² image.
    let r = p.rotation.as_dmat3();
    let c = p.center.as_dvec3();
    let s = p.scale as f64 / p.ortho_ratio as f64;
    for (i, x) in [[0.0, 1.7, 0.0], [0.05, 1.8, -0.03], [-0.1, 1.6, 0.1], [0.2, 1.2, -0.2]].into_iter().enumerate() {
        let x = DVec3::from(x);
        let q = r * (x - c);
        let uv = glam::DVec2::new(q.x, -q.y) * s / 512.0;
        let expected = (uv + 1.0) * 256.0;
        let (pixel, _) = camera.project(x.as_vec3()).unwrap();
        assert!((pixel.as_dvec2() - expected).length() < 1e-3, "point {i}: {pixel} vs {expected}");
    }
    // Numbers printed by numpy for the first two points.
    let (pixel, _) = camera.project(Vec3::new(0.0, 1.7, 0.0)).unwrap();
    assert!((pixel - Vec2::new(32.014_927, 25.043_303)).length() < 1e-3, "{pixel}");
    // Other image sizes scale uv, not the calibration.
    let big = p.camera(1024).unwrap();
    let (pixel2, _) = big.project(Vec3::new(0.0, 1.7, 0.0)).unwrap();
    assert!((pixel2 - 2.0 * pixel).length() < 1e-3);
}

#[test]
fn camera_json_round_trip() {
    let p = parse(NPY_NUMPY2).unwrap();
    let file = camera_file_from_param(&p, 512).unwrap();
    let text = serde_json::to_string(&file).unwrap();
    let back = Camera::from_json(&text).unwrap();
    assert_eq!(back, p.camera(512).unwrap());
}

/// The projection of HairStep's mesh starts where HairStep's reconstruction stopped: its
/// occupancy is zero outside `uv ∈ [−1, 1]`, and for this portrait the reconstruction box
/// reaches past the top-left corner of the image, so the mesh is cut flat along u = 0 and
/// v = 0 — under the right calibration.
#[test]
fn mesh_is_cut_at_the_image_border_only_under_hairsteps_calibration() {
    let Some((_, p)) = fixture_param() else { return };
    let Some(mesh_path) = fixture("hairstep_example/mesh.obj") else { return };
    let mesh = read_mesh(&mesh_path).unwrap();
    let extent = |camera: &Camera| {
        let mut lo = Vec2::splat(f32::INFINITY);
        for &v in &mesh.vertices {
            lo = lo.min(camera.project(v).unwrap().0);
        }
        let near_u0 = mesh.vertices.iter().filter(|&&v| (camera.project(v).unwrap().0.x - lo.x).abs() < 1.0).count();
        let near_v0 = mesh.vertices.iter().filter(|&&v| (camera.project(v).unwrap().0.y - lo.y).abs() < 1.0).count();
        (lo, near_u0, near_v0)
    };
    let (lo, near_u0, near_v0) = extent(&p.camera(512).unwrap());
    eprintln!(
        "calib 1024, R as stored: projection starts at {lo} px; {near_u0} / {near_v0} vertices within 1 px of it"
    );
    assert!(lo.x > -1.5 && lo.x < 0.5 && lo.y > -1.5 && lo.y < 0.5, "{lo}");
    // A flat cut, not a rounded end: many vertices on it.
    assert!(near_u0 > 100 && near_v0 > 100, "{near_u0} {near_v0}");

    // Calibration at the image size (512) instead: the cut lands far outside the image.
    let (lo512, ..) = extent(&p.camera_with_calib_size(512, 512).unwrap());
    eprintln!("calib 512: projection starts at {lo512} px");
    assert!(lo512.x < -100.0 && lo512.y < -100.0, "{lo512}");
    // An orthonormalised R (polar factor, by a few Newton steps) moves it too.
    let mut q = p.rotation.as_dmat3();
    for _ in 0..30 {
        q = (q + q.inverse().transpose()) * 0.5;
    }
    let orth = HairStepParam { rotation: q.as_mat3(), ..p };
    assert!(orth.orthonormality_error() < 1e-4);
    let (lo_orth, ..) = extent(&orth.camera(512).unwrap());
    eprintln!("orthonormalised R: projection starts at {lo_orth} px");
    assert!(lo_orth.x < -50.0 || lo_orth.y < -50.0, "{lo_orth}");
}

/// The silhouette agreement with the hair mask, reported for the record: HairStep's landmark
/// fit failed on this portrait (a mannequin in profile), so its camera puts the USC head in
/// the image's top-left corner and neither HairStep's mesh nor its strands overlap the hair
/// much. A high IoU cannot be expected from *any* reading of this file.
#[test]
fn silhouette_agreement_with_the_hair_mask_is_reported() {
    let Some((_, p)) = fixture_param() else { return };
    let Some(mesh_path) = fixture("hairstep_example/mesh.obj") else { return };
    let Some(seg_path) = fixture("hairstep_example/seg.png") else { return };
    let Some(map_path) = fixture("hairstep_example/strand_map.png") else { return };
    let mesh = read_mesh(&mesh_path).unwrap();
    let seg = Mask::load(&seg_path).unwrap();
    let strand_map = OrientationMap::load_strand_map(&map_path, StrandMapAxes::default()).unwrap();
    let foreground = Mask {
        width: 512,
        height: 512,
        pixels: strand_map.hair.pixels.iter().zip(&strand_map.body.pixels).map(|(h, b)| *h || *b).collect(),
    };
    for (label, camera) in
        [("calib 1024 (HairStep)", p.camera(512).unwrap()), ("calib 512", p.camera_with_calib_size(512, 512).unwrap())]
    {
        let rendered = render_face_map(&mesh, &camera).unwrap().mask();
        let covered = rendered.count();
        let in_hair = rendered.and(&seg).unwrap().count();
        let in_fg = rendered.and(&foreground).unwrap().count();
        eprintln!(
            "{label}: mesh silhouette {covered} px, IoU with seg.png {:.3}, {:.1} % of it in the hair mask, \
             {:.1} % in hair or body",
            iou(&rendered, &seg).unwrap(),
            100.0 * in_hair as f64 / covered.max(1) as f64,
            100.0 * in_fg as f64 / covered.max(1) as f64,
        );
    }
    // The USC scalp roots the strands start from (hair3D.ply) land off the hair.
    if let Some(roots) = fixture("usc/roots10k.obj") {
        let text = std::fs::read_to_string(roots).unwrap();
        let camera = p.camera(512).unwrap();
        let (mut lo, mut hi) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY));
        for line in text.lines().filter(|l| l.starts_with("v ")) {
            let v: Vec<f32> = line[2..].split_whitespace().map(|x| x.parse().unwrap()).collect();
            let (px, _) = camera.project(Vec3::new(v[0], v[1], v[2])).unwrap();
            lo = lo.min(px);
            hi = hi.max(px);
        }
        eprintln!("USC scalp roots project to {lo} .. {hi} px (the hair mask spans about (149, 65) .. (397, 415))");
    }
}

#[test]
fn every_truncation_is_an_error_naming_the_file() {
    for bytes in [P2, P5, NPY_NUMPY2] {
        for n in 0..bytes.len() {
            let err = parse(&bytes[..n]).expect_err("a truncated file must not parse");
            let msg = err.to_string();
            assert!(msg.contains("mem/param.npy"), "{msg}");
        }
    }
    let err = parse(&NPY_NUMPY2[..200]).unwrap_err().to_string();
    assert!(err.contains("truncated") || err.contains("at byte"), "{err}");
}

#[test]
fn corrupted_bytes_never_panic() {
    // Deterministic single- and multi-byte corruptions of every variant.
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let mut parsed = 0;
    for bytes in [P2, P5, NPY_NUMPY2] {
        for _ in 0..3000 {
            let mut b = bytes.to_vec();
            for _ in 0..1 + next() % 3 {
                let i = (next() % b.len() as u64) as usize;
                b[i] = next() as u8;
            }
            if parse(&b).is_ok() {
                parsed += 1;
            }
        }
    }
    eprintln!("{parsed} of 9000 corrupted files still parsed (a changed digit of a value, say)");
}

#[test]
fn hostile_pickles_are_refused() {
    // pickle.dumps({'ortho_ratio': 0.2, 'x': <object reducing to os.system('true')>}).
    let err = parse(EVIL).unwrap_err().to_string();
    assert!(err.contains("refusing global") && err.contains("system"), "{err}");

    // "Billion laughs": a tuple doubled through the memo 40 times.
    let mut b = vec![0x80, 2, b'N', b'q', 0];
    for _ in 0..40 {
        b.extend_from_slice(&[b'h', 0, b'h', 0, 0x86, b'q', 0]);
    }
    b.push(b'.');
    let err = parse(&b).unwrap_err().to_string();
    assert!(err.contains("copies more than") || err.contains("nested"), "{err}");

    // A 60 kB bytes object stored in the memo 4·10⁵ times (BINPUT copies).
    let mut b = vec![0x80, 4, b'B'];
    b.extend_from_slice(&60_000u32.to_le_bytes());
    b.extend(std::iter::repeat_n(b'x', 60_000));
    for _ in 0..400_000 {
        b.extend_from_slice(&[b'q', 0]);
    }
    b.push(b'.');
    let err = parse(&b).unwrap_err().to_string();
    assert!(err.contains("copies more than"), "{err}");

    // Deep nesting: 10⁵ TUPLE1.
    let mut b = vec![0x80, 2, b'N'];
    b.extend(std::iter::repeat_n(0x85u8, 100_000));
    b.push(b'.');
    let err = parse(&b).unwrap_err().to_string();
    assert!(err.contains("nested"), "{err}");

    // A length prefix far beyond the file.
    let mut b = vec![0x80, 4, 0x8e];
    b.extend_from_slice(&u64::MAX.to_le_bytes());
    let err = parse(&b).unwrap_err().to_string();
    assert!(err.contains("truncated"), "{err}");

    // Not a pickle at all.
    let err = parse(b"PNG garbage that is no npy").unwrap_err().to_string();
    assert!(err.contains("magic"), "{err}");
}

#[test]
fn wrong_contents_are_named() {
    // A pickled dict without 'R': {'ortho_ratio': 0.2, 'scale': 1.0, 'center': (0, 0, 0)} is
    // not expressible without numpy here, so edit a real one: rename the key 'R' to 'Q'.
    let mut b = NPY_NUMPY2.to_vec();
    let at = b.windows(3).position(|w| w == [0x8c, 1, b'R']).unwrap();
    b[at + 2] = b'Q';
    let err = parse(&b).unwrap_err().to_string();
    assert!(err.contains("'R' is missing") && err.contains("mem/param.npy"), "{err}");

    // A file that is not there.
    let err = load_param(Path::new("/nonexistent/param.npy")).unwrap_err().to_string();
    assert!(err.contains("/nonexistent/param.npy"), "{err}");
}

#[test]
fn camera_rejects_singular_r() {
    let p = parse(NPY_NUMPY2).unwrap();
    let singular = HairStepParam { rotation: Mat3::ZERO, ..p };
    assert!(singular.camera(512).is_err());
}
