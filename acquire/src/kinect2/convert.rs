//! libfreenect2's registered frames as a [`crate::Source`] writes them:
//! depth in whole mm and `Rgb8` colour, in plain Rust (no `unsafe`, no
//! library), so it is built and tested without the `kinect2` feature and
//! without libfreenect2.
//!
//! What comes in is what `Registration::apply` gives for one frame, both
//! 512 × 424, row-major: the undistorted depth as `f32` mm (the library
//! calls "non-positive, NaN and infinity" invalid) and the colour
//! registered to it as BGRX, 4 bytes a pixel (0 where no colour pixel
//! lands).
//!
//! libfreenect2's images are mirrored (its issue #172: every image, as the
//! Windows SDK's): column 0 is the right edge of the scene seen from
//! behind the camera, and its IR intrinsics are those of the mirrored
//! image. pcs's frames are not (the simulator, calibration and the
//! transform's pinhole all take x to the right), so each row is reversed
//! here and the principal point moved with it ([`intrinsics`]). What it is
//! not: no undistortion or registration (the library does both), no
//! geometry.

use pcs_geometry::{Intrinsics, Rgb8};

/// The size of the IR camera's images (depth, IR, registered colour).
pub const WIDTH: usize = 512;
pub const HEIGHT: usize = 424;
pub const PIXELS: usize = WIDTH * HEIGHT;

/// The farthest depth the source asks of libfreenect2 (its
/// `Config::MaxDepth`, whose default is 4.5 m): the whole field seen from
/// a corner; the transform stage keeps 0.5–8 m.
pub const MAX_DEPTH_MM: u16 = 8000;

/// One depth reading in float mm as a frame's `u16` mm: rounded to the
/// nearest mm; 0 ("no reading") for what libfreenect2 marks invalid (0,
/// negative, NaN, ±infinity) and for readings beyond [`MAX_DEPTH_MM`]
/// or nearer than 1 mm, which it should not give.
pub fn depth_mm(reading: f32) -> u16 {
    // NaN fails every comparison, so it lands in the `else`.
    if reading.is_finite() && reading >= 0.5 && reading < f32::from(MAX_DEPTH_MM) + 0.5 {
        reading.round() as u16
    } else {
        0
    }
}

/// One BGRX pixel, as four bytes in memory order, as `Rgb8`.
pub fn colour(bgrx: [u8; 4]) -> Rgb8 {
    let [b, g, r, _] = bgrx;
    Rgb8::new(r, g, b)
}

/// A buffer of the wrong size for its frame.
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
#[error("{what}: {got} pixels, expected {expected} (512 × 424)")]
pub struct WrongSize {
    pub what: &'static str,
    pub got: usize,
    pub expected: usize,
}

fn check(what: &'static str, got: usize) -> Result<(), WrongSize> {
    if got == PIXELS {
        Ok(())
    } else {
        Err(WrongSize {
            what,
            got,
            expected: PIXELS,
        })
    }
}

/// The undistorted depth (`f32` mm, mirrored) into `out`, by
/// [`depth_mm`], each row reversed.
pub fn depth_from_float(depth: &[f32], out: &mut [u16]) -> Result<(), WrongSize> {
    check("libfreenect2's undistorted depth", depth.len())?;
    check("the depth frame", out.len())?;
    for (o, d) in out.chunks_exact_mut(WIDTH).zip(depth.chunks_exact(WIDTH)) {
        for (o, &d) in o.iter_mut().zip(d.iter().rev()) {
            *o = depth_mm(d);
        }
    }
    Ok(())
}

/// The registered colour (mirrored) into `out`, each row reversed. Each
/// `u32` is one pixel as the library wrote it: bytes B, G, R, X in memory
/// order (so read with `to_ne_bytes`, whatever the machine's byte order).
pub fn colour_from_bgrx(bgrx: &[u32], out: &mut [Rgb8]) -> Result<(), WrongSize> {
    check("libfreenect2's registered colour", bgrx.len())?;
    check("the colour frame", out.len())?;
    for (o, c) in out.chunks_exact_mut(WIDTH).zip(bgrx.chunks_exact(WIDTH)) {
        for (o, &px) in o.iter_mut().zip(c.iter().rev()) {
            *o = colour(px.to_ne_bytes());
        }
    }
    Ok(())
}

/// The registered colour as `pcs-kinect2-decode` gives it (mirrored, one
/// B, G, R, X array a pixel) into `out`, each row reversed.
pub fn colour_from_bgrx_pixels(bgrx: &[[u8; 4]], out: &mut [Rgb8]) -> Result<(), WrongSize> {
    check("the registered colour", bgrx.len())?;
    check("the colour frame", out.len())?;
    for (o, c) in out.chunks_exact_mut(WIDTH).zip(bgrx.chunks_exact(WIDTH)) {
        for (o, &px) in o.iter_mut().zip(c.iter().rev()) {
            *o = colour(px);
        }
    }
    Ok(())
}

/// The pinhole of the frames [`depth_from_float`] writes, from the IR
/// camera's `fx fy cx cy` (`getIrCameraParams`, pixels, of the mirrored
/// image). libfreenect2 undistorts so that mirrored column `m` looks along
/// `(m − cx)/fx`; reversed, column `u = 511 − m` looks along
/// `(u − (511 − cx))/fx` to the right. Rows are not mirrored: `cy` stays.
/// `Err` when the device reports no usable values (0 or not finite).
pub fn intrinsics(fx: f32, fy: f32, cx: f32, cy: f32) -> Result<Intrinsics, String> {
    if ![fx, fy, cx, cy].iter().all(|v| v.is_finite()) || fx <= 0.0 || fy <= 0.0 {
        return Err(format!(
            "the device reports unusable IR intrinsics (fx {fx}, fy {fy}, cx {cx}, cy {cy})"
        ));
    }
    let last_column = (WIDTH - 1) as f64;
    Ok(Intrinsics {
        width: WIDTH as u32,
        height: HEIGHT as u32,
        fx: f64::from(fx),
        fy: f64::from(fy),
        cx: last_column - f64::from(cx),
        cy: f64::from(cy),
    })
}

/// A libfreenect2 device timestamp (units of 0.125 ms, 32 bits, wrapping
/// after about 6.2 days) extended to 64 bits across wraps: what
/// `FrameHeader::device_ticks` keeps, still in 0.125 ms ticks.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct DeviceClock {
    last: Option<u32>,
    wraps: u64,
}

/// One device tick, in ns.
pub const DEVICE_TICK_NS: u64 = 125_000;

impl DeviceClock {
    /// The 64-bit tick count of a frame stamped `ticks`, frames in order.
    pub fn extend(&mut self, ticks: u32) -> u64 {
        if let Some(last) = self.last
            && ticks < last
            // A small step back is a reordered or repeated stamp, not a wrap.
            && last - ticks > u32::MAX / 2
        {
            self.wraps += 1;
        }
        self.last = Some(ticks);
        (self.wraps << 32) | u64::from(ticks)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float_depth_rounds_to_mm_and_invalid_readings_are_no_reading() {
        let cases = [
            (1234.4, 1234),
            (1234.5, 1235),
            (500.0, 500),
            (0.5, 1),
            (7999.6, 8000),
            (8000.4, 8000),
            // Invalid by libfreenect2's rule.
            (0.0, 0),
            (-0.0, 0),
            (-3.0, 0),
            (f32::NAN, 0),
            (-f32::NAN, 0),
            (f32::INFINITY, 0),
            (f32::NEG_INFINITY, 0),
            // Out of range.
            (0.49, 0),
            (8000.5, 0),
            (65535.0, 0),
            (1.0e9, 0),
            (f32::MAX, 0),
            (f32::MIN_POSITIVE, 0),
        ];
        for (reading, mm) in cases {
            assert_eq!(depth_mm(reading), mm, "{reading}");
        }
    }

    #[test]
    fn a_synthetic_frame_converts_pixel_for_pixel() {
        // Every pixel a different reading: a ramp across the image, with
        // invalid readings scattered where they are easy to find.
        let depth: Vec<f32> = (0..PIXELS)
            .map(|i| match i % 97 {
                0 => f32::NAN,
                1 => 0.0,
                2 => -1.0,
                3 => f32::INFINITY,
                _ => 500.0 + (i % 7000) as f32 + 0.25,
            })
            .collect();
        // Row r, column c of the frame is column 511 − c of the library's.
        let mirrored = |i: usize| (i / WIDTH) * WIDTH + (WIDTH - 1 - i % WIDTH);
        let mut out = vec![7u16; PIXELS];
        depth_from_float(&depth, &mut out).unwrap();
        for (i, &mm) in out.iter().enumerate() {
            let j = mirrored(i);
            let expected = if j % 97 < 4 {
                0
            } else {
                500 + (j % 7000) as u16
            };
            assert_eq!(mm, expected, "pixel {i}");
        }

        // BGRX bytes in memory order, whatever the machine's byte order.
        let bgrx: Vec<u32> = (0..PIXELS)
            .map(|i| u32::from_ne_bytes([i as u8, (i >> 8) as u8, (i >> 16) as u8, 0xee]))
            .collect();
        let mut colour = vec![Rgb8::default(); PIXELS];
        colour_from_bgrx(&bgrx, &mut colour).unwrap();
        for (i, c) in colour.iter().enumerate() {
            let j = mirrored(i);
            assert_eq!(
                *c,
                Rgb8::new((j >> 16) as u8, (j >> 8) as u8, j as u8),
                "pixel {i}"
            );
        }
        // The corners: the library's top-left is the frame's top-right.
        assert_eq!(out[WIDTH - 1], 0, "library pixel 0 is NaN");
        assert_eq!(colour[WIDTH - 1], Rgb8::new(0, 0, 0));
        assert_eq!(colour[0], Rgb8::new(0, 1, 255));
        assert_eq!(colour_from_bgrx(&[0; PIXELS], &mut colour), Ok(()));
        assert!(colour.iter().all(|c| *c == Rgb8::new(0, 0, 0)));
    }

    #[test]
    fn the_principal_point_moves_with_the_mirror_and_a_ray_stays_the_same() {
        let k = intrinsics(365.5, 365.25, 257.25, 205.5).unwrap();
        assert_eq!((k.width, k.height), (512, 424));
        assert_eq!((k.fx, k.fy, k.cy), (365.5, 365.25, 205.5));
        assert_eq!(k.cx, 511.0 - 257.25);
        // Library column m looks along −(m − cx)/fx in pcs's frame (x to
        // the right); the frame's column 511 − m along (u − k.cx)/fx.
        for m in [0.0, 100.0, 257.25, 511.0] {
            let library = -(m - 257.25) / 365.5;
            let frame = ((511.0 - m) - k.cx) / k.fx;
            assert!((library - frame).abs() < 1e-12, "{m}");
        }
        k.validate().unwrap();
        for bad in [(0.0, 365.0), (365.0, -1.0), (f32::NAN, 365.0)] {
            let e = intrinsics(bad.0, bad.1, 256.0, 212.0).unwrap_err();
            assert!(e.contains("unusable IR intrinsics"), "{e}");
        }
        assert!(intrinsics(365.0, 365.0, f32::INFINITY, 212.0).is_err());
    }

    #[test]
    fn buffers_of_another_size_are_refused_naming_which() {
        let mut out = vec![0u16; PIXELS];
        let e = depth_from_float(&[1000.0; 640 * 480], &mut out).unwrap_err();
        assert_eq!(e.got, 640 * 480);
        assert!(e.to_string().contains("undistorted depth"), "{e}");
        let e = depth_from_float(&vec![1000.0; PIXELS], &mut out[..10]).unwrap_err();
        assert!(e.to_string().contains("the depth frame: 10 pixels"), "{e}");
        let mut colour = vec![Rgb8::default(); 3];
        let e = colour_from_bgrx(&vec![0; PIXELS], &mut colour).unwrap_err();
        assert!(e.to_string().contains("the colour frame"), "{e}");
    }

    #[test]
    fn the_device_clock_counts_on_across_its_32_bit_wrap() {
        let mut clock = DeviceClock::default();
        assert_eq!(clock.extend(100), 100);
        assert_eq!(clock.extend(367), 367);
        let near_end = u32::MAX - 100;
        assert_eq!(clock.extend(near_end), u64::from(near_end));
        // 267 ticks (one frame at 30 fps) later, past the wrap.
        assert_eq!(clock.extend(166), (1 << 32) + 166);
        // A stamp slightly back is not a wrap.
        assert_eq!(clock.extend(100), (1 << 32) + 100);
        assert_eq!(DEVICE_TICK_NS * 267, 33_375_000);
    }
}
