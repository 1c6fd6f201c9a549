//! Time to decode the test colour JPEG (`tests/fixtures/colour-scene.jpg`,
//! 1920 × 1080 4:2:2, 488 kB) and to register it to synthetic depth (seed
//! 1), at full size and at the default (half) size, and zune-jpeg's
//! full-size decoding of it for comparison. libfreenect2's TurboJPEG
//! decode and `Registration::apply` on the same inputs:
//! `harness/make-fixtures.sh` prints them; `pcs bench --kinect2-decode`
//! measures all in one run.

use criterion::{Criterion, criterion_group, criterion_main};
use pcs_kinect2_decode::synthetic::{synthetic_camera_params, synthetic_depth_mm};
use pcs_kinect2_decode::{ColourDecoder, ColourScale, PIXELS, Registration};

fn colour(c: &mut Criterion) {
    let jpeg = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/colour-scene.jpg"
    ))
    .expect("the test JPEG");
    let mut full = ColourDecoder::with_scale(ColourScale::Full);
    c.bench_function("kinect2 colour decode, full size", |b| {
        b.iter(|| {
            full.decode(&jpeg).expect("the test JPEG decodes");
        })
    });
    // The default scale, half size, as registration reads it.
    let mut decoder = ColourDecoder::new();
    c.bench_function("kinect2 colour decode", |b| {
        b.iter(|| {
            decoder.decode(&jpeg).expect("the test JPEG decodes");
        })
    });
    // zune-jpeg, the workspace's other JPEG decoder, to full-size BGRA.
    let mut bgra = vec![0u8; 1920 * 1080 * 4];
    c.bench_function("zune-jpeg decode to BGRA", |b| {
        b.iter(|| {
            use zune_jpeg::zune_core::{bytestream::ZCursor, colorspace::ColorSpace};
            let options = zune_jpeg::zune_core::options::DecoderOptions::default()
                .jpeg_set_out_colorspace(ColorSpace::BGRA);
            let mut d = zune_jpeg::JpegDecoder::new_with_options(ZCursor::new(&jpeg), options);
            d.decode_into(&mut bgra).expect("the test JPEG decodes");
        })
    });
    let (ir, params) = synthetic_camera_params(1);
    let registration = Registration::new(&ir, &params);
    let depth = synthetic_depth_mm(1);
    let image = decoder.decode(&jpeg).expect("the test JPEG decodes");
    let mut undistorted = vec![0f32; PIXELS];
    let mut registered = vec![[0u8; 4]; PIXELS];
    c.bench_function("kinect2 registration", |b| {
        b.iter(|| {
            registration
                .apply(image, &depth, &mut undistorted, &mut registered)
                .expect("whole buffers")
        })
    });
}

criterion_group!(benches, colour);
criterion_main!(benches);
