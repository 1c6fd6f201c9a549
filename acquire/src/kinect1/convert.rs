//! libfreenect's frame buffers as a [`crate::Source`] writes them: depth in
//! mm and `Rgb8` colour, in plain Rust (no `unsafe`, no library), so it is
//! built and tested without the `kinect1` feature and without libfreenect.
//!
//! Two depth buffers exist. A real Kinect v1 gives libfreenect's
//! registered depth (`FREENECT_DEPTH_REGISTERED`: mm, aligned to the
//! 640 × 480 colour image), copied as it is. fakenect, libfreenect's
//! replay library, only has raw 11-bit depth (`FREENECT_DEPTH_11BIT`);
//! [`RawToMm`] turns it into mm with the inverse-disparity model of the
//! Kinect v1 (below). What it is not: no registration of raw depth to the
//! colour camera (fakenect replays what was recorded, pixel for pixel).

use pcs_geometry::Rgb8;

/// The frame size of libfreenect's `FREENECT_RESOLUTION_MEDIUM` modes.
pub const WIDTH: usize = 640;
pub const HEIGHT: usize = 480;
pub const PIXELS: usize = WIDTH * HEIGHT;
/// Bytes of a depth frame (one native-endian `u16` per pixel).
pub const DEPTH_BYTES: usize = PIXELS * 2;
/// Bytes of an RGB frame (three `u8` per pixel).
pub const RGB_BYTES: usize = PIXELS * 3;

/// libfreenect's "no reading" in raw depth (`FREENECT_DEPTH_RAW_NO_VALUE`).
pub const RAW_NO_VALUE: u16 = 2047;
/// The largest depth libfreenect's mm modes give (`FREENECT_DEPTH_MM_MAX_VALUE`);
/// farther raw readings become 0 here too.
pub const MAX_DEPTH_MM: u16 = 10_000;

/// The inverse-disparity model: raw depth is linear in disparity, and
/// depth in metres is `1 / (RAW_SLOPE_PER_M · raw + RAW_OFFSET_PER_M)`
/// (Nicolas Burrus's fit of the Kinect v1, the constants most tools use).
pub const RAW_SLOPE_PER_M: f64 = -0.003_071_101_6;
pub const RAW_OFFSET_PER_M: f64 = 3.330_949_516_1;

/// Raw 11-bit depth to mm, 0 for no reading (2047, a disparity the model
/// puts behind the camera, or beyond [`MAX_DEPTH_MM`]).
pub fn raw_to_mm(raw: u16) -> u16 {
    if raw >= RAW_NO_VALUE {
        return 0;
    }
    let inverse_m = RAW_SLOPE_PER_M * f64::from(raw) + RAW_OFFSET_PER_M;
    if inverse_m <= 0.0 {
        return 0;
    }
    let mm = (1000.0 / inverse_m).round();
    if mm > f64::from(MAX_DEPTH_MM) {
        0
    } else {
        mm as u16
    }
}

/// The raw value whose depth is nearest `mm` ([`RAW_NO_VALUE`] for 0 or a
/// depth the model cannot give): what a Kinect v1 would have measured,
/// for writing replays from known depth.
pub fn mm_to_raw(mm: u16) -> u16 {
    if mm == 0 || mm > MAX_DEPTH_MM {
        return RAW_NO_VALUE;
    }
    let raw = (1000.0 / f64::from(mm) - RAW_OFFSET_PER_M) / RAW_SLOPE_PER_M;
    let below = raw.floor().clamp(0.0, f64::from(RAW_NO_VALUE - 1)) as u16;
    let best = [below, below.saturating_add(1).min(RAW_NO_VALUE - 1)]
        .into_iter()
        .filter(|&r| raw_to_mm(r) != 0)
        .min_by_key(|&r| raw_to_mm(r).abs_diff(mm));
    match best {
        // Nearer than the model's nearest depth (raw 0) by more than its
        // step: not a reading a Kinect v1 gives.
        Some(r) if raw_to_mm(r).abs_diff(mm) <= raw_step_mm(r) => r,
        _ => RAW_NO_VALUE,
    }
}

/// The depth step between raw `r` and its neighbour (the resolution there).
fn raw_step_mm(r: u16) -> u16 {
    let next = raw_to_mm(r + 1);
    if next == 0 {
        raw_to_mm(r)
    } else {
        next.abs_diff(raw_to_mm(r))
    }
}

/// [`raw_to_mm`] of every raw value, looked up per pixel.
pub struct RawToMm {
    mm: Box<[u16; 2048]>,
}

impl Default for RawToMm {
    fn default() -> Self {
        RawToMm::new()
    }
}

impl RawToMm {
    pub fn new() -> RawToMm {
        let mut mm = Box::new([0u16; 2048]);
        for (raw, out) in mm.iter_mut().enumerate() {
            *out = raw_to_mm(raw as u16);
        }
        RawToMm { mm }
    }

    /// The depth of one raw value (bits above the 11 ignored, as the
    /// device never sets them).
    pub fn mm(&self, raw: u16) -> u16 {
        self.mm[usize::from(raw & 0x7ff)]
    }
}

/// A buffer of the wrong size for its frame.
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
#[error("libfreenect gave a {what} buffer of {got} bytes, expected {expected} (640 × 480)")]
pub struct WrongSize {
    pub what: &'static str,
    pub got: usize,
    pub expected: usize,
}

fn check(what: &'static str, got: usize, expected: usize) -> Result<(), WrongSize> {
    if got == expected {
        Ok(())
    } else {
        Err(WrongSize {
            what,
            got,
            expected,
        })
    }
}

/// Registered depth (mm, native-endian `u16`) into `depth_mm`; readings
/// above [`MAX_DEPTH_MM`] (none should come) become 0.
pub fn depth_from_registered(bytes: &[u8], depth_mm: &mut [u16]) -> Result<(), WrongSize> {
    check("registered depth", bytes.len(), DEPTH_BYTES)?;
    check("depth frame", depth_mm.len() * 2, DEPTH_BYTES)?;
    for (out, b) in depth_mm.iter_mut().zip(bytes.chunks_exact(2)) {
        let mm = u16::from_ne_bytes([b[0], b[1]]);
        *out = if mm > MAX_DEPTH_MM { 0 } else { mm };
    }
    Ok(())
}

/// Raw 11-bit depth (native-endian `u16`) into `depth_mm` through `table`.
pub fn depth_from_raw(
    bytes: &[u8],
    table: &RawToMm,
    depth_mm: &mut [u16],
) -> Result<(), WrongSize> {
    check("raw depth", bytes.len(), DEPTH_BYTES)?;
    check("depth frame", depth_mm.len() * 2, DEPTH_BYTES)?;
    for (out, b) in depth_mm.iter_mut().zip(bytes.chunks_exact(2)) {
        *out = table.mm(u16::from_ne_bytes([b[0], b[1]]));
    }
    Ok(())
}

/// `FREENECT_VIDEO_RGB` (r, g, b bytes per pixel) into `colour`.
pub fn colour_from_rgb(bytes: &[u8], colour: &mut [Rgb8]) -> Result<(), WrongSize> {
    check("RGB", bytes.len(), RGB_BYTES)?;
    check("colour frame", colour.len() * 3, RGB_BYTES)?;
    for (out, b) in colour.iter_mut().zip(bytes.chunks_exact(3)) {
        *out = Rgb8::new(b[0], b[1], b[2]);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_depth_follows_the_inverse_disparity_model() {
        // Values of the model computed by hand: 1 / (a·raw + b) m.
        assert_eq!(raw_to_mm(0), 300); // 1 / 3.33095 = 0.30022 m
        assert_eq!(raw_to_mm(500), 557); // 1 / 1.79539 = 0.55698 m
        assert_eq!(raw_to_mm(1052), 9985); // 1 / 0.10015 = 9.98496 m
        assert_eq!(raw_to_mm(RAW_NO_VALUE), 0);
        assert_eq!(raw_to_mm(2046), 0, "behind the camera");
        assert_eq!(raw_to_mm(1060), 0, "beyond 10 m");
        // Depth grows with raw, and its step with depth (≈ a·z²: below
        // 0.57 m several raw values share a millimetre).
        let mut last = 0;
        for raw in 0..=1052u16 {
            let mm = raw_to_mm(raw);
            assert!(mm >= last, "raw {raw}: {mm} after {last}");
            assert!(mm > last || mm < 570, "raw {raw}: {mm} after {last}");
            last = mm;
        }
        assert_eq!(raw_to_mm(1053), 0, "10.3 m, beyond 10 m");
        let step_at = |mm: u16| raw_step_mm(mm_to_raw(mm));
        assert!((10..=14).contains(&step_at(2000)), "{}", step_at(2000));
        assert!((45..=52).contains(&step_at(4000)), "{}", step_at(4000));
    }

    #[test]
    fn mm_to_raw_is_the_nearest_raw_and_raw_depth_round_trips_exactly() {
        for raw in 0..RAW_NO_VALUE {
            let mm = raw_to_mm(raw);
            if mm != 0 {
                assert_eq!(raw_to_mm(mm_to_raw(mm)), mm, "raw {raw}");
            }
        }
        for mm in 300..=MAX_DEPTH_MM {
            let raw = mm_to_raw(mm);
            assert_ne!(raw, RAW_NO_VALUE, "{mm} mm");
            let back = raw_to_mm(raw);
            // Nearest: no other raw value lands closer.
            for other in [raw.saturating_sub(1), raw + 1] {
                let o = raw_to_mm(other);
                if o != 0 {
                    assert!(
                        back.abs_diff(mm) <= o.abs_diff(mm),
                        "{mm}: {raw} vs {other}"
                    );
                }
            }
        }
        assert_eq!(mm_to_raw(0), RAW_NO_VALUE);
        assert_eq!(mm_to_raw(100), RAW_NO_VALUE, "nearer than the Kinect sees");
        assert_eq!(mm_to_raw(MAX_DEPTH_MM + 1), RAW_NO_VALUE);
    }

    #[test]
    fn buffers_become_frames_pixel_for_pixel() {
        let table = RawToMm::new();
        let raw: Vec<u16> = (0..PIXELS).map(|i| (i % 2048) as u16).collect();
        let bytes: Vec<u8> = raw.iter().flat_map(|r| r.to_ne_bytes()).collect();
        let mut depth = vec![7u16; PIXELS];
        depth_from_raw(&bytes, &table, &mut depth).unwrap();
        for (i, d) in depth.iter().enumerate() {
            assert_eq!(*d, raw_to_mm(raw[i]), "pixel {i}");
        }

        let mm: Vec<u16> = (0..PIXELS).map(|i| (i * 7 % 12_000) as u16).collect();
        let bytes: Vec<u8> = mm.iter().flat_map(|r| r.to_ne_bytes()).collect();
        depth_from_registered(&bytes, &mut depth).unwrap();
        for (i, d) in depth.iter().enumerate() {
            let want = if mm[i] > MAX_DEPTH_MM { 0 } else { mm[i] };
            assert_eq!(*d, want, "pixel {i}");
        }

        let rgb: Vec<u8> = (0..RGB_BYTES).map(|i| (i * 31 % 251) as u8).collect();
        let mut colour = vec![Rgb8::default(); PIXELS];
        colour_from_rgb(&rgb, &mut colour).unwrap();
        assert_eq!(colour[0], Rgb8::new(rgb[0], rgb[1], rgb[2]));
        let last = PIXELS - 1;
        assert_eq!(
            colour[last],
            Rgb8::new(rgb[3 * last], rgb[3 * last + 1], rgb[3 * last + 2])
        );
    }

    #[test]
    fn a_buffer_of_the_wrong_size_is_an_error_not_a_panic() {
        let mut depth = vec![0u16; PIXELS];
        let e = depth_from_raw(&[0; 10], &RawToMm::new(), &mut depth).unwrap_err();
        assert_eq!(
            e.to_string(),
            "libfreenect gave a raw depth buffer of 10 bytes, expected 614400 (640 × 480)"
        );
        let mut small = vec![0u16; 512 * 424];
        assert!(depth_from_registered(&[0; DEPTH_BYTES], &mut small).is_err());
        let mut colour = vec![Rgb8::default(); PIXELS];
        assert!(colour_from_rgb(&[0; RGB_BYTES - 3], &mut colour).is_err());
    }
}
