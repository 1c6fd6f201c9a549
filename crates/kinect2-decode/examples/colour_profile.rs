//! Decodes the test colour JPEG and registers it, `FRAMES` times (default
//! 20) at the scale `SCALE` (full, half, quarter; default half), printing
//! the best time of each: for profiling
//! (`valgrind --tool=callgrind`, perf) and quick A/B runs. `EVICT_MB`
//! (default 0) writes a buffer that large between decoding and
//! registering, so that registration starts with caches as cold as in
//! `pcs bench`, where depth decoding and other cameras' maps run between.

use std::time::Instant;

use pcs_kinect2_decode::synthetic::{synthetic_camera_params, synthetic_depth_mm};
use pcs_kinect2_decode::{ColourDecoder, ColourScale, PIXELS, Registration};

fn main() {
    let frames: usize = std::env::var("FRAMES")
        .ok()
        .and_then(|f| f.parse().ok())
        .unwrap_or(20);
    let jpeg = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/colour-scene.jpg"
    ))
    .expect("the test JPEG");
    let (ir, params) = synthetic_camera_params(1);
    let registration = Registration::new(&ir, &params);
    let depth = synthetic_depth_mm(1);
    let scale = match std::env::var("SCALE").as_deref() {
        Ok("full") => ColourScale::Full,
        Ok("quarter") => ColourScale::Quarter,
        _ => ColourScale::Half,
    };
    let mut decoder = ColourDecoder::with_scale(scale);
    let mut undistorted = vec![0f32; PIXELS];
    let mut registered = vec![[0u8; 4]; PIXELS];
    let evict_bytes = std::env::var("EVICT_MB")
        .ok()
        .and_then(|mb| mb.parse::<usize>().ok())
        .unwrap_or(0)
        << 20;
    let mut evict = vec![0u8; evict_bytes];
    let (mut best_decode, mut best_register) = (f64::MAX, f64::MAX);
    for _ in 0..frames {
        let t = Instant::now();
        let image = decoder.decode(&jpeg).expect("the test JPEG decodes");
        let decoded = t.elapsed().as_secs_f64() * 1e3;
        for (k, line) in evict.chunks_mut(64).enumerate() {
            line[0] = k as u8;
        }
        std::hint::black_box(&mut evict);
        let t = Instant::now();
        registration
            .apply(image, &depth, &mut undistorted, &mut registered)
            .expect("whole buffers");
        let registered_ms = t.elapsed().as_secs_f64() * 1e3;
        best_decode = best_decode.min(decoded);
        best_register = best_register.min(registered_ms);
    }
    println!(
        "best of {frames} at {scale:?}: colour decode {best_decode:.2} ms, registration {best_register:.2} ms"
    );
}
