//! Several users of one PC: after root has run `pcs up` (as the README's
//! `sudo pcs up --cpu-latency-us 0` does), an unprivileged user's `pcs up`
//! of the same instance name runs and delivers frames; each user's
//! shared memory is their own (iceoryx2 root folder and `/dev/shm` prefix).
//!
//! Needs root (to drop to `nobody` with `setpriv`); says SKIPPED otherwise.

use std::os::unix::fs::PermissionsExt;
use std::process::Command;

use pcs_tests::{
    endpoint_args, pcs_bin, remove_instance_domain, stale_resources, test_endpoints,
    unique_instance,
};

/// `nobody`'s uid, whose iceoryx2 files the test inspects and removes.
const NOBODY_UID: u32 = 65534;

/// `pcs up` of camera 1 for 3 s with its own client, as run by `command`
/// (`pcs` or `setpriv … pcs`): its exit status, stdout and stderr.
fn run_up(mut command: Command, instance: &str) -> (std::process::ExitStatus, String, String) {
    let endpoints = test_endpoints(220, &[1]);
    command
        .args([
            "up",
            "--no-view",
            "--no-foxglove",
            "--seconds",
            "3",
            "--instance",
            instance,
        ])
        .args(endpoint_args(&endpoints))
        .current_dir("/");
    let out = command.output().expect("running pcs up");
    (
        out.status,
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The client summary's camera 1 line says it received frames.
fn assert_frames_delivered(who: &str, stdout: &str, stderr: &str) {
    let line = stdout
        .lines()
        .find(|l| l.trim_start().starts_with("camera 1:"))
        .unwrap_or_else(|| panic!("{who}: no client summary for camera 1:\n{stdout}\n{stderr}"));
    let fps: f64 = line
        .split_whitespace()
        .nth(2)
        .and_then(|f| f.parse().ok())
        .unwrap_or_else(|| panic!("{who}: no fps in {line:?}"));
    assert!(fps > 5.0, "{who}: camera 1 delivered {fps} fps: {line}");
}

#[test]
fn an_unprivileged_user_runs_pcs_after_root_on_the_same_instance() {
    if !nix::unistd::getuid().is_root() {
        println!("SKIPPED: needs root to run pcs as root and then as nobody");
        return;
    }
    if Command::new("setpriv").arg("--version").output().is_err() {
        println!("SKIPPED: setpriv (util-linux) not found");
        return;
    }
    let instance = unique_instance("users");

    let (status, stdout, stderr) = run_up(Command::new(pcs_bin()), &instance);
    assert!(status.success(), "root: pcs up exited {status}:\n{stderr}");
    assert_frames_delivered("root", &stdout, &stderr);

    // nobody cannot enter the target dir: the binary goes to a dir it can.
    let dir = std::env::temp_dir().join(format!("pcs_users_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).expect("chmod dir");
    let bin = dir.join("pcs");
    std::fs::copy(pcs_bin(), &bin).expect("copying pcs");
    std::fs::set_permissions(&bin, std::fs::Permissions::from_mode(0o755)).expect("chmod pcs");

    let as_nobody = || {
        let mut c = Command::new("setpriv");
        c.args([
            "--reuid=nobody",
            "--regid=nogroup",
            "--clear-groups",
            "--reset-env",
        ])
        .arg(&bin);
        c
    };
    let (status, stdout, stderr) = run_up(as_nobody(), &instance);

    let nobody_prefix = format!("pcs_{NOBODY_UID}_{instance}_");
    let nobody_root = format!("/tmp/pcs-iceoryx2-{NOBODY_UID}/");
    let nobody_left = |prefix: &str| -> Vec<String> {
        [
            "/dev/shm".to_owned(),
            format!("{nobody_root}nodes"),
            format!("{nobody_root}services"),
        ]
        .iter()
        .flat_map(|d| std::fs::read_dir(d).into_iter().flatten().flatten())
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with(prefix))
        })
        .map(|p| p.to_string_lossy().into_owned())
        .collect()
    };
    // A folder of nobody's taken over by root (as a shared root folder
    // was): the error names it, its owner and mode, and the fix.
    let nodes = format!("{nobody_root}nodes");
    let locked_out = {
        let _restore = ChownBack(nodes.clone());
        std::os::unix::fs::chown(&nodes, Some(0), Some(0)).expect("chown nodes to root");
        run_up(as_nobody(), &instance)
    };
    let nobody_files = nobody_left(&nobody_prefix);
    for f in &nobody_files {
        let _ = std::fs::remove_file(f);
    }
    let _ = std::fs::remove_dir_all(&dir);
    remove_instance_domain(&instance);

    assert!(
        status.success(),
        "nobody: pcs up exited {status}:\n{stderr}"
    );
    assert_frames_delivered("nobody", &stdout, &stderr);
    assert!(
        stale_resources(&instance).is_empty(),
        "root's instance is clean"
    );
    let stale: Vec<_> = nobody_files
        .iter()
        .filter(|f| !f.ends_with(".global_mgmt"))
        .collect();
    assert!(stale.is_empty(), "nobody's run left {stale:?}");
    assert!(
        nobody_files.iter().any(|f| f.starts_with("/dev/shm/")),
        "nobody's shared memory is named by its own prefix {nobody_prefix}"
    );
    let (status, _, stderr) = locked_out;
    assert!(!status.success(), "nobody's pcs up without its folder ran");
    assert!(
        stderr.contains(&format!(
            "{nodes} belongs to uid 0 (mode 750), pcs runs as uid {NOBODY_UID}"
        )) && stderr.contains(&format!("sudo rm -rf {nodes}")),
        "the error names the folder, what is wrong and the fix: {stderr}"
    );
}

/// Gives `nobody` its folder back on every path.
struct ChownBack(String);

impl Drop for ChownBack {
    fn drop(&mut self) {
        let _ = std::os::unix::fs::chown(&self.0, Some(NOBODY_UID), Some(NOBODY_UID));
    }
}
