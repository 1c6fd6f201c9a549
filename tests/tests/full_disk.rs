//! A full disk: `pcs record` and `pcs client --save` writing to a small
//! tmpfs stop with an error naming the file, and what they wrote stays
//! valid: the recording reads back with every frame whole and its truth
//! file has a line for each, and no saved cloud file is cut short.
//!
//! The tmpfs is mounted in a private mount namespace (`unshare -m`) of the
//! command alone, so it goes away with the command on every path; its files
//! are copied out for the checks. Needs root; says SKIPPED otherwise.

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

use pcs_formats::recording;
use pcs_tests::{
    PcsProcess, endpoint_args, pcs_bin, remove_instance_domain, stale_resources, temp_dir,
    test_endpoints, unique_instance, up_args,
};

/// Whether this process may mount (root); says SKIPPED if not.
fn can_mount() -> bool {
    if nix::unistd::getuid().is_root() {
        return true;
    }
    println!("SKIPPED: needs root to mount a small tmpfs");
    false
}

/// Starts `pcs ARGS` with a tmpfs of `size` mounted at `dir/disk` in a
/// mount namespace of its own; when it ends, the tmpfs's files are copied to
/// `dir/copy`.
fn spawn_on_small_disk(dir: &Path, size: &str, args: &[String]) -> Child {
    let (disk, copy) = (dir.join("disk"), dir.join("copy"));
    std::fs::create_dir_all(&disk).expect("mount point");
    std::fs::create_dir_all(&copy).expect("copy dir");
    Command::new("unshare")
        .args(["-m", "--propagation", "private", "sh", "-c"])
        .arg(
            r#"mount -t tmpfs -o "size=$1" tmpfs "$2" || exit 97
               disk=$2 copy=$3; shift 3
               "$@"; rc=$?
               cp -a "$disk/." "$copy/" || exit 98
               exit $rc"#,
        )
        .args(["sh", size])
        .arg(&disk)
        .arg(&copy)
        .arg(pcs_bin())
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("running unshare")
}

fn finished(child: Child) -> (Output, String) {
    let out = child.wait_with_output().expect("waiting for pcs");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_ne!(out.status.code(), Some(97), "mounting the tmpfs: {stderr}");
    assert_ne!(out.status.code(), Some(98), "copying its files: {stderr}");
    (out, stderr)
}

fn strings(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

#[test]
fn a_recording_cut_by_a_full_disk_reads_back_whole_with_its_truth() {
    record_until_the_disk_is_full("fullrec", &[]);
}

#[test]
fn a_compressed_recording_cut_by_a_full_disk_reads_back_whole_with_its_truth() {
    record_until_the_disk_is_full("fullrecz", &["--compress"]);
}

/// `pcs record` (with `extra` options) of a simulated camera onto a 6 MB
/// tmpfs until it is full: about five uncompressed 512×424 frames
/// (1.08 MB each).
fn record_until_the_disk_is_full(tag: &str, extra: &[&str]) {
    if !can_mount() {
        return;
    }
    let dir = temp_dir(tag);
    let instance = unique_instance(tag);
    let out = dir.join("disk/camera1.pcsrec");
    let mut args = strings(&[
        "record",
        "--camera",
        "1",
        "--out",
        out.to_str().unwrap(),
        "--frames",
        "300",
        "--instance",
        &instance,
    ]);
    args.extend(strings(extra));
    let record = spawn_on_small_disk(&dir, "6m", &args);
    // The tap's receiver must exist before the first frame is sent.
    std::thread::sleep(Duration::from_millis(800));
    let mut acquire = PcsProcess::spawn(&strings(&[
        "acquire",
        "--camera",
        "1",
        "--instance",
        &instance,
    ]));
    let (result, stderr) = finished(record);
    let _ = acquire.terminate(Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(200));
    assert!(stale_resources(&instance).is_empty());
    remove_instance_domain(&instance);

    assert!(
        !result.status.success(),
        "pcs record on a full disk: {stderr}"
    );
    assert!(
        stderr.contains(out.to_str().unwrap()) && stderr.contains("No space left on device"),
        "the error names the file and the cause: {stderr}"
    );
    let file = dir.join("copy/camera1.pcsrec");
    let (_, frames, error) = recording::read_all(&file).expect("the recording opens");
    assert!(
        error.is_none(),
        "every frame reads back whole: {error:?}\n{stderr}"
    );
    assert!(frames.len() >= 2, "{} frames recorded", frames.len());
    let truth = std::fs::read_to_string(dir.join("copy/camera1.pcsrec.truth.jsonl"))
        .expect("the truth file");
    let truth_seqs: Vec<u64> = truth
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).expect("a whole JSON line");
            v["seq"].as_u64().expect("seq")
        })
        .collect();
    let seqs: Vec<u64> = frames.iter().map(|f| f.seq).collect();
    assert_eq!(truth_seqs, seqs, "a truth line for exactly each frame");
    eprintln!(
        "{} whole frames and their truth kept; pcs record said:\n{stderr}",
        frames.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn clouds_saved_until_the_disk_is_full_are_all_whole() {
    if !can_mount() {
        return;
    }
    let dir = temp_dir("fullsave");
    let instance = unique_instance("fullsave");
    let endpoints = test_endpoints(221, &[1, 2]);
    let mut up = PcsProcess::spawn(&up_args(&instance, &endpoints));
    std::thread::sleep(Duration::from_secs(2));
    let saved = dir.join("disk/clouds");
    let mut args = strings(&[
        "client",
        "--seconds",
        "30",
        "--save",
        saved.to_str().unwrap(),
        "--save-format",
        "ply",
    ]);
    args.extend(endpoint_args(&endpoints));
    // 3 MB: about ten clouds of two cameras.
    let (result, stderr) = finished(spawn_on_small_disk(&dir, "3m", &args));
    let _ = up.terminate(Duration::from_secs(15));
    std::thread::sleep(Duration::from_millis(300));
    assert!(stale_resources(&instance).is_empty());
    remove_instance_domain(&instance);

    assert!(
        !result.status.success(),
        "pcs client on a full disk: {stderr}"
    );
    assert!(
        stderr.contains(saved.to_str().unwrap()) && stderr.contains("No space left on device"),
        "the error names the file and the cause: {stderr}"
    );
    let mut files: Vec<_> = std::fs::read_dir(dir.join("copy/clouds"))
        .expect("the saved clouds")
        .map(|e| e.expect("entry").path())
        .collect();
    files.sort();
    assert!(files.len() >= 2, "{} files saved: {stderr}", files.len());
    for f in &files {
        let name = f.file_name().unwrap().to_string_lossy();
        assert!(
            name.ends_with("Z.ply"),
            "only saved clouds are left: {name}"
        );
        let cloud =
            pcs_formats::ply::read(f).unwrap_or_else(|e| panic!("{name} is whole: {e}\n{stderr}"));
        assert!(cloud.points.len() > 5_000, "{name}: {}", cloud.points.len());
    }
    eprintln!(
        "{} whole clouds saved; pcs client said:\n{stderr}",
        files.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
