//! Property tests with many inputs (about 220 000 in all) through the
//! calibration TOML parser and the crop box / depth range checks, for
//! machines where `cargo fuzz` cannot run, plus a replay of the fuzz corpus
//! and regressions (`fuzz/{corpus,regressions}/{calibration,crop_config}`).

use nalgebra::Point3;
use pcs_fuzz_checks::{calibration, check_seed_corpus, crop_box, crop_config, replay_corpus};
use pcs_geometry::{CalibrationFile, CameraPose, CropBox, Intrinsics};
use proptest::prelude::*;

fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

fn calibration_text() -> String {
    let pose = CameraPose::looking_at(
        Point3::new(-2900.0, 1700.0, 1100.0),
        Point3::new(0.0, 0.0, 0.0),
    );
    CalibrationFile::new(Intrinsics::KINECT_V2, &pose).to_toml()
}

#[derive(Clone, Debug)]
enum Edit {
    /// The n-th number in the text replaced by a token.
    Number(usize, &'static str),
    DropLine(usize),
    DuplicateLine(usize),
    /// The n-th `key =` renamed.
    RenameKey(usize, &'static str),
    Byte(usize, u8),
    Truncate(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    let token = prop::sample::select(vec![
        "nan",
        "inf",
        "-inf",
        "-1",
        "0",
        "0.0",
        "1e308",
        "-1e308",
        "4096",
        "641",
        "1.5",
        "\"text\"",
        "[]",
        "[1.0, 2.0]",
        "true",
        "99999999999999999999",
    ]);
    let key = prop::sample::select(vec!["fyy", "translation", "width", "fx", "rotation", ""]);
    prop_oneof![
        (any::<usize>(), token).prop_map(|(n, t)| Edit::Number(n, t)),
        any::<usize>().prop_map(Edit::DropLine),
        any::<usize>().prop_map(Edit::DuplicateLine),
        (any::<usize>(), key).prop_map(|(n, k)| Edit::RenameKey(n, k)),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Byte(i, b)),
        any::<usize>().prop_map(Edit::Truncate),
    ]
}

/// Byte ranges of the numbers in `text`.
fn numbers(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts =
            b[i].is_ascii_digit() || (b[i] == b'-' && b.get(i + 1).is_some_and(u8::is_ascii_digit));
        if starts && (i == 0 || !b[i - 1].is_ascii_alphanumeric() && b[i - 1] != b'_') {
            let mut j = i + 1;
            while j < b.len() && (b[j].is_ascii_digit() || b".eE-+".contains(&b[j])) {
                j += 1;
            }
            out.push((i, j));
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

fn apply(text: &mut String, e: &Edit) {
    match e {
        Edit::Number(n, token) => {
            let spans = numbers(text);
            if !spans.is_empty() {
                let (a, b) = spans[n % spans.len()];
                text.replace_range(a..b, token);
            }
        }
        Edit::DropLine(n) | Edit::DuplicateLine(n) => {
            let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
            if !lines.is_empty() {
                let i = n % lines.len();
                if matches!(e, Edit::DropLine(_)) {
                    lines.remove(i);
                } else {
                    lines.insert(i, lines[i].clone());
                }
            }
            *text = lines.join("\n");
        }
        Edit::RenameKey(n, key) => {
            let keys: Vec<usize> = text.match_indices(" = ").map(|(i, _)| i).collect();
            if !keys.is_empty() {
                let end = keys[n % keys.len()];
                let start = text[..end].rfind('\n').map_or(0, |i| i + 1);
                text.replace_range(start..end, key);
            }
        }
        Edit::Byte(i, byte) => {
            let mut bytes = std::mem::take(text).into_bytes();
            if !bytes.is_empty() {
                let at = i % bytes.len();
                bytes[at] = *byte;
            }
            *text = String::from_utf8_lossy(&bytes).into_owned();
        }
        Edit::Truncate(i) => {
            let mut at = i % (text.len() + 1);
            while !text.is_char_boundary(at) {
                at -= 1;
            }
            text.truncate(at);
        }
    }
}

#[test]
fn corpus_and_regressions_replay() {
    replay_corpus("calibration", calibration);
    replay_corpus("crop_config", crop_config);
}

/// The committed seed corpus is what this makes; with
/// PCS_WRITE_FUZZ_SEEDS=1 it is (re)written instead.
#[test]
fn seed_corpus_is_current() {
    let crop = toml::to_string(&CropBox::centred(5000.0, 3600.0, 5.0, Some(2500.0))).unwrap();
    let mut numbers = Vec::new();
    for v in [5000.0f32, 3600.0, 5.0, 2500.0] {
        numbers.extend_from_slice(&v.to_le_bytes());
    }
    numbers.push(1);
    let seeds = [
        ("calibration", "kinect", calibration_text().into_bytes()),
        ("crop_config", "box.toml", crop.into_bytes()),
        (
            "crop_config",
            "range.toml",
            b"min_mm = 500\nmax_mm = 8000\n".to_vec(),
        ),
        ("crop_config", "numbers", numbers),
    ];
    assert!(CalibrationFile::parse(&calibration_text()).is_ok());
    check_seed_corpus(seeds.map(|(target, name, bytes)| (target, name.to_string(), bytes)));
}

proptest! {
    #![proptest_config(config(20_000))]

    #[test]
    fn edited_calibrations_are_errors_not_panics(
        edits in prop::collection::vec(edit(), 1..4),
    ) {
        let mut text = calibration_text();
        for e in &edits {
            apply(&mut text, e);
        }
        calibration(text.as_bytes());
    }
}

proptest! {
    #![proptest_config(config(200_000))]

    #[test]
    fn any_crop_numbers_are_judged_consistently(
        length in any::<f32>(),
        width in any::<f32>(),
        floor in any::<f32>(),
        max_height in proptest::option::of(any::<f32>()),
        near in any::<bool>(),
    ) {
        // Half the cases near the valid range, where the checks decide.
        let (length, width, floor) = if near {
            (length % 70_000.0, width % 70_000.0, floor % 40_000.0)
        } else {
            (length, width, floor)
        };
        crop_box(&CropBox::centred(length, width, floor, max_height));
    }
}
