//! `pcs bench --kinect2-decode`: the Kinect v2 depth decoder
//! (`pcs-kinect2-decode`) timed frame by frame on synthetic raw packets,
//! in this process, and with the `kinect2` feature libfreenect2's CPU depth
//! processor on the same packets and tables in the same run, so the two
//! figures share the machine's load.
//!
//! The packets and tables are the crate's seeded synthetic ones (seeds 1
//! to 3, those of its equivalence fixtures): a scene of readings from 0.3
//! to 11 m with noise, saturated, zero and weak pixels. Colour decoding
//! and registration are not measured yet (no such keys in the report).

use std::io::Write;
use std::time::{Duration, Instant};

use anyhow::Context;
use pcs_kinect2_decode::synthetic::{RawTables, synthetic_packet, synthetic_tables};
use pcs_kinect2_decode::{Config, Decoder, DepthIrFrame, DeviceTables};
use pcs_metrics::{Percentiles, TimeUnit, latency_histogram};
use serde::Serialize;

use crate::bench::BenchArgs;

/// Seeds of the packets decoded in turn.
const SEEDS: [u64; 3] = [1, 2, 3];

#[derive(Serialize)]
struct Kinect2DecodeReport {
    /// pcs's decoder, per frame.
    depth_ms: Percentiles,
    frames: u64,
    /// libfreenect2's CPU depth processor on the same packets, per frame
    /// (only when built with `kinect2`).
    #[serde(skip_serializing_if = "Option::is_none")]
    libfreenect2_cpu_ms: Option<Percentiles>,
    #[serde(skip_serializing_if = "Option::is_none")]
    libfreenect2_frames: Option<u64>,
    cores: Option<usize>,
    seconds: f64,
    max_depth_mm: f32,
}

struct Input {
    raw: RawTables,
    packet: Vec<u8>,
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
            Input { raw, packet }
        })
        .collect();
    let config = Config::default();
    let mut decoders = inputs
        .iter()
        .map(|i| {
            let r = &i.raw;
            let tables = DeviceTables::new(&r.p0_response, &r.x_table, &r.z_table, &r.lut)
                .context("synthetic tables")?;
            Ok(Decoder::new(&tables, config))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut out = DepthIrFrame::default();
    let mut histogram = latency_histogram(TimeUnit::Nanoseconds);
    let (mut frames, mut decoded) = (0u64, 0usize);
    let warmup = Duration::from_secs_f64(args.warmup_seconds);
    let measured = Duration::from_secs_f64(args.seconds);
    let start = Instant::now();
    while start.elapsed() < warmup + measured {
        let n = decoded % inputs.len();
        decoded += 1;
        let t = Instant::now();
        decoders[n]
            .decode(&inputs[n].packet, &mut out)
            .context("decoding a synthetic packet")?;
        let ns = t.elapsed().as_nanos() as u64;
        if start.elapsed() > warmup {
            let _ = histogram.record(ns);
            frames += 1;
        }
        std::hint::black_box(&out);
    }
    let (libfreenect2_cpu_ms, libfreenect2_frames) =
        match libfreenect2_cpu(&inputs, config.max_depth_mm, warmup, measured)? {
            Some((p, n)) => (Some(p), Some(n)),
            None => (None, None),
        };
    Ok(Kinect2DecodeReport {
        depth_ms: Percentiles::of(&histogram, TimeUnit::Nanoseconds, TimeUnit::Milliseconds),
        frames,
        libfreenect2_cpu_ms,
        libfreenect2_frames,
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
            "kinect2 depth decode (pcs), {} frames{}: p50 {:.2} ms  p99 {:.2} ms  max {:.2} ms",
            report.frames,
            args.cores
                .map(|c| format!(" on {c} core(s)"))
                .unwrap_or_default(),
            d.p50,
            d.p99,
            d.max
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
        let cli = Cli::parse_from([
            "bench",
            "--kinect2-decode",
            "--seconds",
            "0.3",
            "--warmup-seconds",
            "0",
        ]);
        let report = measure(&cli.bench).expect("the synthetic packets decode");
        assert!(report.frames > 0 && report.depth_ms.p50 > 0.0);
        let json: serde_json::Value = serde_json::to_value(&report).unwrap();
        let keys: Vec<&str> = json
            .as_object()
            .unwrap()
            .keys()
            .map(|k| k.as_str())
            .collect();
        assert!(keys.contains(&"depth_ms"), "{keys:?}");
        // Colour and registration are not measured yet: no keys for them.
        assert!(
            !keys
                .iter()
                .any(|k| k.starts_with("colour") || k.starts_with("registration"))
        );
        if !cfg!(feature = "kinect2") {
            assert!(!keys.contains(&"libfreenect2_cpu_ms"), "{keys:?}");
        }
    }
}
