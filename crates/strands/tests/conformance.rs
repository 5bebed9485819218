//! Conformance on real third-party files (`../shared/fixtures`, see its README): every reader
//! must give the same strands as the others, with the counts the source projects state.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

mod common;

use common::{fixture, max_abs_diff};
use hairtool_strands::formats::{ReadOptions, StrandFormat};
use hairtool_strands::frames::{FramePreset, FrameSpec};
use hairtool_strands::stats::UnitGuess;
use hairtool_strands::{read_strands, HairStats, Hairstyle};

fn read(relative: &str, expected: StrandFormat) -> Option<Hairstyle> {
    let path = fixture(relative)?;
    let (hair, report) = read_strands(&path, &ReadOptions::default()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(report.format, expected, "{relative} detected as {:?}", report.format);
    Some(hair)
}

#[test]
fn bangs_100_is_the_same_in_data_hair_and_bin() {
    let Some(data) = read("hairutil/Bangs_100.data", StrandFormat::UscData) else { return };
    let Some(hair) = read("hairutil/Bangs_100.hair", StrandFormat::CyHair) else { return };
    let Some(bin) = read("hairutil/Bangs_100.bin", StrandFormat::Ct2HairBin) else { return };
    for (name, h) in [("data", &data), ("hair", &hair), ("bin", &bin)] {
        assert_eq!((h.num_strands(), h.num_points()), (100, 1165), "Bangs_100.{name}");
    }
    // hairutil wrote all three from the same f32 data: identical to the last bit.
    assert_eq!(max_abs_diff(&data, &hair), 0.0);
    assert_eq!(max_abs_diff(&data, &bin), 0.0);
    // First point of the first strand, as the bytes of Bangs_100.data say (mm).
    let p = data.strand(0)[0];
    assert!((p - glam::Vec3::new(164.708, 171.292, 187.976)).abs().max_element() < 1e-3, "{p}");
}

#[test]
fn bangs_100_ply_matches_when_the_ply_reader_is_there() {
    let Some(data) = read("hairutil/Bangs_100.data", StrandFormat::UscData) else { return };
    for name in ["hairutil/Bangs_100_ascii.ply", "hairutil/Bangs_100_binary.ply"] {
        let Some(ply) = read(name, StrandFormat::Ply) else { return };
        // The ascii file prints decimals: equal to float precision, not bit for bit.
        let diff = max_abs_diff(&data, &ply);
        assert!(diff <= 1e-3, "{name}: max difference {diff} mm");
    }
}

#[test]
fn bangs_20_bin_reads() {
    let Some(bin) = read("hairutil/Bangs_20.bin", StrandFormat::Ct2HairBin) else { return };
    assert_eq!((bin.num_strands(), bin.num_points()), (20, 235));
    assert!(bin.strands().all(|s| s.len() >= 2));
}

#[test]
fn neuralhdhair_result_hair_is_lowercase_cyhair() {
    let Some(hair) = read("neuralhdhair/result.hair", StrandFormat::CyHairLowercase) else { return };
    assert_eq!((hair.num_strands(), hair.num_points()), (1659, 86344));
    let stats = HairStats::compute(&hair);
    assert_eq!(stats.unit_guess, UnitGuess::Metres);
    assert!(hair.points().iter().all(|p| p.is_finite()));
}

#[test]
fn bangs_stats_guess_millimetres_and_ct2hair_preset_gives_metres() {
    let Some(mut hair) = read("hairutil/Bangs_100.bin", StrandFormat::Ct2HairBin) else { return };
    let stats = HairStats::compute(&hair);
    assert_eq!(stats.unit_guess, UnitGuess::Millimetres, "{stats}");
    assert_eq!(stats.points_per_strand.map(|c| (c.min, c.max)), Some((5, 21)));
    FrameSpec::preset(FramePreset::Ct2hair).apply(&mut hair).unwrap();
    let stats = HairStats::compute(&hair);
    assert_eq!(stats.unit_guess, UnitGuess::Metres, "{stats}");
    let l = stats.arc_length.unwrap();
    assert!(l.median > 0.05 && l.median < 0.1, "{stats}");
}

#[test]
fn style_tags_on_real_hairstyles() {
    use hairtool_strands::tags::{style_tags, CurlClass, LengthClass};
    let metres = |relative: &str, format: StrandFormat, preset: FramePreset| {
        let mut hair = read(relative, format)?;
        FrameSpec::preset(preset).apply(&mut hair).unwrap();
        style_tags(&hair)
    };
    // CT2Hair's curly capture reads curly, its bangs straight; NeuralHDHair's case is long,
    // straight hair (see its mask.png).
    if let Some(t) = metres("hairutil/Curly_100.ply", StrandFormat::Ply, FramePreset::Ct2hair) {
        assert_eq!(t.curl, CurlClass::Curly, "{t:?}");
        assert!(t.curliness_rad_per_m > 50.0, "{t:?}");
    }
    if let Some(t) = metres("hairutil/Bangs_100.bin", StrandFormat::Ct2HairBin, FramePreset::Ct2hair) {
        assert_eq!((t.curl, t.length), (CurlClass::Straight, LengthClass::Short), "{t:?}");
    }
    if let Some(t) = metres("neuralhdhair/result.hair", StrandFormat::CyHairLowercase, FramePreset::Usc) {
        assert_eq!((t.curl, t.length), (CurlClass::Straight, LengthClass::Long), "{t:?}");
        assert!(t.curliness_rad_per_m < 10.0 && t.strands_measured > 1600, "{t:?}");
    }
}
