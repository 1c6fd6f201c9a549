//! The colour JPEG decoder on damaged input: the cargo-fuzz target
//! `kinect2_jpeg`'s check (`pcs_fuzz_checks::kinect2_jpeg`) on its corpus
//! and on proptest's mutations of real JPEGs, so machines without
//! cargo-fuzz run it too. The decoder parses what arrives over USB and
//! what raw recordings hold: a damaged JPEG must be an error, never a
//! panic.

use proptest::prelude::*;

fn fixture(path: &str) -> Vec<u8> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// libjpeg's 96 × 48 4:2:2 JPEG with restart markers (every header
/// segment, restart intervals; decodes everywhere, but is not 1920 × 1080).
fn small() -> Vec<u8> {
    fixture("tests/fixtures/restart-96x48.jpg")
}

/// A 1920 × 1080 4:2:2 JPEG as a Kinect v2 sends (the raw replay's test
/// image): decodes at every scale.
fn kinect_size() -> Vec<u8> {
    fixture("../../acquire/tests/fixtures/colour-1920x1080.jpg")
}

#[test]
fn seed_corpus_is_current() {
    pcs_fuzz_checks::check_seed_corpus([
        ("kinect2_jpeg", "restart-96x48".to_string(), small()),
        (
            "kinect2_jpeg",
            "kinect-1920x1080".to_string(),
            kinect_size(),
        ),
    ]);
}

#[test]
fn corpus_and_regressions_replay() {
    pcs_fuzz_checks::replay_corpus("kinect2_jpeg", pcs_fuzz_checks::kinect2_jpeg);
}

#[test]
fn the_seeds_decode_as_the_check_expects() {
    assert_eq!(
        pcs_fuzz_checks::kinect2_jpeg(&small()),
        0,
        "96 × 48 is refused"
    );
    assert_eq!(pcs_fuzz_checks::kinect2_jpeg(&kinect_size()), 3);
}

#[derive(Clone, Debug)]
enum Damage {
    FlipBit(usize),
    Truncate(usize),
    Insert(usize, Vec<u8>),
    Remove(usize, usize),
    Byte(usize, u8),
}

fn damage() -> impl Strategy<Value = Damage> {
    // Markers and the values that end loops or sizes.
    let marker = prop::sample::select(vec![
        vec![0xFF, 0xD8],
        vec![0xFF, 0xD9],
        vec![0xFF, 0xDA],
        vec![0xFF, 0xDB],
        vec![0xFF, 0xC4],
        vec![0xFF, 0xC0],
        vec![0xFF, 0xC2],
        vec![0xFF, 0xDD, 0x00, 0x04, 0x00, 0x01],
        vec![0xFF, 0xD0],
        vec![0xFF, 0x00],
        vec![0xFF, 0xFF, 0xFF],
    ]);
    let byte = prop_oneof![Just(0u8), Just(1), Just(0xFF), Just(0x80), any::<u8>()];
    prop_oneof![
        any::<usize>().prop_map(Damage::FlipBit),
        any::<usize>().prop_map(Damage::Truncate),
        (any::<usize>(), marker).prop_map(|(i, b)| Damage::Insert(i, b)),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..8))
            .prop_map(|(i, b)| Damage::Insert(i, b)),
        (any::<usize>(), 1usize..64).prop_map(|(i, n)| Damage::Remove(i, n)),
        (any::<usize>(), byte).prop_map(|(i, b)| Damage::Byte(i, b)),
    ]
}

/// Applies `d` within the first `span` bytes (the headers, where a
/// mutation changes what the decoder believes) or anywhere.
fn apply(b: &mut Vec<u8>, d: &Damage, span: usize) {
    let within = span.min(b.len()).max(1);
    match d {
        Damage::FlipBit(i) => {
            if !b.is_empty() {
                let bit = i % (within * 8);
                b[bit / 8] ^= 1 << (bit % 8);
            }
        }
        Damage::Truncate(i) => b.truncate(i % within),
        Damage::Insert(i, bytes) => {
            let at = i % within;
            b.splice(at..at, bytes.iter().copied());
        }
        Damage::Remove(i, n) => {
            let at = i % within;
            let end = (at + n).min(b.len());
            b.drain(at..end);
        }
        Damage::Byte(i, v) => {
            if !b.is_empty() {
                b[i % within] = *v;
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1500))]

    #[test]
    fn damaged_small_jpegs_are_errors_not_panics(
        headers_only in any::<bool>(),
        damages in prop::collection::vec(damage(), 1..4),
    ) {
        let mut b = small();
        // The small JPEG's header segments end before byte 700.
        let span = if headers_only { 700 } else { b.len() };
        for d in &damages {
            apply(&mut b, d, span);
        }
        pcs_fuzz_checks::kinect2_jpeg(&b);
    }
}

proptest! {
    // A full-size decode at three scales per case: few cases in debug.
    #![proptest_config(ProptestConfig::with_cases(12))]

    #[test]
    fn damaged_kinect_jpegs_are_errors_not_panics(
        headers_only in any::<bool>(),
        damages in prop::collection::vec(damage(), 1..3),
    ) {
        let mut b = kinect_size();
        let span = if headers_only { 700 } else { b.len() };
        for d in &damages {
            apply(&mut b, d, span);
        }
        pcs_fuzz_checks::kinect2_jpeg(&b);
    }
}
