//! Wall-clock time of the decoder per frame, as `pcs bench
//! --kinect2-decode` decodes: three decoders (seeds 1–3, three cameras'
//! tables) in turn, so each frame finds its tables out of cache as a
//! second camera would leave them.
//!
//! `passes [FRAMES] [KERNELS] [THREADS]`: FRAMES (default 60) after 6 of
//! warm-up; KERNELS `best` (default), `sse4.1` or `baseline`
//! ([`Kernels`]); THREADS 1 (default) or 2
//! ([`Decoder::split_over_two_threads`]).
//! Prints p50, p99 and min in ms. For A/B of a change on a shared machine
//! prefer callgrind's instruction count of one frame
//! (`valgrind --tool=callgrind --toggle-collect='*Decoder*decode*'
//! passes 1`).

use pcs_kinect2_decode::synthetic::{synthetic_packet, synthetic_tables};
use pcs_kinect2_decode::{Config, Decoder, DepthIrFrame, DeviceTables, Kernels};

fn main() {
    let mut args = std::env::args().skip(1);
    let frames: usize = args
        .next()
        .map_or(60, |a| a.parse().expect("FRAMES: a number"));
    let kernels = match args.next().as_deref() {
        None | Some("best") => Kernels::Best,
        Some("sse4.1") => Kernels::Sse41,
        Some("baseline") => Kernels::Baseline,
        Some(other) => panic!("KERNELS: best, sse4.1 or baseline, not {other}"),
    };
    let two_threads = match args.next().as_deref() {
        None | Some("1") => false,
        Some("2") => true,
        Some(other) => panic!("THREADS: 1 or 2, not {other}"),
    };
    let mut cameras: Vec<(Decoder, Vec<u8>)> = (1..=3)
        .map(|seed| {
            let raw = synthetic_tables(seed);
            let tables = DeviceTables::new(&raw.p0_response, &raw.x_table, &raw.z_table, &raw.lut)
                .expect("synthetic tables");
            let decoder = Decoder::with_kernels(&tables, Config::default(), kernels)
                .split_over_two_threads(two_threads);
            (decoder, synthetic_packet(&raw, seed))
        })
        .collect();
    let mut out = DepthIrFrame::default();
    let warmup = if frames > 1 { 6 } else { 0 };
    let mut ms = Vec::with_capacity(frames);
    for n in 0..warmup + frames {
        let (decoder, packet) = &mut cameras[n % 3];
        let t = std::time::Instant::now();
        decoder.decode(packet, &mut out).expect("a full packet");
        if n >= warmup {
            ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
        std::hint::black_box(&out);
    }
    ms.sort_by(f64::total_cmp);
    if let (Some(min), Some(_)) = (ms.first(), ms.last()) {
        let at = |q: f64| ms[((ms.len() - 1) as f64 * q).round() as usize];
        println!(
            "{kernels:?}, {} thread(s): {frames} frames, p50 {:.2} ms  p99 {:.2} ms  min {min:.2} ms",
            if two_threads { 2 } else { 1 },
            at(0.5),
            at(0.99)
        );
    }
}
