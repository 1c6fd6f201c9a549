//! Property tests with many inputs (about 250 000 files in all) through the
//! recording, PCD and PLY readers, for machines where `cargo fuzz` cannot
//! run, plus a replay of the fuzz corpus and regressions
//! (`fuzz/{corpus,regressions}/{recording,pcd,ply}`).
//!
//! Damage is structured: bit flips, truncation, insertion, numbers and
//! keywords written over header values, and for recordings the CRCs
//! recomputed after the damage so the checks behind them are reached.

use pcs_formats::pcd::{self, PcdEncoding, PcdWriteOptions};
use pcs_formats::ply::{self, PlyEncoding, PlyWriteOptions};
use pcs_formats::recording::{
    FILE_FIXED_LEN, FRAME_CRC_LEN, FRAME_HEADER_LEN, RecordingHeader, RecordingWriter,
};
use pcs_formats::{Point, PointCloud};
use pcs_fuzz_checks::{check_seed_corpus, replay_corpus};
use proptest::prelude::*;

fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

fn recording(compressed: bool) -> Vec<u8> {
    let (w, h) = (5u16, 3u16);
    let header = RecordingHeader {
        camera_id: 2,
        width: w,
        height: h,
        fx: 5.0,
        fy: 5.0,
        cx: 2.0,
        cy: 1.0,
        frame_rate: 30.0,
        compressed,
        calibration_toml: "[intrinsics]\n".to_string(),
        description: "seed".to_string(),
    };
    let mut writer = RecordingWriter::new(Vec::new(), "seed.pcsrec", header).unwrap();
    let n = usize::from(w) * usize::from(h);
    for k in 0..3u16 {
        // Frame 1 is all zero, so it compresses; the others barely do.
        let depth: Vec<u16> = (0..n as u16)
            .map(|i| if k == 1 { 0 } else { i * 977 + k })
            .collect();
        let colour: Vec<[u8; 3]> = (0..n as u8).map(|i| [i, i ^ 0x55, k as u8]).collect();
        writer
            .append(u64::from(k) + 100, 1_000 + u64::from(k), &depth, &colour)
            .unwrap();
    }
    writer.finish().unwrap()
}

fn cloud() -> PointCloud {
    PointCloud {
        width: 3,
        height: 2,
        points: (0..6)
            .map(|i| {
                if i == 4 {
                    Point::missing(Some([1, 2, 3]))
                } else {
                    Point::with_rgb(i as f32, -(i as f32), 0.25, [i as u8, 7, 9])
                }
            })
            .collect(),
    }
}

fn pcd_files() -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for encoding in [
        PcdEncoding::Ascii,
        PcdEncoding::Binary,
        PcdEncoding::BinaryCompressed,
    ] {
        for colour in [false, true] {
            out.push(pcd::to_bytes(&cloud(), &PcdWriteOptions::new(encoding, colour)).unwrap());
        }
    }
    out
}

fn ply_files() -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for encoding in [PlyEncoding::Ascii, PlyEncoding::BinaryLittleEndian] {
        for colour in [false, true] {
            out.push(ply::to_bytes(
                &cloud(),
                &PlyWriteOptions::new(encoding, colour),
            ));
        }
    }
    out.push(
        b"ply\nformat binary_big_endian 1.0\nelement vertex 1\nproperty float x\n\
          property float y\nproperty float z\nelement face 1\n\
          property list uchar int vertex_indices\nend_header\n\
          \x3f\x80\x00\x00\x40\x00\x00\x00\x40\x40\x00\x00\x01\x00\x00\x00\x00"
            .to_vec(),
    );
    out
}

#[derive(Clone, Debug)]
enum Damage {
    FlipBit(usize),
    Truncate(usize),
    Insert(usize, Vec<u8>),
    Remove(usize, usize),
    /// A little-endian u32 edge value written at an offset.
    Word(usize, u32),
}

fn damage() -> impl Strategy<Value = Damage> {
    let text = prop::sample::select(vec![
        b"9999999999".to_vec(),
        b"4294967296".to_vec(),
        b"0".to_vec(),
        b"-1".to_vec(),
        b"nan".to_vec(),
        b"inf".to_vec(),
        b"\n".to_vec(),
        b" ".to_vec(),
        b"binary".to_vec(),
        b"binary_compressed".to_vec(),
        b"list uchar int".to_vec(),
        b"element vertex 1000000000\n".to_vec(),
        b"COUNT 1000000 1 1\n".to_vec(),
    ]);
    let word = prop_oneof![
        Just(0u32),
        Just(1),
        Just(u32::MAX),
        Just(0x8000_0000),
        Just(4096),
        Just(75),
        any::<u32>(),
    ];
    prop_oneof![
        any::<usize>().prop_map(Damage::FlipBit),
        any::<usize>().prop_map(Damage::Truncate),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..12))
            .prop_map(|(i, b)| Damage::Insert(i, b)),
        (any::<usize>(), text).prop_map(|(i, b)| Damage::Insert(i, b)),
        (any::<usize>(), 1usize..40).prop_map(|(i, n)| Damage::Remove(i, n)),
        (any::<usize>(), word).prop_map(|(i, w)| Damage::Word(i, w)),
    ]
}

fn apply(b: &mut Vec<u8>, d: &Damage) {
    let len = b.len().max(1);
    match d {
        Damage::FlipBit(i) => {
            if !b.is_empty() {
                let bit = i % (b.len() * 8);
                b[bit / 8] ^= 1 << (bit % 8);
            }
        }
        Damage::Truncate(i) => b.truncate(i % len),
        Damage::Insert(i, more) => {
            let at = (i % len).min(b.len());
            b.splice(at..at, more.iter().copied());
        }
        Damage::Remove(i, n) => {
            let at = (i % len).min(b.len());
            let end = (at + n).min(b.len());
            b.drain(at..end);
        }
        Damage::Word(i, w) => {
            if b.len() >= 4 {
                let at = i % (b.len() - 3);
                b[at..at + 4].copy_from_slice(&w.to_le_bytes());
            }
        }
    }
}

fn u32_at(b: &[u8], at: usize) -> Option<usize> {
    Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?) as usize)
}

/// Rewrites the header CRC and every frame's CRC where the (possibly
/// damaged) lengths say they are, so damage behind the CRCs is reached.
fn fix_crcs(b: &mut [u8]) {
    let Some(cal) = u32_at(b, FILE_FIXED_LEN) else {
        return;
    };
    let Some(desc_at) = (FILE_FIXED_LEN + 4).checked_add(cal) else {
        return;
    };
    let Some(desc) = u32_at(b, desc_at) else {
        return;
    };
    let crc_at = desc_at + 4 + desc;
    if crc_at + 4 > b.len() {
        return;
    }
    let crc = crc32fast::hash(&b[..crc_at]);
    b[crc_at..crc_at + 4].copy_from_slice(&crc.to_le_bytes());
    let mut at = crc_at + 4;
    while let Some(payload) = u32_at(b, at + 28) {
        let end = at + FRAME_HEADER_LEN + payload;
        if end + FRAME_CRC_LEN > b.len() {
            return;
        }
        let crc = crc32fast::hash(&b[at..end]);
        b[end..end + 4].copy_from_slice(&crc.to_le_bytes());
        at = end + FRAME_CRC_LEN;
    }
}

#[test]
fn corpus_and_regressions_replay() {
    replay_corpus("recording", pcs_fuzz_checks::recording);
    replay_corpus("pcd", pcs_fuzz_checks::pcd);
    replay_corpus("ply", pcs_fuzz_checks::ply);
}

#[test]
fn seeds_read_back_whole() {
    for compressed in [false, true] {
        assert_eq!(pcs_fuzz_checks::recording(&recording(compressed)), 3);
    }
}

/// The committed seed corpus is what the generators here make; with
/// PCS_WRITE_FUZZ_SEEDS=1 it is (re)written instead.
#[test]
fn seed_corpus_is_current() {
    let mut seeds = vec![
        ("recording", "raw".to_string(), recording(false)),
        ("recording", "lzf".to_string(), recording(true)),
    ];
    for (i, f) in pcd_files().into_iter().enumerate() {
        seeds.push(("pcd", format!("seed-{i}"), f));
    }
    for (i, f) in ply_files().into_iter().enumerate() {
        seeds.push(("ply", format!("seed-{i}"), f));
    }
    check_seed_corpus(seeds);
}

proptest! {
    #![proptest_config(config(80_000))]

    #[test]
    fn damaged_recordings_are_errors_not_panics(
        compressed in any::<bool>(),
        fix in any::<bool>(),
        damages in prop::collection::vec(damage(), 1..4),
    ) {
        let mut b = recording(compressed);
        for d in &damages {
            apply(&mut b, d);
        }
        if fix {
            fix_crcs(&mut b);
        }
        pcs_fuzz_checks::recording(&b);
    }

    #[test]
    fn damaged_pcd_files_are_errors_not_panics(
        which in any::<usize>(),
        damages in prop::collection::vec(damage(), 1..4),
    ) {
        let files = pcd_files();
        let mut b = files[which % files.len()].clone();
        for d in &damages {
            apply(&mut b, d);
        }
        pcs_fuzz_checks::pcd(&b);
    }

    #[test]
    fn damaged_ply_files_are_errors_not_panics(
        which in any::<usize>(),
        damages in prop::collection::vec(damage(), 1..4),
    ) {
        let files = ply_files();
        let mut b = files[which % files.len()].clone();
        for d in &damages {
            apply(&mut b, d);
        }
        pcs_fuzz_checks::ply(&b);
    }
}
