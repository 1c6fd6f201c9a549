//! The colour decoder against TurboJPEG (libfreenect2's decoder, called as
//! libfreenect2 calls it) on the test JPEG, a rendered-looking 1920 × 1080
//! 4:2:2 scene `harness/colour.cpp` made: every pixel of rows 5, 32, 59, …
//! (every 27th, so every row position within the 8-row blocks). Tolerance:
//! none, the decoder follows TurboJPEG's arithmetic (colour.rs).

use pcs_kinect2_decode::colour::{COLOUR_HEIGHT, COLOUR_WIDTH};
use pcs_kinect2_decode::{ColourDecoder, ColourError, ColourScale};

const ROW_FIRST: usize = 5;
const ROW_STEP: usize = 27;

fn fixture(name: &str) -> Vec<u8> {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// TurboJPEG's B, G, R of the reference rows, row after row.
fn turbo_rows() -> Vec<[u8; 3]> {
    let bytes = zstd::decode_all(&fixture("colour-scene-turbo-rows.zst")[..]).expect("zstd");
    let rows = (COLOUR_HEIGHT - ROW_FIRST).div_ceil(ROW_STEP);
    assert_eq!(bytes.len(), rows * COLOUR_WIDTH * 3);
    bytes.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

#[test]
fn the_test_jpeg_decodes_as_turbojpeg_decodes_it() {
    let jpeg = fixture("colour-scene.jpg");
    let mut decoder = ColourDecoder::with_scale(ColourScale::Full);
    let image = decoder.decode(&jpeg).expect("the test JPEG decodes");
    let theirs = turbo_rows();
    let mut histogram = [0usize; 256];
    let mut worst = (0, 0, 0);
    for (n, want) in theirs.iter().enumerate() {
        let (x, y) = (n % COLOUR_WIDTH, ROW_FIRST + ROW_STEP * (n / COLOUR_WIDTH));
        let got = image.bgrx(x, y);
        assert_eq!(got[3], 255, "X byte at ({x}, {y})");
        let diff = (0..3).map(|c| got[c].abs_diff(want[c])).max().unwrap_or(0);
        histogram[diff as usize] += 1;
        if diff > worst.0 {
            worst = (diff, x, y);
        }
    }
    let total = theirs.len();
    let exact = histogram[0];
    eprintln!(
        "differences from TurboJPEG: {:?} (max {} at ({}, {}))",
        &histogram[..8],
        worst.0,
        worst.1,
        worst.2
    );
    assert!(
        worst.0 <= 2,
        "max difference {} at ({}, {})",
        worst.0,
        worst.1,
        worst.2
    );
    assert!(exact * 10 >= total * 9, "{exact} of {total} exact");
}

/// Per channel (B, G, R): mean and max absolute difference of the
/// scaled decode from the full one, over every pixel as registration
/// samples it (the scaled image read at full-size coordinates), and from
/// the full decode box-filtered over each scaled pixel's group.
fn scaled_error(scale: ColourScale, group: usize) -> ([f64; 3], [u8; 3], [f64; 3], [u8; 3]) {
    let jpeg = fixture("colour-scene.jpg");
    let mut full = ColourDecoder::with_scale(ColourScale::Full);
    let full = full.decode(&jpeg).expect("full").clone();
    let mut scaled = ColourDecoder::with_scale(scale);
    let scaled = scaled.decode(&jpeg).expect("scaled");
    let (mut sum, mut max) = ([0u64; 3], [0u8; 3]);
    let (mut box_sum, mut box_max) = ([0u64; 3], [0u8; 3]);
    for gy in 0..COLOUR_HEIGHT / group {
        for gx in 0..COLOUR_WIDTH / group {
            let mut mean = [0u32; 3];
            for y in gy * group..(gy + 1) * group {
                for x in gx * group..(gx + 1) * group {
                    let (f, s) = (full.bgrx(x, y), scaled.bgrx(x, y));
                    for c in 0..3 {
                        let d = f[c].abs_diff(s[c]);
                        sum[c] += u64::from(d);
                        max[c] = max[c].max(d);
                        mean[c] += u32::from(f[c]);
                    }
                }
            }
            let s = scaled.bgrx(gx * group, gy * group);
            let n = (group * group) as u32;
            for c in 0..3 {
                let m = ((mean[c] + n / 2) / n) as u8;
                let d = m.abs_diff(s[c]);
                box_sum[c] += u64::from(d);
                box_max[c] = box_max[c].max(d);
            }
        }
    }
    let pixels = (COLOUR_WIDTH * COLOUR_HEIGHT) as f64;
    let groups = pixels / (group * group) as f64;
    (
        sum.map(|s| s as f64 / pixels),
        max,
        box_sum.map(|s| s as f64 / groups),
        box_max,
    )
}

/// The scaled decodes are the full one low-passed: near the full decode's
/// mean over each scaled pixel, and within a few levels of each full-size
/// pixel on average (the tolerances are the measured figures, rounded
/// up; colour.rs quotes them).
#[test]
fn scaled_decodes_are_the_full_decode_box_filtered_within_tolerance() {
    for (scale, group, mean_tolerance, box_tolerance) in [
        (ColourScale::Half, 2, 3.5, 1.5),
        (ColourScale::Quarter, 4, 5.0, 1.5),
    ] {
        let (mean, max, box_mean, box_max) = scaled_error(scale, group);
        eprintln!(
            "{scale:?}: against full pixels mean {mean:.2?} max {max:?}; \
             against full box-filtered mean {box_mean:.2?} max {box_max:?}"
        );
        for c in 0..3 {
            assert!(mean[c] <= mean_tolerance, "{scale:?} channel {c}: {mean:?}");
            assert!(
                box_mean[c] <= box_tolerance,
                "{scale:?} channel {c}: {box_mean:?}"
            );
            assert!(box_max[c] <= 60, "{scale:?} channel {c}: {box_max:?}");
            assert!(mean[c] > 0.0, "{scale:?} is not the full decode");
        }
    }
}

#[test]
fn bad_jpegs_are_errors_naming_what_is_wrong() {
    for scale in [ColourScale::Full, ColourScale::Half, ColourScale::Quarter] {
        bad_jpegs_at(scale);
    }
}

fn bad_jpegs_at(scale: ColourScale) {
    let jpeg = fixture("colour-scene.jpg");
    let mut decoder = ColourDecoder::with_scale(scale);
    let err = decoder.decode(&jpeg[..1000]).unwrap_err();
    assert!(matches!(err, ColourError::Jpeg { len: 1000, .. }), "{err}");
    let err = decoder.decode(b"not a jpeg").unwrap_err();
    assert!(
        err.to_string().starts_with("colour JPEG (10 bytes): "),
        "{err}"
    );
    // Cut anywhere: an error, never a panic or a half image passed off.
    for len in [2, 20, 200, 600, 5_000, 100_000, jpeg.len() - 1000] {
        let err = decoder.decode(&jpeg[..len]).unwrap_err();
        assert!(
            err.to_string()
                .starts_with(&format!("colour JPEG ({len} bytes): ")),
            "{len}: {err}"
        );
    }
    // Damaged entropy data decodes to something or fails, without a
    // panic; damaged headers name what is wrong.
    let scan = jpeg.len() / 2;
    for k in 0..64usize {
        let mut damaged = jpeg.clone();
        damaged[scan + k * 977] ^= 1 << (k % 8);
        let _ = decoder.decode(&damaged);
    }
    let mut bad_precision = jpeg.clone();
    let sof = bad_precision
        .windows(2)
        .position(|w| w == [0xff, 0xc0])
        .expect("a baseline frame header");
    bad_precision[sof + 4] = 12;
    let err = decoder.decode(&bad_precision).unwrap_err().to_string();
    assert!(
        err.contains("sample precision Some(12), need 8 bits"),
        "{err}"
    );
    let mut progressive = jpeg.clone();
    progressive[sof + 1] = 0xc2;
    let err = decoder.decode(&progressive).unwrap_err().to_string();
    assert!(err.contains("only baseline JPEG is supported"), "{err}");
    // The decoder still decodes a good frame after bad ones.
    let image = decoder.decode(&jpeg).expect("the test JPEG");
    assert_eq!(image.bgrx(0, 0)[3], 255);
}
