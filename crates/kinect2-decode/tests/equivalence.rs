//! The decoder against libfreenect2's CPU depth processor: every pixel of
//! the fixtures `harness/` made (README there) on synthetic inputs the
//! crate regenerates from the same seeds.
//!
//! Tolerances: depth within 1 mm of libfreenect2's where it has a reading
//! (the fixture keeps it to ½ mm, so within 0.75 mm of the fixture), the
//! same pixels without one (0); IR within 1 of libfreenect2's (0–65535)
//! up to the fixture's rounding, which keeps IR/16 (the amplitude before
//! libfreenect2's ×16 output multiplier) as an integer.

use pcs_kinect2_decode::synthetic::{synthetic_packet, synthetic_tables};
use pcs_kinect2_decode::{Config, Decoder, DepthIrFrame, DeviceTables, Kernels, PIXELS, WIDTH};

/// libfreenect2's output for one seed and configuration.
struct Fixture {
    /// Half mm; 0 for no reading; u32::MAX for NaN.
    depth_q: Vec<u32>,
    /// IR / 16, rounded.
    ir_q: Vec<u16>,
}

fn fixture(name: &str) -> Fixture {
    let path = format!("{}/tests/fixtures/{name}.zst", env!("CARGO_MANIFEST_DIR"));
    let compressed = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let bytes = zstd::decode_all(&compressed[..]).unwrap_or_else(|e| panic!("{path}: {e}"));
    assert_eq!(bytes.len(), PIXELS * 6, "{path}: size");
    // Byte planes: byte b of pixel i at b·PIXELS + i (harness/README.md).
    let byte = |b: usize, i: usize| bytes[b * PIXELS + i];
    Fixture {
        depth_q: (0..PIXELS)
            .map(|i| u32::from_le_bytes([byte(0, i), byte(1, i), byte(2, i), byte(3, i)]))
            .collect(),
        ir_q: (0..PIXELS)
            .map(|i| u16::from_le_bytes([byte(4, i), byte(5, i)]))
            .collect(),
    }
}

fn decode(seed: u64, config: Config, kernels: Kernels) -> DepthIrFrame {
    let raw = synthetic_tables(seed);
    let tables = DeviceTables::new(&raw.p0_response, &raw.x_table, &raw.z_table, &raw.lut)
        .expect("synthetic tables are well-formed");
    let packet = synthetic_packet(&raw, seed);
    let mut out = DepthIrFrame::default();
    Decoder::with_kernels(&tables, config, kernels)
        .decode(&packet, &mut out)
        .expect("a full packet");
    out
}

/// Pixels that differ, as (x, y, ours, libfreenect2's) lines; and how many
/// pixels had a reading.
fn compare(ours: &DepthIrFrame, theirs: &Fixture) -> (Vec<String>, usize) {
    let mut bad = Vec::new();
    let mut readings = 0;
    for i in 0..PIXELS {
        let (x, y) = (i % WIDTH, i / WIDTH);
        let d = ours.depth_mm[i];
        let q = theirs.depth_q[i];
        let depth_ok = match q {
            0 => d == 0.0,
            u32::MAX => d.is_nan(),
            _ => {
                readings += 1;
                (d - q as f32 / 2.0).abs() <= 0.75
            }
        };
        if !depth_ok {
            bad.push(format!("depth ({x}, {y}): {d} vs {}", q as f32 / 2.0));
        }
        let ir_q = f32::from(theirs.ir_q[i]);
        if (ours.ir[i] / 16.0 - ir_q).abs() > 0.5 + 1.0 / 16.0 {
            bad.push(format!("ir ({x}, {y}): {} vs {}", ours.ir[i], ir_q * 16.0));
        }
    }
    (bad, readings)
}

fn check(seed: u64, config: Config, name: &str) {
    check_kernels(seed, config, name, Kernels::Best);
}

fn check_kernels(seed: u64, config: Config, name: &str, kernels: Kernels) {
    let (bad, readings) = compare(&decode(seed, config, kernels), &fixture(name));
    assert!(
        bad.is_empty(),
        "{name}, {kernels:?}: {} pixels differ from libfreenect2, first: {:#?}",
        bad.len(),
        &bad[..bad.len().min(20)]
    );
    // A fixture of empty frames would test nothing.
    assert!(readings > PIXELS / 3, "{name}: only {readings} readings");
}

#[test]
fn seed_1_matches_libfreenect2() {
    check(1, Config::default(), "seed-1");
}

#[test]
fn seed_2_matches_libfreenect2() {
    check(2, Config::default(), "seed-2");
}

#[test]
fn seed_3_matches_libfreenect2() {
    check(3, Config::default(), "seed-3");
}

const NO_FILTERS: Config = Config {
    min_depth_mm: 500.0,
    max_depth_mm: 8000.0,
    bilateral_filter: false,
    edge_aware_filter: false,
};

#[test]
fn seed_4_without_filters_matches_libfreenect2() {
    check(4, NO_FILTERS, "seed-4-no-filters");
}

/// The kernels as a CPU without AVX2 (SSE4.1) and one without SSE4.1
/// (baseline) runs them match as well.
#[test]
fn the_sse41_and_baseline_kernels_match_libfreenect2() {
    for kernels in [Kernels::Sse41, Kernels::Baseline] {
        check_kernels(2, Config::default(), "seed-2", kernels);
        check_kernels(4, NO_FILTERS, "seed-4-no-filters", kernels);
    }
}

/// The comparison sees the filters and the range: decoding seed 1 with
/// either filter off, or a shorter range, differs from libfreenect2's
/// default output on many pixels.
#[test]
fn the_fixtures_tell_the_filters_and_the_range_apart() {
    let theirs = fixture("seed-1");
    for config in [
        Config {
            bilateral_filter: false,
            ..Config::default()
        },
        Config {
            edge_aware_filter: false,
            ..Config::default()
        },
        Config {
            max_depth_mm: 7000.0,
            ..Config::default()
        },
    ] {
        let (bad, _) = compare(&decode(1, config, Kernels::Best), &theirs);
        assert!(
            bad.len() > 1000,
            "{config:?}: only {} pixels differ",
            bad.len()
        );
    }
}

/// The edge cases the generator plants are in the fixtures: saturated
/// pixels (IR 65535), pixels with no reading inside the range, readings
/// within a few cm of both ends of it.
#[test]
fn the_fixtures_hold_the_edge_cases() {
    let f = fixture("seed-1");
    let saturated = f.ir_q.iter().filter(|&&q| q == 4096).count();
    let near_max = f
        .depth_q
        .iter()
        .filter(|&&q| (15_900..=16_000).contains(&q))
        .count();
    let near_min = f
        .depth_q
        .iter()
        .filter(|&&q| (1_000..1_100).contains(&q))
        .count();
    let zero = f.depth_q.iter().filter(|&&q| q == 0).count();
    assert!(
        saturated > 500 && near_max > 50 && near_min > 50 && zero > 10_000,
        "saturated {saturated}, near max {near_max}, near min {near_min}, zero {zero}"
    );
}
