//! Registration against libfreenect2's `Registration::apply` (with its
//! default occlusion filter): every pixel of the fixtures `harness/`
//! made (README there, "Colour fixtures") on the synthetic camera
//! parameters, depth and colour the crate regenerates from the same seeds.
//!
//! Tolerance: none. The maps are computed in f32 in libfreenect2's
//! operation order (and libfreenect2 is built without FMA contraction), so
//! every undistorted depth and every registered colour is bit-identical,
//! including the pixels the occlusion filter drops.

use pcs_kinect2_decode::synthetic::{
    synthetic_camera_params, synthetic_colour_bgrx, synthetic_depth_mm,
};
use pcs_kinect2_decode::{ColourImage, PIXELS, Registration, WIDTH};

/// libfreenect2's output for one seed.
struct Fixture {
    /// Per undistorted pixel, the depth pixel it copies plus 1; 0 for none.
    source: Vec<u32>,
    /// Registered B, G, R, X; 0 for no colour.
    registered: Vec<[u8; 4]>,
}

fn fixture(seed: u64) -> Fixture {
    let path = format!(
        "{}/tests/fixtures/registration-{seed}.zst",
        env!("CARGO_MANIFEST_DIR")
    );
    let compressed = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let bytes = zstd::decode_all(&compressed[..]).unwrap_or_else(|e| panic!("{path}: {e}"));
    assert_eq!(bytes.len(), PIXELS * 8, "{path}: size");
    let byte = |b: usize, i: usize| bytes[b * PIXELS + i];
    Fixture {
        source: (0..PIXELS)
            .map(|i| u32::from_le_bytes([byte(0, i), byte(1, i), byte(2, i), byte(3, i)]))
            .collect(),
        registered: (0..PIXELS)
            .map(|i| [byte(4, i), byte(5, i), byte(6, i), byte(7, i)])
            .collect(),
    }
}

fn check(seed: u64) {
    let (ir, colour_params) = synthetic_camera_params(seed);
    let registration = Registration::new(&ir, &colour_params);
    let colour = ColourImage::from_bgrx(synthetic_colour_bgrx(seed)).expect("1920 × 1080");
    let depth = synthetic_depth_mm(seed);
    let mut undistorted = vec![f32::NAN; PIXELS];
    let mut registered = vec![[7u8; 4]; PIXELS];
    registration
        .apply(&colour, &depth, &mut undistorted, &mut registered)
        .expect("whole buffers");
    let theirs = fixture(seed);
    let mut bad = Vec::new();
    let (mut coloured, mut dropped) = (0, 0);
    for i in 0..PIXELS {
        let (x, y) = (i % WIDTH, i / WIDTH);
        let want_depth = match theirs.source[i] {
            0 => 0.0,
            s => depth[s as usize - 1],
        };
        if undistorted[i].to_bits() != want_depth.to_bits() {
            bad.push(format!(
                "depth ({x}, {y}): {} vs {want_depth}",
                undistorted[i]
            ));
        }
        if registered[i] != theirs.registered[i] {
            bad.push(format!(
                "colour ({x}, {y}): {:?} vs {:?}",
                registered[i], theirs.registered[i]
            ));
        }
        if theirs.registered[i] != [0; 4] {
            coloured += 1;
        } else if want_depth > 0.0 {
            dropped += 1;
        }
    }
    assert!(
        bad.is_empty(),
        "seed {seed}: {} pixels differ from libfreenect2, first: {:#?}",
        bad.len(),
        &bad[..bad.len().min(10)]
    );
    // The fixture is a real test of both paths: most pixels coloured, and
    // thousands with depth but no colour (outside the colour camera's view
    // or occluded).
    assert!(coloured > PIXELS / 2, "seed {seed}: {coloured} coloured");
    assert!(dropped > 5000, "seed {seed}: {dropped} without colour");
}

#[test]
fn seed_1_matches_libfreenect2() {
    check(1);
}

#[test]
fn seed_2_matches_libfreenect2() {
    check(2);
}

#[test]
fn seed_3_matches_libfreenect2() {
    check(3);
}
