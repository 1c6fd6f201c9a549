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
