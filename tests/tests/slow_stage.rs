//! A stalled stage never blocks the one before it: the stages upstream keep
//! their rate, the oldest frames waiting for the stalled stage are dropped
//! and counted, and after it resumes it handles fresh frames.

use std::time::Duration;

use nix::sys::signal::Signal;
use pcs_tests::{StageChild, remove_instance_domain, stale_resources, unique_instance};

fn stage(name: &str, instance: &str, extra: &[&str]) -> StageChild {
    let mut args = vec![
        name.to_string(),
        "--camera".into(),
        "1".into(),
        "--instance".into(),
        instance.into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    StageChild::spawn(&args)
}

#[test]
fn a_stopped_filter_drops_frames_without_slowing_transform() {
    let instance = unique_instance("stall");
    let calibration = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../crates/sim/calibration/camera1.toml")
        .to_string_lossy()
        .into_owned();
    let filter = stage("filter", &instance, &[]);
    let transform = stage("transform", &instance, &["--calibration", &calibration]);
    let acquire = stage("acquire", &instance, &[]);

    let long = Duration::from_secs(30);
    filter
        .wait_for(long, |s| s.frames > 30)
        .expect("filter receives frames");

    filter.process.signal(Signal::SIGSTOP);
    std::thread::sleep(Duration::from_millis(200));
    let transform_before = transform.last().expect("transform status").frames;
    std::thread::sleep(Duration::from_secs(2));
    let transform_after = transform
        .wait_for(long, |s| s.frames > transform_before)
        .expect("transform status")
        .frames;
    // ~60 frames in 2 s at 30 fps; a transform blocked by the filter would add none.
    assert!(
        transform_after - transform_before >= 40,
        "transform handled only {} frames while filter was stopped",
        transform_after - transform_before
    );
    filter.process.signal(Signal::SIGCONT);

    let resumed = filter
        .wait_for(long, |s| s.dropped >= 30 && s.fps > 20.0)
        .unwrap_or_else(|| panic!("filter after resuming: {:?}", filter.last()));
    // Only the buffered frames were handled late: the rest were dropped.
    assert!(resumed.dropped <= 70, "dropped {} frames", resumed.dropped);
    // And what it takes next is fresh: a backlog would arrive ~2 s old.
    let fresh = filter
        .wait_for(long, |s| {
            s.frames > resumed.frames && s.hop_us.p99 < 200_000.0
        })
        .unwrap_or_else(|| panic!("filter after resuming: {:?}", filter.last()));
    assert!(fresh.fps > 20.0, "{fresh:?}");

    for mut s in [acquire, transform, filter] {
        let status = s
            .process
            .terminate(Duration::from_secs(10))
            .expect("stage stops");
        assert!(status.success(), "stage exited with {status}");
    }
    std::thread::sleep(Duration::from_millis(200));
    assert!(stale_resources(&instance).is_empty());
    remove_instance_domain(&instance);
}
