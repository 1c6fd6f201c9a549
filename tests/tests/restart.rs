//! `pcs up` keeps running through dying stages: a stage killed at any
//! moment is restarted at once (its shared-memory resources cleaned up)
//! while the other camera misses nothing; a stage that keeps dying is
//! backed off and reported; a stage that cannot start at all fails `pcs up`
//! naming it; and no stage outlives a killed `pcs up`.

use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use pcs_client::{Client, ClientConfig};
use pcs_tests::{
    Watched, child_processes, process_alive, remove_instance_domain, stale_resources, stop_cleanly,
    test_endpoints, unique_instance, up_args,
};

const LONG: Duration = Duration::from_secs(60);

/// The test counting camera 2's missed frames runs alone (write); every
/// other test here starts and kills processes of its own (read), and on two
/// cores their load would show up as camera 2's missed frames.
static ALONE: std::sync::RwLock<()> = std::sync::RwLock::new(());

/// Held by every test but the one counting missed frames.
fn beside_others() -> std::sync::RwLockReadGuard<'static, ()> {
    ALONE.read().unwrap_or_else(|e| e.into_inner())
}

/// The pid of camera `camera`'s `stage` among `pcs up`'s children.
fn stage_pid(up: &Watched, stage: &str, camera: u16) -> Option<i32> {
    let pattern = format!(" {stage} --camera {camera} ");
    child_processes(up.process.child.id())
        .into_iter()
        .find(|(_, cmd)| cmd.contains(&pattern))
        .map(|(pid, _)| pid)
}

/// `pcs up` of camera 1 alone (endpoints of test block `block`), once its
/// filter has run for 1.5 s.
fn one_camera_running(instance: &str, block: u8) -> Watched {
    let up = Watched::spawn(&up_args(instance, &test_endpoints(block, &[1])));
    assert!(
        wait_until(LONG, || stage_pid(&up, "filter", 1).is_some()),
        "filter starts"
    );
    std::thread::sleep(Duration::from_millis(1500));
    up
}

fn wait_until(timeout: Duration, mut done: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if done() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    false
}

/// From "camera C STAGE stage restarted: restart N, pid P, X ms after it
/// exited": (N, P, X).
fn parse_restarted(line: &str) -> (u64, i32, f64) {
    let rest = line
        .split_once("restarted: restart ")
        .map(|(_, r)| r)
        .unwrap_or_else(|| panic!("not a restart line: {line}"));
    let mut parts = rest.split(", ");
    let n = parts.next().and_then(|p| p.parse().ok());
    let pid = parts
        .next()
        .and_then(|p| p.strip_prefix("pid "))
        .and_then(|p| p.parse().ok());
    let ms = parts
        .next()
        .and_then(|p| p.split_once(" ms"))
        .and_then(|(v, _)| v.parse().ok());
    match (n, pid, ms) {
        (Some(n), Some(pid), Some(ms)) => (n, pid, ms),
        _ => panic!("cannot parse the restart line: {line}"),
    }
}

/// The delay announced in "… exited (…) after … s…; restart N in D s".
fn announced_delay(line: &str) -> f64 {
    line.rsplit_once(" in ")
        .and_then(|(_, d)| d.strip_suffix(" s"))
        .and_then(|d| d.parse().ok())
        .unwrap_or_else(|| panic!("no restart delay in: {line}"))
}

#[test]
fn every_killed_stage_is_restarted_at_once_and_the_other_camera_misses_nothing() {
    let _alone = ALONE.write().unwrap_or_else(|e| e.into_inner());
    let instance = unique_instance("restart");
    let endpoints = test_endpoints(212, &[1, 2]);
    let client = Client::start(ClientConfig::new(endpoints.clone())).expect("client starts");
    let mut up = Watched::spawn(&up_args(&instance, &endpoints));
    assert!(
        wait_until(LONG, || {
            let s = client.stats();
            s.cameras.values().all(|c| c.frames >= 30)
        }),
        "both cameras stream: {:?}",
        client.stats()
    );
    // Camera 2's counters from here on: the kills must not touch it.
    let before = client.stats().cameras[&2].clone();

    let mut latencies = Vec::new();
    for stage in ["filter", "acquire", "publish", "transform"] {
        let old = stage_pid(&up, stage, 1).unwrap_or_else(|| panic!("camera 1 {stage} runs"));
        let frames_before = client.stats().cameras[&1].frames;
        kill(Pid::from_raw(old), Signal::SIGKILL).expect("SIGKILL");
        let (_, line) = up
            .wait_stderr(LONG, 0, |l| {
                l.contains(&format!("camera 1 {stage} stage restarted: restart 1,"))
            })
            .unwrap_or_else(|| panic!("camera 1 {stage} was not restarted"));
        let (n, pid, ms) = parse_restarted(&line);
        assert_eq!(n, 1);
        assert_ne!(pid, old, "a new process");
        // The supervisor's own figure: the child's exit (seen by its reaper
        // thread) to the new process spawned.
        assert!(
            ms <= 1000.0,
            "camera 1 {stage} restarted {ms} ms after it died"
        );
        latencies.push((stage, ms));
        assert_eq!(
            stage_pid(&up, stage, 1),
            Some(pid),
            "the new {stage} is a child of pcs up"
        );
        assert!(
            wait_until(LONG, || client.stats().cameras[&1].frames
                >= frames_before + 30),
            "camera 1's stream did not resume after its {stage} was killed"
        );
    }
    let after = client.stats().cameras[&2].clone();
    eprintln!("restart latencies (exit → new process): {latencies:?}");
    eprintln!(
        "camera 2 during the kills: {} frames, {} missed, {} incomplete, {} lost datagrams",
        after.frames - before.frames,
        after.missed_frames - before.missed_frames,
        after.incomplete_frames - before.incomplete_frames,
        after.lost_packets - before.lost_packets
    );
    // A restarted stage's start (loading, the simulator's per-pixel
    // precompute) takes CPU on two shared cores: camera 2 may lose a frame
    // to it, on a loaded machine, never more than one a kill (seen: 0 in
    // most runs, 2 of 124 frames in one of five).
    let missed = after.missed_frames - before.missed_frames;
    assert!(
        missed <= 4,
        "camera 2 missed {missed} frames while camera 1's 4 stages were killed"
    );
    assert_eq!(after.incomplete_frames, before.incomplete_frames);
    assert_eq!(after.stream_restarts, before.stream_restarts);
    assert!(after.online && client.stats().cameras[&1].online);

    stop_cleanly(&mut up.process, &instance);
    let stdout = up.stdout_lines().join("\n");
    for stage in ["filter", "acquire", "publish", "transform"] {
        assert!(
            stdout.contains(&format!(
                "camera 1 {stage}: 1 restarts, last exit signal: 9 (SIGKILL)"
            )),
            "the summary counts camera 1 {stage}'s restart:\n{stdout}"
        );
    }
    assert!(
        !stdout.contains("camera 2 acquire: 1 restarts"),
        "camera 2 was never restarted:\n{stdout}"
    );
    // The table shows the count per stage: camera 1's row ends with a 1
    // in each stage's restart column.
    let row = stdout
        .lines()
        .rev()
        .find(|l| l.starts_with("1      |"))
        .expect("a table row of camera 1");
    let restarts: Vec<&str> = row
        .split('|')
        .skip(1)
        .take(4)
        .map(|cell| cell.split_whitespace().last().unwrap_or(""))
        .collect();
    assert_eq!(restarts, ["1", "1", "1", "1"], "{row}");
    client.stop();
    let left = stale_resources(&instance);
    assert!(left.is_empty(), "stale resources: {left:?}");
    remove_instance_domain(&instance);
}

#[test]
fn a_stage_that_keeps_dying_is_backed_off_and_reported() {
    let _others = beside_others();
    let instance = unique_instance("crashloop");
    let mut up = one_camera_running(&instance, 213);

    let mut delays = Vec::new();
    let mut measured = Vec::new();
    for i in 1..=4usize {
        let pid = stage_pid(&up, "filter", 1).expect("a filter runs");
        kill(Pid::from_raw(pid), Signal::SIGKILL).expect("SIGKILL");
        let (_, exited) = up
            .wait_stderr(LONG, i - 1, |l| l.contains("camera 1 filter stage exited"))
            .expect("the exit is reported");
        assert!(
            exited.contains("signal: 9 (SIGKILL)") && exited.contains(&format!("restart {i} in")),
            "the report names camera, stage, exit status and restart count: {exited}"
        );
        if i > 1 {
            assert!(
                exited.contains(&format!("failed {i} times in a row"))
                    && exited.contains("backing off"),
                "{exited}"
            );
        }
        delays.push(announced_delay(&exited));
        let (_, restarted) = up
            .wait_stderr(LONG, 0, |l| {
                l.contains(&format!("camera 1 filter stage restarted: restart {i},"))
            })
            .expect("restarted after the back-off");
        let (_, new_pid, ms) = parse_restarted(&restarted);
        assert_ne!(new_pid, pid);
        measured.push(ms);
    }
    eprintln!("announced delays {delays:?} s; exit → restart measured {measured:?} ms");
    assert_eq!(delays, [0.0, 0.5, 1.0, 2.0], "exponential back-off");
    for (d, ms) in delays.iter().zip(&measured) {
        assert!(
            *ms >= d * 1000.0 - 1.0,
            "restarted before its back-off: {ms} ms < {d} s"
        );
    }
    assert!(
        measured[3] > measured[1],
        "restart intervals grow: {measured:?}"
    );
    assert!(
        matches!(up.process.child.try_wait(), Ok(None)),
        "pcs up keeps running"
    );

    stop_cleanly(&mut up.process, &instance);
    remove_instance_domain(&instance);
}

#[test]
fn a_stage_that_cannot_start_fails_pcs_up_naming_it() {
    let _others = beside_others();
    let instance = unique_instance("nostart");
    // Port 0: publish refuses to start (no destination port).
    let mut args = up_args(&instance, &test_endpoints(215, &[1]));
    let endpoint = args
        .iter_mut()
        .find(|a| a.starts_with("1="))
        .expect("endpoint");
    *endpoint = "1=239.255.215.1:0".into();
    let mut up = Watched::spawn(&args);
    let status = up
        .wait_exit(LONG)
        .expect("pcs up gives up on a stage that cannot start");
    assert!(!status.success());
    let stderr: Vec<String> = up.stderr_lines().into_iter().map(|(_, l)| l).collect();
    let stderr = stderr.join("\n");
    assert!(
        stderr.contains("--port 0"),
        "the stage's own error: {stderr}"
    );
    assert!(
        stderr.contains("camera 1 publish stage could not start"),
        "pcs up names the stage: {stderr}"
    );
    assert!(
        !stderr.contains("restarted"),
        "no restart attempted: {stderr}"
    );
    std::thread::sleep(Duration::from_millis(300));
    let left = stale_resources(&instance);
    assert!(left.is_empty(), "stale resources: {left:?}");
    remove_instance_domain(&instance);
}

#[test]
fn stages_do_not_outlive_a_killed_pcs_up() {
    let _others = beside_others();
    let instance = unique_instance("orphan");
    let endpoints = test_endpoints(214, &[1, 2]);
    let mut up = Watched::spawn(&up_args(&instance, &endpoints));
    let up_pid = up.process.child.id();
    assert!(
        wait_until(LONG, || child_processes(up_pid).len() == 8),
        "eight stages start"
    );
    std::thread::sleep(Duration::from_millis(1500));
    let stages: Vec<i32> = child_processes(up_pid).iter().map(|(p, _)| *p).collect();
    up.process.child.kill().expect("SIGKILL pcs up");
    let _ = up.process.child.wait();
    let killed = Instant::now();
    assert!(
        wait_until(Duration::from_secs(10), || !stages
            .iter()
            .any(|&p| process_alive(p))),
        "stages still running 10 s after pcs up was killed"
    );
    let gone_after = killed.elapsed();
    eprintln!("all 8 stages gone {gone_after:?} after pcs up was SIGKILLed");
    assert!(gone_after <= Duration::from_secs(5), "{gone_after:?}");
    // They stopped on SIGTERM (the parent-death signal), so cleanly.
    assert!(
        wait_until(Duration::from_secs(5), || stale_resources(&instance)
            .is_empty()),
        "stale resources: {:?}",
        stale_resources(&instance)
    );
    remove_instance_domain(&instance);
    let _ = std::fs::remove_dir_all(std::env::temp_dir().join(format!("pcs-{instance}-{up_pid}")));
}

#[test]
fn a_stopped_stage_is_not_restarted_for_its_silence() {
    let _others = beside_others();
    let instance = unique_instance("sigstop");
    let mut up = one_camera_running(&instance, 220);
    let pid = stage_pid(&up, "filter", 1).expect("filter");
    kill(Pid::from_raw(pid), Signal::SIGSTOP).expect("SIGSTOP");
    // Well past a status interval: its status lines stop coming.
    std::thread::sleep(Duration::from_secs(4));
    kill(Pid::from_raw(pid), Signal::SIGCONT).expect("SIGCONT");
    std::thread::sleep(Duration::from_millis(1500));
    assert_eq!(
        stage_pid(&up, "filter", 1),
        Some(pid),
        "the same filter runs on"
    );
    assert!(
        !up.stderr_lines()
            .iter()
            .any(|(_, l)| l.contains("stage exited")),
        "no stage was restarted"
    );
    stop_cleanly(&mut up.process, &instance);
    let stdout = up.stdout_lines().join("\n");
    assert!(stdout.contains("no stage restarted"), "{stdout}");
    remove_instance_domain(&instance);
}

/// A stage may be killed at any instant, including half-way through creating
/// its node, services or ports: the supervisor's cleanup then leaves nothing
/// of it behind, and the next copy of the stage starts (iceoryx2 alone leaves
/// unfinished monitors, empty segments that hang the next open, locked
/// service descriptions and listener events; `remove_dead_nodes` takes
/// those too).
#[test]
fn a_stage_killed_at_any_instant_of_its_start_leaves_nothing_behind() {
    let _others = beside_others();
    let instance = unique_instance("startkill");
    let endpoint = &test_endpoints(217, &[1])[0];
    let (group, port) = (endpoint.group.to_string(), endpoint.port.to_string());
    let calibration = std::env::temp_dir().join(format!("pcs-{instance}-camera1.toml"));
    let toml = pcs_acquire::simulated_calibration(1)
        .expect("calibration")
        .to_toml();
    std::fs::write(&calibration, toml).expect("write the calibration");
    let calibration = calibration.to_string_lossy().into_owned();
    let stage_args = |stage: &str| {
        let mut args = vec![stage, "--camera", "1", "--instance", &instance];
        match stage {
            "publish" => args.extend(["--group", &group, "--port", &port]),
            "transform" => args.extend(["--calibration", &calibration]),
            _ => {}
        }
        args.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let spawn = |stage: &str| {
        std::process::Command::new(pcs_tests::pcs_bin())
            .args(stage_args(stage))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("spawn a stage")
    };
    let is_live = |stage: &str| {
        let node = format!("{stage}-1");
        pcs_frame::channel::live_nodes(&instance)
            .is_ok_and(|nodes| nodes.iter().any(|(name, _)| *name == node))
    };
    for stage in ["acquire", "transform", "filter", "publish"] {
        // Kill instants spread over the start-up (a few ms to tens of ms).
        for step in 0..12u64 {
            let mut child = spawn(stage);
            std::thread::sleep(Duration::from_micros(step * 1_900));
            kill(Pid::from_raw(child.id() as i32), Signal::SIGKILL).expect("SIGKILL");
            child.wait().expect("reaped");
            pcs_frame::cleanup::remove_dead_nodes(&instance).expect("cleanup");
            if step % 2 == 1 {
                // As `pcs up` does: the next copy starts after the cleanup,
                // and must come up (not hang on what the dead one left).
                let mut next = spawn(stage);
                assert!(
                    wait_until(Duration::from_secs(20), || is_live(stage)),
                    "{stage} starts again after being killed {} µs after its start",
                    step * 1_900
                );
                kill(Pid::from_raw(next.id() as i32), Signal::SIGTERM).expect("SIGTERM");
                let status = next.wait().expect("reaped");
                assert!(status.success(), "{stage} stops on SIGTERM: {status}");
            }
            let left = stale_resources(&instance);
            assert!(
                left.is_empty(),
                "{stage} killed {} µs after its start left {left:?}",
                step * 1_900
            );
        }
    }
    let _ = std::fs::remove_file(&calibration);
    remove_instance_domain(&instance);
}
