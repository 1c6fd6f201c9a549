//! `pcs bench`: the real stage processes of N cameras over iceoryx2, timed
//! frame by frame.
//!
//! Every frame `publish` sends is reported on the camera's `published` hop
//! with the timestamps each stage wrote into it; the benchmark taps those
//! reports, so every figure comes from the processes a field PC runs, not
//! from an in-process imitation. In the same run it times a plain copy of
//! one frame's depth and colour buffers, the memory-bandwidth floor every
//! other figure can be read against.

use std::collections::BTreeMap;
use std::io::Write;
use std::net::Ipv4Addr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use hdrhistogram::Histogram;
use pcs_frame::channel::{FrameReceiver, Shm};
use pcs_frame::{DepthFrame, PublishedRecord, Stage, service};
use pcs_metrics::{Percentiles, TimeUnit, latency_histogram};
use serde::Serialize;

use crate::children::{
    StagePlan, StageProcess, Statuses, clock_ticks_per_s, cpu_ticks, peak_rss_mb, stop_children,
};

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Number of cameras (ids 1..=N; simulated positions repeat after 4).
    #[arg(long, default_value_t = 4)]
    pub cameras: u16,
    /// Measured time, after the warm-up.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Warm-up before measuring (processes start, caches fill).
    #[arg(long, default_value_t = 2.0)]
    pub warmup_seconds: f64,
    /// Frames per second per camera; 0 = as fast as the slowest stage takes them.
    #[arg(long, default_value_t = 30.0)]
    pub rate: f64,
    /// Pin every process to the first N cores (1 ≈ a weak field PC).
    #[arg(long)]
    pub cores: Option<usize>,
    #[command(flatten)]
    pub cpu_latency: crate::cpu_latency::CpuLatencyArgs,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Shared-memory instance of the benchmark's processes.
    #[arg(long, default_value = "bench")]
    pub instance: String,
    /// Instead of the pipeline, time the Kinect v2 depth decoder on
    /// synthetic raw packets (and, built with `kinect2`, libfreenect2's CPU
    /// depth processor on the same packets): `depth_ms` per frame.
    #[arg(long)]
    pub kinect2_decode: bool,
    /// With `--kinect2-decode`: decode each frame on N threads, 1 or 2,
    /// as acquire's `--decode-threads` does (2: the colour JPEG beside the
    /// depth, the depth split over two threads; give `--cores 2`).
    #[arg(long, value_name = "N", default_value_t = 1,
          value_parser = clap::value_parser!(u32).range(1..=2))]
    pub decode_threads: u32,
}

/// Bench times every hop in nanoseconds and reports microseconds.
fn histogram() -> Histogram<u64> {
    latency_histogram(TimeUnit::Nanoseconds)
}

fn percentiles_us(h: &Histogram<u64>) -> Percentiles {
    Percentiles::of(h, TimeUnit::Nanoseconds, TimeUnit::Microseconds)
}

#[derive(Serialize)]
pub struct StageReport {
    pub process_us: Percentiles,
    pub hop_us: Percentiles,
    pub dropped: u64,
    /// All processes of this stage together, % of one core.
    pub cpu_percent: f64,
    /// Largest peak RSS among this stage's processes.
    pub rss_mb: f64,
}

#[derive(Serialize)]
pub struct ProcessReport {
    pub camera: u16,
    pub stage: String,
    pub cpu_percent: f64,
    pub rss_mb: f64,
}

#[derive(Serialize)]
pub struct BenchReport {
    pub stages: BTreeMap<String, StageReport>,
    pub end_to_end_us: Percentiles,
    /// Frames published per second, per camera (mean over cameras).
    pub fps: f64,
    pub frame_copy_us: f64,
    pub cameras: u16,
    pub rate: f64,
    pub cores: Option<usize>,
    pub cpu_latency_us: Option<u32>,
    pub seconds: f64,
    pub frames: u64,
    pub total_cpu_percent: f64,
    pub processes: Vec<ProcessReport>,
}

/// The memory-bandwidth floor: p50 of copying one 512×424 frame's depth and
/// colour buffers.
fn frame_copy_us() -> f64 {
    let mut source = DepthFrame::boxed_zeroed();
    source.header.width = 512;
    source.header.height = 424;
    let mut sim = pcs_sim::SimulatedKinect::paper_camera(1).expect("camera 1");
    let (d, c) = source.pixels_mut();
    sim.render(0, d, c);
    let mut target = DepthFrame::boxed_zeroed();
    target.header = source.header;
    let mut h = histogram();
    for _ in 0..300 {
        let start = Instant::now();
        let (d, c) = source.pixels();
        let (td, tc) = target.pixels_mut();
        td.copy_from_slice(std::hint::black_box(d));
        tc.copy_from_slice(std::hint::black_box(c));
        let _ = h.record(start.elapsed().as_nanos() as u64);
    }
    std::hint::black_box(&target);
    percentiles_us(&h).p50
}

fn pin_to_cores(cores: usize) -> anyhow::Result<()> {
    let available = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    if cores == 0 || cores > available {
        bail!("--cores {cores}: this machine has {available}");
    }
    let mut set = nix::sched::CpuSet::new();
    for c in 0..cores {
        set.set(c).context("--cores")?;
    }
    // Children inherit the affinity of the process that starts them.
    nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set)
        .context("pinning to --cores")?;
    Ok(())
}

/// Simulated position for a camera id: the paper has four, they repeat.
fn sim_position(camera: u16) -> u16 {
    (camera - 1) % 4 + 1
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    if args.cameras == 0 || args.cameras > 64 {
        bail!("--cameras {}: must be 1–64", args.cameras);
    }
    for (name, v) in [
        ("--seconds", args.seconds),
        ("--warmup-seconds", args.warmup_seconds),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            bail!("{name} {v}: must be a non-negative number");
        }
    }
    if args.seconds == 0.0 {
        bail!("--seconds 0: nothing would be measured");
    }
    if !(args.rate.is_finite() && args.rate >= 0.0) {
        bail!("--rate {}: frames per second, ≥ 0", args.rate);
    }
    pcs_frame::channel::instance_config(&args.instance).context("--instance")?;
    if let Some(c) = args.cores {
        pin_to_cores(c)?;
    }
    if args.kinect2_decode {
        return crate::bench_kinect2::run(&args);
    }
    if args.decode_threads != 1 {
        bail!(
            "--decode-threads {}: only with --kinect2-decode (the pipeline's sources decode nothing)",
            args.decode_threads
        );
    }
    let _latency = args.cpu_latency.hold()?;
    let stop = crate::stop_on_signals()?;

    let frame_copy_us = frame_copy_us();
    let run_dir = std::env::temp_dir().join(format!("pcs-bench-{}", std::process::id()));
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    let result = measure(&args, &run_dir, &stop, frame_copy_us);
    let _ = std::fs::remove_dir_all(&run_dir);
    let report = result?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&report).expect("report serialises")
        );
    } else {
        print_table(&report);
    }
    Ok(())
}

fn measure(
    args: &BenchArgs,
    run_dir: &std::path::Path,
    stop: &AtomicBool,
    frame_copy_us: f64,
) -> anyhow::Result<BenchReport> {
    let shm = Shm::open(&args.instance, "bench")?;
    let cameras: Vec<u16> = (1..=args.cameras).collect();
    let mut taps: Vec<FrameReceiver<PublishedRecord>> = cameras
        .iter()
        .map(|&c| shm.receiver::<PublishedRecord>(&service::published_of(c)))
        .collect::<Result<_, _>>()?;

    let statuses: Statuses = Arc::default();
    let mut children: Vec<StageProcess> = Vec::new();
    for &camera in &cameras {
        let position = sim_position(camera);
        let calibration = run_dir.join(format!("camera{camera}.toml"));
        std::fs::write(
            &calibration,
            pcs_acquire::simulated_calibration(position)?.to_toml(),
        )
        .with_context(|| format!("writing {}", calibration.display()))?;
        let mut plan = StagePlan::new(camera, &args.instance, calibration);
        plan.publish.interface = Ipv4Addr::LOCALHOST;
        plan.publish.ttl = 0;
        // Away from the defaults, so a running client is not disturbed.
        plan.publish.group = Some(Ipv4Addr::new(239, 255, 77, camera as u8));
        plan.publish.port = Some(47700 + camera);
        plan.acquire.sim_camera = Some(position);
        plan.acquire.fps = Some(args.rate);
        for stage in [
            Stage::Publish,
            Stage::Filter,
            Stage::Transform,
            Stage::Acquire,
        ] {
            match StageProcess::spawn(&plan, stage, &statuses) {
                Ok(p) => children.push(p),
                Err(e) => {
                    stop_children(&mut children);
                    return Err(e);
                }
            }
        }
    }
    let result = sample(
        args,
        &mut taps,
        &mut children,
        &statuses,
        stop,
        frame_copy_us,
    );
    stop_children(&mut children);
    result
}

fn dropped_by_stage(statuses: &Statuses) -> BTreeMap<Stage, u64> {
    let mut out = BTreeMap::new();
    for ((_, stage), s) in statuses.lock().expect("status lock").iter() {
        *out.entry(*stage).or_insert(0) += s.dropped;
    }
    out
}

fn sample(
    args: &BenchArgs,
    taps: &mut [FrameReceiver<PublishedRecord>],
    children: &mut [StageProcess],
    statuses: &Statuses,
    stop: &AtomicBool,
    frame_copy_us: f64,
) -> anyhow::Result<BenchReport> {
    let drain = |taps: &mut [FrameReceiver<PublishedRecord>],
                 mut f: Box<dyn FnMut(&PublishedRecord) + '_>|
     -> anyhow::Result<()> {
        for tap in taps.iter_mut() {
            while let Some(s) = tap.receive()? {
                f(s.payload());
            }
        }
        Ok(())
    };
    let check_alive = |children: &mut [StageProcess]| -> anyhow::Result<()> {
        for p in children.iter_mut() {
            if let Ok(Some(status)) = p.child.try_wait() {
                bail!("camera {} {} stage exited ({status})", p.camera, p.stage);
            }
        }
        Ok(())
    };

    let warmup_end = Instant::now() + Duration::from_secs_f64(args.warmup_seconds);
    while Instant::now() < warmup_end && !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(20));
        drain(taps, Box::new(|_| {}))?;
        check_alive(children)?;
    }
    // The first status lines arrive a second after start; drops before the
    // window are subtracted.
    let dropped_before = dropped_by_stage(statuses);
    let cpu_before: Vec<Option<u64>> = children.iter().map(|p| cpu_ticks(p.pid())).collect();
    let started = Instant::now();
    let end = started + Duration::from_secs_f64(args.seconds);

    let mut process: BTreeMap<Stage, Histogram<u64>> =
        Stage::ALL.iter().map(|s| (*s, histogram())).collect();
    let mut hop: BTreeMap<Stage, Histogram<u64>> =
        Stage::ALL.iter().map(|s| (*s, histogram())).collect();
    let mut end_to_end = histogram();
    let mut frames = 0u64;
    while Instant::now() < end && !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(10));
        drain(
            taps,
            Box::new(|r: &PublishedRecord| {
                frames += 1;
                let t = &r.header.times;
                let mut previous_done = None;
                for stage in Stage::ALL {
                    let s = t.stamp(stage);
                    let _ = process
                        .get_mut(&stage)
                        .expect("every stage")
                        .record(s.done_ns.saturating_sub(s.received_ns).max(1));
                    if let Some(done) = previous_done {
                        let _ = hop
                            .get_mut(&stage)
                            .expect("every stage")
                            .record(s.received_ns.saturating_sub(done).max(1));
                    }
                    previous_done = Some(s.done_ns);
                }
                let _ = end_to_end.record(
                    t.published
                        .done_ns
                        .saturating_sub(r.header.capture_time_ns)
                        .max(1),
                );
            }),
        )?;
        check_alive(children)?;
    }
    let seconds = started.elapsed().as_secs_f64();
    // Let the next status lines (once a second) report the window's drops.
    std::thread::sleep(Duration::from_millis(1100));
    let dropped_after = dropped_by_stage(statuses);

    let ticks = clock_ticks_per_s();
    let mut processes = Vec::new();
    let mut stage_cpu: BTreeMap<Stage, f64> = BTreeMap::new();
    let mut stage_rss: BTreeMap<Stage, f64> = BTreeMap::new();
    for (p, before) in children.iter().zip(&cpu_before) {
        let cpu = match (before, cpu_ticks(p.pid())) {
            (Some(b), Some(a)) => a.saturating_sub(*b) as f64 / ticks / seconds * 100.0,
            _ => 0.0,
        };
        let rss = peak_rss_mb(p.pid()).unwrap_or(0.0);
        *stage_cpu.entry(p.stage).or_insert(0.0) += cpu;
        let r = stage_rss.entry(p.stage).or_insert(0.0);
        *r = r.max(rss);
        processes.push(ProcessReport {
            camera: p.camera,
            stage: p.stage.name().to_owned(),
            cpu_percent: cpu,
            rss_mb: rss,
        });
    }
    let stages = Stage::ALL
        .iter()
        .map(|&s| {
            let dropped = dropped_after
                .get(&s)
                .copied()
                .unwrap_or(0)
                .saturating_sub(dropped_before.get(&s).copied().unwrap_or(0));
            (
                s.name().to_owned(),
                StageReport {
                    process_us: percentiles_us(&process[&s]),
                    hop_us: percentiles_us(&hop[&s]),
                    dropped,
                    cpu_percent: stage_cpu.get(&s).copied().unwrap_or(0.0),
                    rss_mb: stage_rss.get(&s).copied().unwrap_or(0.0),
                },
            )
        })
        .collect();
    Ok(BenchReport {
        stages,
        end_to_end_us: percentiles_us(&end_to_end),
        fps: frames as f64 / seconds / f64::from(args.cameras),
        frame_copy_us,
        cameras: args.cameras,
        rate: args.rate,
        cores: args.cores,
        cpu_latency_us: args.cpu_latency.cpu_latency_us,
        seconds,
        frames,
        total_cpu_percent: stage_cpu.values().sum(),
        processes,
    })
}

fn print_table(r: &BenchReport) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(
        out,
        "pcs bench: {} cameras, rate {}, {:.1} s, {} frames, {:.1} fps per camera{}",
        r.cameras,
        if r.rate == 0.0 {
            "max".to_string()
        } else {
            format!("{} fps", r.rate)
        },
        r.seconds,
        r.frames,
        r.fps,
        r.cores
            .map(|c| format!(", pinned to {c} core(s)"))
            .unwrap_or_default()
            + &r.cpu_latency_us
                .map(|us| format!(", CPU wake-up latency held at {us} µs"))
                .unwrap_or_default()
    );
    let _ = writeln!(
        out,
        "{:<10} {:>9} {:>9} {:>9} {:>9} | {:>8} {:>8} {:>8} {:>8} | {:>7} {:>7} {:>7}",
        "stage",
        "proc p50",
        "p90",
        "p99",
        "max",
        "hop p50",
        "p99",
        "max",
        "×copy",
        "dropped",
        "cpu %",
        "rss MB"
    );
    for stage in Stage::ALL {
        let s = &r.stages[stage.name()];
        let _ = writeln!(
            out,
            "{:<10} {:>9.1} {:>9.1} {:>9.1} {:>9.1} | {:>8.1} {:>8.1} {:>8.1} {:>8.1} | {:>7} {:>7.1} {:>7.1}",
            stage.name(),
            s.process_us.p50,
            s.process_us.p90,
            s.process_us.p99,
            s.process_us.max,
            s.hop_us.p50,
            s.hop_us.p99,
            s.hop_us.max,
            s.process_us.p50 / r.frame_copy_us.max(0.001),
            s.dropped,
            s.cpu_percent,
            s.rss_mb
        );
    }
    let e = &r.end_to_end_us;
    let _ = writeln!(
        out,
        "capture → last datagram sent (µs): p50 {:.1}  p90 {:.1}  p99 {:.1}  max {:.1}",
        e.p50, e.p90, e.p99, e.max
    );
    let _ = writeln!(
        out,
        "frame copy (depth + colour, 512×424): {:.1} µs; all stage processes: {:.1} % of one core",
        r.frame_copy_us, r.total_cpu_percent
    );
}
