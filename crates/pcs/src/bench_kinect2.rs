//! `pcs bench --kinect2-decode`: the Kinect v2 depth decoder
//! (`pcs-kinect2-decode`) timed frame by frame on synthetic raw packets,
//! in this process, and with the `kinect2` feature libfreenect2's CPU depth
//! processor on the same packets and tables in the same run, so the two
//! figures share the machine's load.
//!
//! The packets and tables are the crate's seeded synthetic ones (seeds 1
//! to 3, those of its equivalence fixtures): a scene of readings from 0.3
//! to 11 m with noise, saturated, zero and weak pixels. Each frame also
//! decodes the crate's test colour JPEG (a rendered 1920 × 1080 4:2:2
//! scene of 488 kB, as the Kinect v2 sends) and registers it to the
//! frame's decoded depth with seeded camera parameters; with `kinect2`,
//! libfreenect2's TurboJPEG colour processor and `Registration::apply` do
//! the same on the same inputs, and TurboJPEG also decodes the JPEG at the
//! half and quarter sizes pcs can decode at (which libfreenect2 never
//! asks for), for a like-for-like colour figure.

use std::io::Write;
use std::time::{Duration, Instant};

use anyhow::Context;
use pcs_kinect2_decode::synthetic::{
    RawTables, synthetic_camera_params, synthetic_packet, synthetic_tables,
};
use pcs_kinect2_decode::{
    ColourCameraParams, Config, DecodeThreads, DeviceTables, FrameDecoder, IrCameraParams,
};
use pcs_metrics::{Percentiles, TimeUnit, latency_histogram};
use serde::Serialize;

use crate::bench::BenchArgs;
use crate::record::KINECT2_FPS;

/// Seeds of the packets (and camera parameters) decoded in turn.
const SEEDS: [u64; 3] = [1, 2, 3];

/// The colour JPEG every frame decodes (pcs-kinect2-decode's test JPEG;
/// its harness/README.md says how it was made).
const COLOUR_JPEG: &[u8] = include_bytes!("../../kinect2-decode/tests/fixtures/colour-scene.jpg");

/// A Kinect v2's frame interval.
const FRAME_INTERVAL_MS: f64 = 1000.0 / KINECT2_FPS;

#[derive(Serialize)]
struct Kinect2DecodeReport {
    /// pcs's depth decoder, per frame.
    depth_ms: Percentiles,
    /// pcs's colour JPEG decoder, per frame.
    colour_ms: Percentiles,
    /// pcs's registration of the colour to the frame's depth, per frame.
    registration_ms: Percentiles,
    /// Each whole frame as its caller waited for it: on one thread the
    /// three together, what one core spends on a Kinect v2 frame; on two,
    /// less than their sum.
    frame_ms: Percentiles,
    /// Threads each frame was decoded on (`--decode-threads`).
    decode_threads: u32,
    frames: u64,
    /// Bytes of the colour JPEG.
    colour_jpeg_bytes: usize,
    /// libfreenect2's CPU depth processor on the same packets, per frame
    /// (only when built with `kinect2`).
    #[serde(skip_serializing_if = "Option::is_none")]
    libfreenect2_cpu_ms: Option<Percentiles>,
    #[serde(skip_serializing_if = "Option::is_none")]
    libfreenect2_frames: Option<u64>,
    /// libfreenect2's TurboJPEG colour processor on the same JPEG, per
    /// frame (only when built with `kinect2`).
    #[serde(skip_serializing_if = "Option::is_none")]
    libfreenect2_colour_ms: Option<Percentiles>,
    /// libfreenect2's `Registration::apply` on the same colour and depth.
    #[serde(skip_serializing_if = "Option::is_none")]
    libfreenect2_registration_ms: Option<Percentiles>,
    /// TurboJPEG decoding the same JPEG to 960 × 540 BGRX (1/2 DCT
    /// scale, pcs's default size), per frame (only when built with
    /// `kinect2`).
    #[serde(skip_serializing_if = "Option::is_none")]
    turbojpeg_half_ms: Option<Percentiles>,
    /// TurboJPEG decoding it to 480 × 270 BGRX (1/4 DCT scale).
    #[serde(skip_serializing_if = "Option::is_none")]
    turbojpeg_quarter_ms: Option<Percentiles>,
    cores: Option<usize>,
    seconds: f64,
    max_depth_mm: f32,
}

struct Input {
    raw: RawTables,
    packet: Vec<u8>,
    ir: IrCameraParams,
    colour: ColourCameraParams,
}

/// Runs the decoder for `args.seconds` after `args.warmup_seconds` (and
/// libfreenect2 as long again, when built in), then prints the report.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    let report = measure(args)?;
    print(args, &report);
    Ok(())
}

fn measure(args: &BenchArgs) -> anyhow::Result<Kinect2DecodeReport> {
    let inputs: Vec<Input> = SEEDS
        .iter()
        .map(|&seed| {
            let raw = synthetic_tables(seed);
            let packet = synthetic_packet(&raw, seed);
            let (ir, colour) = synthetic_camera_params(seed);
            Input {
                raw,
                packet,
                ir,
                colour,
            }
        })
        .collect();
    let config = Config::default();
    let threads = DecodeThreads::from_count(args.decode_threads).unwrap_or_default();
    let mut decoders = inputs
        .iter()
        .map(|i| {
            let r = &i.raw;
            let tables = DeviceTables::new(&r.p0_response, &r.x_table, &r.z_table, &r.lut)
                .context("synthetic tables")?;
            Ok(FrameDecoder::new(
                &tables, config, &i.ir, &i.colour, threads,
            ))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let [mut depth_h, mut colour_h, mut registration_h, mut frame_h] =
        [(); 4].map(|_| latency_histogram(TimeUnit::Nanoseconds));
    let (mut frames, mut decoded) = (0u64, 0usize);
    let warmup = Duration::from_secs_f64(args.warmup_seconds);
    let measured = Duration::from_secs_f64(args.seconds);
    let start = Instant::now();
    while start.elapsed() < warmup + measured {
        let n = decoded % inputs.len();
        decoded += 1;
        decoders[n]
            .decode(&inputs[n].packet, COLOUR_JPEG)
            .context("decoding a synthetic packet and the colour JPEG")?;
        let t = decoders[n].timings();
        if start.elapsed() > warmup {
            let _ = depth_h.record(t.depth_ns);
            let _ = colour_h.record(t.colour_ns);
            let _ = registration_h.record(t.registration_ns);
            let _ = frame_h.record(t.frame_ns);
            frames += 1;
        }
    }
    // The depth libfreenect2's registration is timed on: the last frame's.
    let last_depth_mm = &decoders[(decoded + inputs.len() - 1) % inputs.len()]
        .decoded()
        .depth_mm;
    let ms = |h: &hdrhistogram::Histogram<u64>| {
        Percentiles::of(h, TimeUnit::Nanoseconds, TimeUnit::Milliseconds)
    };
    let (libfreenect2_cpu_ms, libfreenect2_frames) =
        match libfreenect2_cpu(&inputs, config.max_depth_mm, warmup, measured)? {
            Some((p, n)) => (Some(p), Some(n)),
            None => (None, None),
        };
    let theirs = libfreenect2_colour(&inputs, last_depth_mm, warmup, measured)?;
    Ok(Kinect2DecodeReport {
        depth_ms: ms(&depth_h),
        colour_ms: ms(&colour_h),
        registration_ms: ms(&registration_h),
        frame_ms: ms(&frame_h),
        decode_threads: threads.count(),
        frames,
        colour_jpeg_bytes: COLOUR_JPEG.len(),
        libfreenect2_cpu_ms,
        libfreenect2_frames,
        libfreenect2_colour_ms: theirs.as_ref().map(|t| t.colour),
        libfreenect2_registration_ms: theirs.as_ref().map(|t| t.registration),
        turbojpeg_half_ms: theirs.as_ref().map(|t| t.turbojpeg_half),
        turbojpeg_quarter_ms: theirs.as_ref().map(|t| t.turbojpeg_quarter),
        cores: args.cores,
        seconds: args.seconds,
        max_depth_mm: config.max_depth_mm,
    })
}

fn print(args: &BenchArgs, report: &Kinect2DecodeReport) {
    let mut stdout = std::io::stdout().lock();
    if args.json {
        let json = serde_json::to_string(&report).expect("report serialises");
        let _ = writeln!(stdout, "{json}");
    } else {
        let d = &report.depth_ms;
        let _ = writeln!(
            stdout,
            "kinect2 depth decode (pcs), {} frames{}{}: p50 {:.2} ms  p99 {:.2} ms  max {:.2} ms",
            report.frames,
            args.cores
                .map(|c| format!(" on {c} core(s)"))
                .unwrap_or_default(),
            if report.decode_threads == 2 {
                ", 2 decoding threads (colour beside depth)"
            } else {
                ""
            },
            d.p50,
            d.p99,
            d.max
        );
        let (c, r) = (&report.colour_ms, &report.registration_ms);
        let _ = writeln!(
            stdout,
            "colour JPEG decode (pcs, {} kB): p50 {:.2} ms  p99 {:.2} ms; registration: p50 {:.2} \
             ms  p99 {:.2} ms; together p50 {:.2} ms",
            report.colour_jpeg_bytes / 1000,
            c.p50,
            c.p99,
            r.p50,
            r.p99,
            c.p50 + r.p50
        );
        if let (Some(lc), Some(lr)) = (
            &report.libfreenect2_colour_ms,
            &report.libfreenect2_registration_ms,
        ) {
            let _ = writeln!(
                stdout,
                "libfreenect2 TurboJPEG decode, same JPEG: p50 {:.2} ms  p99 {:.2} ms; \
                 Registration::apply: p50 {:.2} ms  p99 {:.2} ms ({:.1}× pcs's together)",
                lc.p50,
                lc.p99,
                lr.p50,
                lr.p99,
                (lc.p50 + lr.p50) / (c.p50 + r.p50).max(1e-9)
            );
        }
        if let (Some(h), Some(q)) = (&report.turbojpeg_half_ms, &report.turbojpeg_quarter_ms) {
            let _ = writeln!(
                stdout,
                "TurboJPEG scaled decode, same JPEG: half size p50 {:.2} ms ({:.1}× pcs's), \
                 quarter size p50 {:.2} ms",
                h.p50,
                h.p50 / c.p50.max(1e-9),
                q.p50
            );
        }
        let f = &report.frame_ms;
        let _ = writeln!(
            stdout,
            "whole frame (depth, colour, registration): p50 {:.2} ms  p99 {:.2} ms, {:.0} % of \
             the {:.1} ms between frames at {KINECT2_FPS} fps",
            f.p50,
            f.p99,
            100.0 * f.p50 / FRAME_INTERVAL_MS,
            FRAME_INTERVAL_MS
        );
        match &report.libfreenect2_cpu_ms {
            Some(l) => {
                let _ = writeln!(
                    stdout,
                    "libfreenect2 CPU depth processor, same packets: p50 {:.2} ms  p99 {:.2} ms  \
                     ({:.1}× pcs's p50)",
                    l.p50,
                    l.p99,
                    l.p50 / d.p50.max(1e-9)
                );
            }
            None => {
                let _ = writeln!(
                    stdout,
                    "libfreenect2 not measured (build with --features kinect2 and LIBFREENECT2_SRC set)"
                );
            }
        }
    }
}

/// libfreenect2's CPU depth processor on the same inputs, per frame; None
/// when this binary has no libfreenect2.
#[cfg(feature = "kinect2")]
fn libfreenect2_cpu(
    inputs: &[Input],
    max_depth_mm: f32,
    warmup: Duration,
    measured: Duration,
) -> anyhow::Result<Option<(Percentiles, u64)>> {
    use pcs_acquire::kinect2::CpuDepthTiming;
    let mut histogram = latency_histogram(TimeUnit::Nanoseconds);
    let timers = inputs
        .iter()
        .map(|i| {
            let r = &i.raw;
            CpuDepthTiming::new(
                &r.p0_response,
                &r.x_table,
                &r.z_table,
                &r.lut,
                max_depth_mm / 1000.0,
            )
        })
        .collect::<Result<Vec<_>, String>>();
    let mut timers = match timers {
        Ok(t) => t,
        Err(e) => {
            // A kinect2 build without libfreenect2's source tree: pcs's
            // figure still stands on its own.
            eprintln!("libfreenect2 not measured: {e}");
            return Ok(None);
        }
    };
    let (mut frames, mut processed) = (0u64, 0usize);
    let start = Instant::now();
    while start.elapsed() < warmup + measured {
        let n = processed % inputs.len();
        processed += 1;
        let ns = timers[n]
            .process_ns(&inputs[n].packet)
            .map_err(anyhow::Error::msg)?;
        if start.elapsed() > warmup {
            let _ = histogram.record(ns);
            frames += 1;
        }
    }
    Ok(Some((
        Percentiles::of(&histogram, TimeUnit::Nanoseconds, TimeUnit::Milliseconds),
        frames,
    )))
}

#[cfg(not(feature = "kinect2"))]
fn libfreenect2_cpu(
    _: &[Input],
    _: f32,
    _: Duration,
    _: Duration,
) -> anyhow::Result<Option<(Percentiles, u64)>> {
    Ok(None)
}

/// libfreenect2's colour processor (TurboJPEG) on the same JPEG and its
/// `Registration::apply` of it to `depth_mm` with each input's camera
/// parameters, and TurboJPEG's scaled decodes, per frame; None when this
/// binary has no libfreenect2.
#[cfg(feature = "kinect2")]
fn libfreenect2_colour(
    inputs: &[Input],
    depth_mm: &[f32],
    warmup: Duration,
    measured: Duration,
) -> anyhow::Result<Option<TheirColour>> {
    use pcs_acquire::kinect2::ColourTiming;
    let timers = inputs
        .iter()
        .map(|i| {
            let ir = i.ir;
            let c = i.colour;
            ColourTiming::new(
                &[
                    ir.fx, ir.fy, ir.cx, ir.cy, ir.k1, ir.k2, ir.k3, ir.p1, ir.p2,
                ],
                &[
                    c.fx, c.fy, c.cx, c.cy, c.shift_d, c.shift_m, c.mx_x3y0, c.mx_x0y3, c.mx_x2y1,
                    c.mx_x1y2, c.mx_x2y0, c.mx_x0y2, c.mx_x1y1, c.mx_x1y0, c.mx_x0y1, c.mx_x0y0,
                    c.my_x3y0, c.my_x0y3, c.my_x2y1, c.my_x1y2, c.my_x2y0, c.my_x0y2, c.my_x1y1,
                    c.my_x1y0, c.my_x0y1, c.my_x0y0,
                ],
            )
        })
        .collect::<Result<Vec<_>, String>>();
    let mut timers = match timers {
        Ok(t) => t,
        Err(e) => {
            eprintln!("libfreenect2 colour not measured: {e}");
            return Ok(None);
        }
    };
    let [mut colour_h, mut registration_h, mut half_h, mut quarter_h] =
        [(); 4].map(|_| latency_histogram(TimeUnit::Nanoseconds));
    let mut processed = 0usize;
    let start = Instant::now();
    while start.elapsed() < warmup + measured {
        let n = processed % inputs.len();
        processed += 1;
        let colour_ns = timers[n]
            .decode_ns(COLOUR_JPEG)
            .map_err(anyhow::Error::msg)?;
        let registration_ns = timers[n]
            .register_ns(depth_mm)
            .map_err(anyhow::Error::msg)?;
        let half_ns = timers[n]
            .turbojpeg_scaled_ns(COLOUR_JPEG, 960, 540)
            .map_err(anyhow::Error::msg)?;
        let quarter_ns = timers[n]
            .turbojpeg_scaled_ns(COLOUR_JPEG, 480, 270)
            .map_err(anyhow::Error::msg)?;
        if start.elapsed() > warmup {
            let _ = colour_h.record(colour_ns);
            let _ = registration_h.record(registration_ns);
            let _ = half_h.record(half_ns);
            let _ = quarter_h.record(quarter_ns);
        }
    }
    let ms = |h: &hdrhistogram::Histogram<u64>| {
        Percentiles::of(h, TimeUnit::Nanoseconds, TimeUnit::Milliseconds)
    };
    Ok(Some(TheirColour {
        colour: ms(&colour_h),
        registration: ms(&registration_h),
        turbojpeg_half: ms(&half_h),
        turbojpeg_quarter: ms(&quarter_h),
    }))
}

#[cfg(not(feature = "kinect2"))]
fn libfreenect2_colour(
    _: &[Input],
    _: &[f32],
    _: Duration,
    _: Duration,
) -> anyhow::Result<Option<TheirColour>> {
    Ok(None)
}

/// libfreenect2's colour path and TurboJPEG's scaled decodes, per frame.
struct TheirColour {
    colour: Percentiles,
    registration: Percentiles,
    turbojpeg_half: Percentiles,
    turbojpeg_quarter: Percentiles,
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        bench: BenchArgs,
    }

    #[test]
    fn the_report_has_the_decoders_frames_and_only_measured_keys() {
        for threads in ["1", "2"] {
            report_on(threads);
        }
    }

    fn report_on(threads: &str) {
        let cli = Cli::parse_from([
            "bench",
            "--kinect2-decode",
            "--seconds",
            "0.3",
            "--warmup-seconds",
            "0",
            "--decode-threads",
            threads,
        ]);
        let report = measure(&cli.bench).expect("the synthetic packets decode");
        assert_eq!(report.decode_threads.to_string(), threads);
        assert!(report.frames > 0 && report.depth_ms.p50 > 0.0);
        assert!(report.colour_ms.p50 > 0.0 && report.registration_ms.p50 > 0.0);
        let json: serde_json::Value = serde_json::to_value(&report).unwrap();
        let keys: Vec<&str> = json
            .as_object()
            .unwrap()
            .keys()
            .map(|k| k.as_str())
            .collect();
        assert_eq!(json["decode_threads"].to_string(), threads);
        for key in ["depth_ms", "colour_ms", "registration_ms", "frame_ms"] {
            assert!(keys.contains(&key), "{keys:?}");
            for p in ["p50", "p90", "p99", "max"] {
                assert!(json[key][p].as_f64().is_some(), "{key}.{p}");
            }
        }
        // Each frame takes at least its depth time (on two threads the
        // colour runs beside it), and at most the three slowest (within
        // the histograms' 0.1 % rounding).
        let (d, c, r, f) = (
            &report.depth_ms,
            &report.colour_ms,
            &report.registration_ms,
            &report.frame_ms,
        );
        assert!(f.p50 >= d.p50 && f.p50 >= c.p50, "{f:?} {d:?} {c:?}");
        assert!(f.max <= (d.max + c.max + r.max) * 1.01, "{f:?}");
        if !cfg!(feature = "kinect2") {
            assert!(
                !keys
                    .iter()
                    .any(|k| k.starts_with("libfreenect2") || k.starts_with("turbojpeg")),
                "{keys:?}"
            );
        }
    }
}
