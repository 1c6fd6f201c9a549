//! What each fuzz target checks, written once.
//!
//! This crate is for: one function per target of `crates/fuzz` (named after
//! it: [`wire_decode`], [`reassembler`], [`recording`], [`pcd`], [`ply`],
//! [`calibration`], [`crop_config`], [`kinect2_jpeg`]) that feeds one input to the code under
//! test and asserts what must hold, so the cargo-fuzz targets and the
//! crates' `mass_fuzz` tests (which run on machines without cargo-fuzz)
//! check exactly the same; and [`replay_corpus`] and [`check_seed_corpus`],
//! the corpus handling those tests share.
//!
//! It is not for: generating inputs (proptest strategies stay with each
//! crate's tests, libFuzzer's mutations with cargo-fuzz), nor for any
//! program: it is never published and nothing outside tests and fuzzing
//! depends on it. A check panics to report a failure, as both callers want.
//!
//! Each crate checked is a feature (`wire`, `formats`, `geometry`, `kinect2`; all on by
//! default), so a crate's tests build only what they check.

#![forbid(unsafe_code)]

use std::path::{Path, PathBuf};

#[cfg(feature = "formats")]
mod formats;
#[cfg(feature = "geometry")]
mod geometry;
#[cfg(feature = "kinect2")]
mod kinect2;
#[cfg(feature = "wire")]
mod wire;

#[cfg(feature = "formats")]
pub use formats::{pcd, ply, recording};
#[cfg(feature = "geometry")]
pub use geometry::{calibration, crop_box, crop_config};
#[cfg(feature = "kinect2")]
pub use kinect2::kinect2_jpeg;
#[cfg(feature = "wire")]
pub use wire::{
    FUZZ_KEY, REASSEMBLER_INCOMPLETE_TIMEOUT, parity_repair, reassembler, wire_decode,
    wire_decode_v2_or_parity,
};

/// Where cargo-fuzz keeps each target's `corpus/` and `regressions/`.
pub fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz")
}

/// Runs `check` on every file of `crates/fuzz/corpus/<target>/` and
/// `crates/fuzz/regressions/<target>/` (crashes once found, kept so they
/// stay fixed), in name order, printing each path first so a failure names
/// its input. The corpus folder must hold a file, so a moved or renamed
/// folder fails instead of passing on nothing.
pub fn replay_corpus<R>(target: &str, check: impl Fn(&[u8]) -> R) {
    let mut replayed = 0;
    for kind in ["corpus", "regressions"] {
        let dir = fuzz_dir().join(kind).join(target);
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        let mut paths: Vec<PathBuf> = entries
            .map(|e| e.expect("listing a fuzz folder").path())
            .collect();
        paths.sort();
        for path in paths {
            let bytes =
                std::fs::read(&path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
            eprintln!("{}", path.display());
            check(&bytes);
            if kind == "corpus" {
                replayed += 1;
            }
        }
    }
    assert!(
        replayed > 0,
        "no corpus for {target} under {}",
        fuzz_dir().display()
    );
}

/// The committed seed corpus is exactly `seeds` (target, file name,
/// contents); with `PCS_WRITE_FUZZ_SEEDS=1` the files are (re)written first.
pub fn check_seed_corpus(seeds: impl IntoIterator<Item = (&'static str, String, Vec<u8>)>) {
    let write = std::env::var_os("PCS_WRITE_FUZZ_SEEDS").is_some();
    for (target, name, bytes) in seeds {
        let path = fuzz_dir().join("corpus").join(target).join(name);
        if write {
            let dir = path.parent().expect("a corpus file has a folder");
            std::fs::create_dir_all(dir).expect("creating the corpus folder");
            std::fs::write(&path, &bytes).expect("writing a seed");
        }
        assert_eq!(std::fs::read(&path).ok(), Some(bytes), "{}", path.display());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_target_has_a_corpus() {
        let targets = std::fs::read_dir(fuzz_dir().join("fuzz_targets"))
            .unwrap()
            .map(|e| {
                let path = e.unwrap().path();
                path.file_stem().unwrap().to_string_lossy().into_owned()
            })
            .collect::<Vec<_>>();
        assert!(!targets.is_empty());
        for target in targets {
            replay_corpus(&target, |_| ());
        }
    }

    #[test]
    #[should_panic(expected = "no corpus for no_such_target")]
    fn a_missing_corpus_fails() {
        replay_corpus("no_such_target", |_| ());
    }
}
