//! `pcs bench` runs the real stage processes and reports every stage, in
//! the JSON shape the documentation promises. (Figures are for people to
//! read; this checks the report is complete and comes from real frames.)

use std::process::Command;

use pcs_tests::{pcs_bin, remove_instance_domain, stale_resources, unique_instance};

#[test]
fn bench_reports_every_stage_from_real_frames() {
    let instance = unique_instance("bench");
    let out = Command::new(pcs_bin())
        .args([
            "bench",
            "--cameras",
            "2",
            "--seconds",
            "2",
            "--warmup-seconds",
            "1",
            "--json",
            "--instance",
            &instance,
        ])
        .output()
        .expect("running pcs bench");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "pcs bench failed: {stderr}");
    let report: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("one JSON object on stdout");

    assert!(report["frames"].as_u64().unwrap() >= 10, "{report}");
    assert!(report["fps"].as_f64().unwrap() > 0.0);
    assert!(report["frame_copy_us"].as_f64().unwrap() > 0.0);
    for key in ["p50", "p90", "p99", "max"] {
        assert!(
            report["end_to_end_us"][key].as_f64().unwrap() > 0.0,
            "{report}"
        );
    }
    for stage in ["acquire", "transform", "filter", "publish"] {
        let s = &report["stages"][stage];
        for key in ["p50", "p90", "p99", "max"] {
            assert!(s["process_us"][key].as_f64().unwrap() > 0.0, "{stage}: {s}");
            assert!(s["hop_us"][key].is_number(), "{stage}: {s}");
        }
        assert!(s["dropped"].is_u64(), "{stage}: {s}");
        assert!(s["cpu_percent"].as_f64().unwrap() >= 0.0, "{stage}: {s}");
        assert!(s["rss_mb"].as_f64().unwrap() > 0.0, "{stage}: {s}");
        if stage != "acquire" {
            assert!(s["hop_us"]["p50"].as_f64().unwrap() > 0.0, "{stage}: {s}");
        }
    }
    let e2e = report["end_to_end_us"]["p50"].as_f64().unwrap();
    let sum: f64 = ["acquire", "transform", "filter", "publish"]
        .iter()
        .map(|s| report["stages"][s]["process_us"]["p50"].as_f64().unwrap())
        .sum();
    assert!(e2e >= sum * 0.5, "end to end {e2e} µs vs stages {sum} µs");
    assert_eq!(report["processes"].as_array().unwrap().len(), 8);

    std::thread::sleep(std::time::Duration::from_millis(200));
    assert!(stale_resources(&instance).is_empty());
    remove_instance_domain(&instance);
}

/// The machine-wide PM QoS target: the smallest latency any process holds.
fn cpu_latency_target_us() -> Option<i32> {
    let bytes = std::fs::read("/dev/cpu_dma_latency").ok()?;
    Some(i32::from_ne_bytes(bytes.get(..4)?.try_into().ok()?))
}

/// Runs `pcs ARGS` (which hold `--cpu-latency-us 0`): while it runs the
/// machine's target must become 0 µs, and be released when it exits.
/// Returns its standard output; `None` where the device is not writable
/// (then the command must refuse, naming the device).
fn run_holding_cpu_latency(args: &[&str]) -> Option<Vec<u8>> {
    // The target is machine-wide: one holder at a time, or "released"
    // could see the other test's request.
    static ONE_HOLDER: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _one = ONE_HOLDER.lock().unwrap_or_else(|e| e.into_inner());
    let child = Command::new(pcs_bin())
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("running pcs");
    if std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .is_err()
    {
        let out = child.wait_with_output().expect("pcs");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "ran without its latency request");
        assert!(stderr.contains("/dev/cpu_dma_latency"), "{stderr}");
        return None;
    }
    let started = std::time::Instant::now();
    let mut held = false;
    while started.elapsed() < std::time::Duration::from_secs(2) && !held {
        held = cpu_latency_target_us() == Some(0);
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let out = child.wait_with_output().expect("pcs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        held,
        "the machine's wake-up latency target never became 0 µs"
    );
    assert_ne!(
        cpu_latency_target_us(),
        Some(0),
        "the request ends with the process"
    );
    Some(out.stdout)
}

#[test]
fn cpu_latency_is_held_while_the_benchmark_runs_and_released_after() {
    let instance = unique_instance("benchqos");
    let args = [
        "bench",
        "--cameras",
        "1",
        "--seconds",
        "2",
        "--warmup-seconds",
        "0.5",
        "--cpu-latency-us",
        "0",
        "--json",
        "--instance",
        &instance,
    ];
    if let Some(stdout) = run_holding_cpu_latency(&args) {
        let report: serde_json::Value = serde_json::from_slice(&stdout).expect("JSON");
        assert_eq!(report["cpu_latency_us"], 0, "{report}");
        assert!(report["frames"].as_u64().unwrap() >= 10, "{report}");
    }
    assert!(stale_resources(&instance).is_empty());
    remove_instance_domain(&instance);
}

#[test]
fn cpu_latency_is_held_while_pcs_up_runs_and_released_after() {
    let instance = unique_instance("upqos");
    let args = [
        "up",
        "--no-client",
        "--no-view",
        "--cameras",
        "1",
        "--endpoint",
        "1=239.255.205.1:47951",
        "--seconds",
        "3",
        "--cpu-latency-us",
        "0",
        "--instance",
        &instance,
    ];
    run_holding_cpu_latency(&args);
    assert!(stale_resources(&instance).is_empty());
    remove_instance_domain(&instance);
}
