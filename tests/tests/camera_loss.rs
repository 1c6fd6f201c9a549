//! A camera that goes away (an injected source fault: reads and reopens
//! fail for 2 s) is reported offline by its acquire and by `pcs up`, the
//! client leaves it out of merging within its merge age while the other
//! camera streams on at full rate, and it comes back by itself.

use std::time::{Duration, Instant};

use pcs_client::{Client, ClientConfig};
use pcs_tests::{
    Watched, remove_instance_domain, stop_cleanly, test_endpoints, unique_instance, up_args,
};

#[test]
fn a_camera_that_goes_away_is_offline_while_the_other_streams_on_then_resumes() {
    let instance = unique_instance("camloss");
    let endpoints = test_endpoints(216, &[1, 2]);
    let config = ClientConfig::new(endpoints.clone());
    let max_age = config.max_age;
    let client = Client::start(config).expect("client starts");
    let mut args = up_args(&instance, &endpoints);
    // After 150 frames (5 s, time for both to settle) camera 1's source is
    // gone for 2 s.
    args.extend(["--source-fault".into(), "1:150:2000".into()]);
    let mut up = Watched::spawn(&args);

    // Watch every merged cloud: which cameras it holds, and when.
    let mut went_offline: Option<Instant> = None;
    let mut came_back: Option<Instant> = None;
    let mut merged_without_1 = 0u64;
    let mut camera_2_at_loss = None;
    let mut camera_2_at_return = None;
    let deadline = Instant::now() + Duration::from_secs(90);
    while Instant::now() < deadline && came_back.is_none() {
        let merged = client.recv_timeout(Duration::from_millis(20));
        let stats = client.stats();
        let (c1, c2) = (&stats.cameras[&1], &stats.cameras[&2]);
        match went_offline {
            None if c1.frames > 30 && !c1.online => {
                went_offline = Some(Instant::now());
                camera_2_at_loss = Some(c2.clone());
            }
            Some(_) if c1.online => {
                came_back = Some(Instant::now());
                camera_2_at_return = Some(c2.clone());
            }
            Some(_) => {
                assert!(c2.online, "camera 2 went offline with camera 1: {c2:?}");
                if let Some(m) = merged {
                    assert!(m.frame(1).is_none(), "an offline camera is merged");
                    if m.frame(2).is_some() {
                        merged_without_1 += 1;
                    }
                }
            }
            None => {}
        }
    }
    let went_offline = went_offline.expect("camera 1 never went offline");
    let came_back = came_back.expect("camera 1 never came back");

    // When the fault began, as acquire reported it.
    let (lost_at, lost) = up
        .wait_stderr(Duration::from_secs(5), 0, |l| {
            l.contains("camera 1: source lost")
        })
        .expect("acquire reports the lost source");
    assert!(lost.contains("injected fault"), "{lost}");
    assert!(
        up.wait_stderr(Duration::from_secs(5), 0, |l| l
            .contains("camera 1: source back"))
            .is_some(),
        "acquire reports the source back"
    );
    let detection = went_offline.saturating_duration_since(lost_at);
    let outage = came_back.duration_since(went_offline);
    let (before, after) = (camera_2_at_loss.unwrap(), camera_2_at_return.unwrap());
    let fps_2 = (after.frames - before.frames) as f64 / outage.as_secs_f64();
    eprintln!(
        "camera 1 offline at the client {detection:?} after its source went (merge age \
         {max_age:?}), offline for {outage:?}; camera 2 meanwhile {fps_2:.1} fps, {} merged \
         clouds without camera 1, {} missed frames",
        merged_without_1,
        after.missed_frames - before.missed_frames
    );
    // The client cannot know before max_age has passed; the rest is this
    // test's polling and the stderr pipe, bounded generously.
    assert!(
        detection <= max_age + Duration::from_millis(800),
        "offline only {detection:?} after the source went"
    );
    assert!(
        outage >= Duration::from_millis(1500),
        "a 2 s outage lasted {outage:?} at the client"
    );
    assert!(
        fps_2 >= 25.0,
        "camera 2 at {fps_2:.1} fps while camera 1 was gone"
    );
    assert_eq!(after.missed_frames, before.missed_frames);
    assert!(merged_without_1 >= 20, "merging went on without camera 1");

    // pcs up showed it offline in its table, then streaming again.
    let stdout = up.stdout_lines();
    assert!(
        stdout
            .iter()
            .any(|l| l.starts_with("1      |") && l.contains("source OFFLINE")),
        "pcs up's table shows camera 1's source offline"
    );
    assert!(
        stdout
            .iter()
            .any(|l| l.contains("camera 1 acquire: source offline") && l.contains("injected fault")),
        "pcs up says why"
    );
    let frames_back = client.stats().cameras[&1].frames;
    let resumed = Instant::now() + Duration::from_secs(30);
    while Instant::now() < resumed && client.stats().cameras[&1].frames < frames_back + 30 {
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(
        client.stats().cameras[&1].frames >= frames_back + 30,
        "camera 1 streams again"
    );
    assert!(
        !up.stderr_lines()
            .iter()
            .any(|(_, l)| l.contains("stage exited")),
        "no stage died: a lost camera is no crash"
    );

    stop_cleanly(&mut up.process, &instance);
    client.stop();
    remove_instance_domain(&instance);
}
