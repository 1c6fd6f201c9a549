//! The soak run (ignored: it takes 10 minutes by default, an hour or more
//! for a tournament day). `pcs up` with four simulated cameras; every 30 s
//! one of camera 1's stages is SIGKILLed (in turn acquire, transform,
//! filter, publish); every datagram passes a relay on loopback that drops
//! 5 % of them before an in-process client. Every minute, 15 s after a
//! kill, it samples each process's RSS (private and shared-memory parts)
//! and open file descriptors and the instance's `/dev/shm` entries. At the end it prints, per camera, the
//! continuity of the merged stream (frames, partial frames, missed,
//! incomplete, points delivered, longest gap), per process the RSS, its
//! private part with its slope after warm-up (least squares over the
//! samples) and its shared-memory part, the range of its descriptors, the range of `/dev/shm` entries, the
//! restarts, and the stale resources.
//!
//! `PCS_SOAK_SECONDS=3600 cargo test --release -p pcs-tests --test soak -- --ignored --nocapture`

use std::collections::BTreeMap;
use std::net::{Ipv4Addr, SocketAddrV4, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use pcs_client::{CameraEndpoint, Client, ClientConfig};
use pcs_tests::{
    Watched, child_processes, remove_instance_domain, rss_mb, stale_resources, test_endpoints,
    unique_instance, up_args,
};

const CAMERAS: [u16; 4] = [1, 2, 3, 4];
const KILL_EVERY: Duration = Duration::from_secs(30);
/// One datagram in `LOSS_IN` is dropped.
const LOSS_IN: u64 = 20;

/// Forwards `from`'s datagrams to `to` on loopback, dropping one in
/// [`LOSS_IN`] at random. Returns (forwarded, dropped) counters.
fn relay(from: CameraEndpoint, to: CameraEndpoint, stop: Arc<AtomicBool>) -> Arc<[AtomicU64; 2]> {
    let counts = Arc::new([AtomicU64::new(0), AtomicU64::new(0)]);
    let c = Arc::clone(&counts);
    let input = UdpSocket::bind((from.group, from.port)).expect("relay input");
    input
        .join_multicast_v4(&from.group, &Ipv4Addr::LOCALHOST)
        .expect("relay joins");
    input
        .set_read_timeout(Some(Duration::from_millis(100)))
        .expect("timeout");
    let output = socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::DGRAM, None)
        .expect("relay output");
    output
        .set_multicast_if_v4(&Ipv4Addr::LOCALHOST)
        .expect("loopback only");
    output.set_multicast_loop_v4(true).expect("loop");
    output
        .set_multicast_ttl_v4(0)
        .expect("ttl 0: this host only");
    output
        .bind(&SocketAddrV4::new(Ipv4Addr::LOCALHOST, 0).into())
        .expect("bind");
    let dest: socket2::SockAddr = SocketAddrV4::new(to.group, to.port).into();
    std::thread::spawn(move || {
        let mut buf = [0u8; 2048];
        let mut rng = 0x9E37_79B9_7F4A_7C15u64 ^ u64::from(from.camera_id);
        while !stop.load(Ordering::Relaxed) {
            let Ok(n) = input.recv(&mut buf) else {
                continue;
            };
            // xorshift64
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            if rng.is_multiple_of(LOSS_IN) {
                c[1].fetch_add(1, Ordering::Relaxed);
            } else if output.send_to(&buf[..n], &dest).is_ok() {
                c[0].fetch_add(1, Ordering::Relaxed);
            }
        }
    });
    counts
}

/// Samples are not used for slopes before this much of the run has passed:
/// shared-memory pools are mapped page by page as they are first used.
const WARM_UP: Duration = Duration::from_secs(300);

/// pcs up and each of its stages, by name, with their pids.
fn processes_of(up: &Watched) -> BTreeMap<String, i32> {
    let up_pid = up.process.child.id();
    let mut out = BTreeMap::new();
    out.insert("pcs up".to_string(), up_pid as i32);
    for (pid, cmd) in child_processes(up_pid) {
        let mut words = cmd.split_whitespace().skip(1);
        let (stage, camera) = (words.next().unwrap_or("?"), words.nth(1).unwrap_or("?"));
        out.insert(format!("camera {camera} {stage}"), pid);
    }
    out
}

fn open_fds(pid: i32) -> Option<usize> {
    Some(std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count())
}

/// The instance's entries in `/dev/shm`.
fn shm_entries(instance: &str) -> usize {
    let prefix = pcs_frame::channel::instance_prefix(instance);
    std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .count()
}

/// A `/proc/PID/status` memory line (`RssAnon`, `RssShmem`) in MiB.
fn status_mb(pid: i32, key: &str) -> Option<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with(key))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// One minute's figures. Of the resident memory, `private_mb` (RssAnon) is
/// the process's own heap and stacks, where a leak shows; the shared-memory
/// pools' pages (RssShmem) count once touched, and a pool sample a stage
/// loans only now and then is touched late, so that part creeps up to the
/// pools' size without being a leak.
struct Sample {
    at: Duration,
    rss_mb: BTreeMap<String, f64>,
    private_mb: BTreeMap<String, f64>,
    shared_mb: BTreeMap<String, f64>,
    fds: BTreeMap<String, usize>,
    shm: usize,
}

fn sample(up: &Watched, instance: &str, at: Duration) -> Sample {
    let processes = processes_of(up);
    Sample {
        at,
        rss_mb: processes
            .iter()
            .filter_map(|(n, p)| Some((n.clone(), rss_mb(*p)?)))
            .collect(),
        private_mb: processes
            .iter()
            .filter_map(|(n, p)| Some((n.clone(), status_mb(*p, "RssAnon:")?)))
            .collect(),
        shared_mb: processes
            .iter()
            .filter_map(|(n, p)| Some((n.clone(), status_mb(*p, "RssShmem:")?)))
            .collect(),
        fds: processes
            .iter()
            .filter_map(|(n, p)| Some((n.clone(), open_fds(*p)?)))
            .collect(),
        shm: shm_entries(instance),
    }
}

/// Least-squares slope of `(t, y)` in y-units per hour.
fn slope_per_hour(points: &[(f64, f64)]) -> Option<f64> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let (mt, my) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), (t, y)| (a + t / n, b + y / n));
    let (sty, stt) = points.iter().fold((0.0, 0.0), |(a, b), (t, y)| {
        (a + (t - mt) * (y - my), b + (t - mt) * (t - mt))
    });
    (stt > 0.0).then(|| sty / stt * 3600.0)
}

#[derive(Default, Debug)]
struct Continuity {
    frames: u64,
    /// Of `frames`, those merged with some datagrams lost.
    partial: u64,
    last_seq: Option<u32>,
    last_at: Option<Instant>,
    longest_gap: Duration,
}

#[test]
#[ignore = "a 10-minute soak run; see the module docs"]
fn soak_with_stage_kills_and_packet_loss() {
    let seconds: u64 = std::env::var("PCS_SOAK_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(600);
    let instance = unique_instance("soak");
    let published = test_endpoints(217, &CAMERAS);
    let relayed = test_endpoints(219, &CAMERAS);
    let stop = Arc::new(AtomicBool::new(false));
    let relays: Vec<_> = published
        .iter()
        .zip(&relayed)
        .map(|(f, t)| relay(*f, *t, Arc::clone(&stop)))
        .collect();
    let client = Client::start(ClientConfig::new(relayed.clone())).expect("client");
    let mut up = Watched::spawn(&up_args(&instance, &published));

    let mut continuity: BTreeMap<u16, Continuity> = BTreeMap::new();
    let watch = |client: &Client, until: Instant, continuity: &mut BTreeMap<u16, Continuity>| {
        while Instant::now() < until {
            let Some(m) = client.recv_timeout(Duration::from_millis(50)) else {
                continue;
            };
            let now = Instant::now();
            for f in &m.frames {
                let c = continuity.entry(f.camera_id).or_default();
                if c.last_seq == Some(f.frame_seq) {
                    continue;
                }
                if let Some(t) = c.last_at {
                    c.longest_gap = c.longest_gap.max(now - t);
                }
                c.frames += 1;
                c.partial += u64::from(f.is_partial());
                c.last_seq = Some(f.frame_seq);
                c.last_at = Some(now);
            }
        }
    };
    // Warm up, then the figures at the start.
    watch(
        &client,
        Instant::now() + Duration::from_secs(10),
        &mut BTreeMap::new(),
    );
    let stats_start = client.stats();
    let started = Instant::now();
    let end = started + Duration::from_secs(seconds);
    let stages = ["acquire", "transform", "filter", "publish"];
    let mut kills = 0usize;
    let mut samples = vec![sample(&up, &instance, Duration::ZERO)];
    while Instant::now() < end {
        let half = (Instant::now() + KILL_EVERY / 2).min(end);
        watch(&client, half, &mut continuity);
        if kills.is_multiple_of(2) {
            samples.push(sample(&up, &instance, started.elapsed()));
        }
        let next = (Instant::now() + KILL_EVERY / 2).min(end);
        watch(&client, next, &mut continuity);
        if Instant::now() >= end {
            break;
        }
        let stage = stages[kills % stages.len()];
        let pattern = format!(" {stage} --camera 1 ");
        if let Some((pid, _)) = child_processes(up.process.child.id())
            .into_iter()
            .find(|(_, c)| c.contains(&pattern))
        {
            kill(Pid::from_raw(pid), Signal::SIGKILL).expect("SIGKILL");
            kills += 1;
        }
    }
    // Not one of the minute samples: it may fall just after a kill.
    let at_end = sample(&up, &instance, started.elapsed());
    let stats_end = client.stats();
    let restarts: Vec<String> = up
        .stderr_lines()
        .into_iter()
        .map(|(_, l)| l)
        .filter(|l| l.contains("stage restarted"))
        .collect();
    let status = up
        .process
        .terminate(Duration::from_secs(15))
        .expect("pcs up stops");
    stop.store(true, Ordering::Relaxed);
    client.stop();
    std::thread::sleep(Duration::from_millis(500));
    let left = stale_resources(&instance);
    remove_instance_domain(&instance);

    println!(
        "soak: {seconds} s, {kills} stage kills (camera 1, every {KILL_EVERY:?}), 1 in {LOSS_IN} datagrams dropped"
    );
    for (i, r) in relays.iter().enumerate() {
        println!(
            "  relay camera {}: {} forwarded, {} dropped",
            i + 1,
            r[0].load(Ordering::Relaxed),
            r[1].load(Ordering::Relaxed)
        );
    }
    for camera in CAMERAS {
        let (a, b) = (&stats_start.cameras[&camera], &stats_end.cameras[&camera]);
        let c = continuity.get(&camera);
        println!(
            "  camera {camera}{}: {} frames ({} partial) in the merged stream, longest gap {:?}; \
             client: {} missed, {} incomplete, {} lost datagrams, {:.1} % of points delivered, \
             {} stream restarts",
            if camera == 1 { " (killed)" } else { "" },
            c.map_or(0, |c| c.frames),
            c.map_or(0, |c| c.partial),
            c.map_or(Duration::ZERO, |c| c.longest_gap),
            b.missed_frames - a.missed_frames,
            b.incomplete_frames - a.incomplete_frames,
            b.lost_packets - a.lost_packets,
            100.0 * b.delivered_points_fraction,
            b.stream_restarts - a.stream_restarts,
        );
    }
    let warm: Vec<&Sample> = samples.iter().filter(|s| s.at >= WARM_UP).collect();
    let mut slopes = BTreeMap::new();
    println!(
        "  per process, MiB first → last sample: RSS; private (RssAnon) and its slope after {} s warm-up; \
         shared memory (RssShmem); open descriptors min–max ({} samples):",
        WARM_UP.as_secs(),
        samples.len()
    );
    let (first, last) = (&samples[0], &samples[samples.len() - 1]);
    for name in first.rss_mb.keys() {
        let of = |m: &BTreeMap<String, f64>| m.get(name).copied().unwrap_or(f64::NAN);
        let points: Vec<(f64, f64)> = warm
            .iter()
            .filter_map(|s| Some((s.at.as_secs_f64(), *s.private_mb.get(name)?)))
            .collect();
        let slope = slope_per_hour(&points);
        if let Some(m) = slope {
            slopes.insert(name.clone(), m);
        }
        let fds: Vec<usize> = samples
            .iter()
            .filter_map(|s| s.fds.get(name).copied())
            .collect();
        println!(
            "    {name:<20} RSS {:5.1} → {:5.1}; private {:5.1} → {:5.1}, slope {} MiB/h; shared {:5.1} → {:5.1}; fds {}–{}",
            of(&first.rss_mb),
            of(&last.rss_mb),
            of(&first.private_mb),
            of(&last.private_mb),
            slope.map_or("n/a".to_string(), |m| format!("{m:+.2}")),
            of(&first.shared_mb),
            of(&last.shared_mb),
            fds.iter().min().unwrap_or(&0),
            fds.iter().max().unwrap_or(&0),
        );
    }
    let shm: Vec<usize> = samples.iter().map(|s| s.shm).collect();
    println!(
        "  /dev/shm entries of the instance: {}–{} over {} samples",
        shm.iter().min().unwrap_or(&0),
        shm.iter().max().unwrap_or(&0),
        shm.len()
    );
    println!("  restarts: {}", restarts.len());
    for r in &restarts {
        println!("    {r}");
    }
    println!("  pcs up exited with {status}; stale resources at the end: {left:?}");

    assert!(status.success());
    assert_eq!(restarts.len(), kills, "every killed stage was restarted");
    assert!(left.is_empty(), "stale resources: {left:?}");
    for camera in [2u16, 3, 4] {
        let c = &continuity[&camera];
        assert!(
            c.frames > 0 && c.longest_gap < Duration::from_secs(5),
            "camera {camera}: {c:?}"
        );
    }
    assert!(
        restarts.iter().all(|l| l.contains(": camera 1 ")),
        "only camera 1 was killed: {restarts:?}"
    );
    for (name, start) in &first.rss_mb {
        // Camera 1's stages are new processes by now; the others must be flat.
        if let Some(end) = at_end.rss_mb.get(name)
            && !name.starts_with("camera 1 ")
        {
            assert!(end - start < 20.0, "{name}: RSS {start:.1} → {end:.1} MiB");
            if seconds >= 1800
                && let Some(m) = slopes.get(name)
            {
                assert!(m.abs() < 1.0, "{name}: private memory grows {m:+.2} MiB/h");
            }
            let fds: Vec<usize> = samples
                .iter()
                .filter_map(|s| s.fds.get(name).copied())
                .collect();
            assert!(
                fds.iter().max() == fds.iter().min(),
                "{name}: open descriptors {fds:?}"
            );
        }
    }
    let after_warm_up: Vec<usize> = warm.iter().map(|s| s.shm).collect();
    assert!(
        after_warm_up.iter().max() == after_warm_up.iter().min(),
        "/dev/shm entries {shm:?}"
    );
}
