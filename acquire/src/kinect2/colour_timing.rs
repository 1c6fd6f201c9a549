//! libfreenect2's colour path (its TurboJPEG colour processor and
//! `Registration::apply`) on a JPEG and depth pcs hands it, and TurboJPEG
//! itself at the DCT-scaled sizes pcs decodes at, to time pcs's own colour
//! decoder and registration against (`pcs bench --kinect2-decode`). The C++ side is `kinect2-shim/colour_timing.cpp`;
//! the only `unsafe` here is calling it, each block with its `// SAFETY:`.

#![allow(unsafe_code)]

use std::ffi::c_char;

use super::convert::PIXELS;

/// Room for the shim's error messages.
const ERROR_CAPACITY: usize = 512;

/// `pcs_k2_colour_timing`: opaque.
#[repr(C)]
struct RawColourTiming {
    _opaque: [u8; 0],
}

unsafe extern "C" {
    fn pcs_k2_colour_timing_new(
        ir: *const f32,
        colour: *const f32,
        err: *mut c_char,
        err_len: usize,
    ) -> *mut RawColourTiming;
    fn pcs_k2_colour_timing_decode(
        t: *mut RawColourTiming,
        jpeg: *const u8,
        len: usize,
        err: *mut c_char,
        err_len: usize,
    ) -> i64;
    fn pcs_k2_colour_timing_register(
        t: *mut RawColourTiming,
        depth_mm: *const f32,
        err: *mut c_char,
        err_len: usize,
    ) -> i64;
    fn pcs_k2_colour_timing_turbojpeg(
        t: *mut RawColourTiming,
        jpeg: *const u8,
        len: usize,
        width: i32,
        height: i32,
        err: *mut c_char,
        err_len: usize,
    ) -> i64;
    fn pcs_k2_colour_timing_free(t: *mut RawColourTiming);
}

/// libfreenect2's colour processor and a `Registration` of one camera
/// pair; freed on drop.
pub struct ColourTiming {
    raw: *mut RawColourTiming,
}

impl ColourTiming {
    /// `ir`: `IrCameraParams` fx, fy, cx, cy, k1, k2, k3, p1, p2; `colour`:
    /// the 26 fields of `ColorCameraParams` in libfreenect2's order.
    pub fn new(ir: &[f32; 9], colour: &[f32; 26]) -> Result<Self, String> {
        let mut err = [0 as c_char; ERROR_CAPACITY];
        // SAFETY: `ir` and `colour` hold the 9 and 26 floats the shim reads;
        // `err` is ERROR_CAPACITY bytes.
        let raw = unsafe {
            pcs_k2_colour_timing_new(ir.as_ptr(), colour.as_ptr(), err.as_mut_ptr(), err.len())
        };
        if raw.is_null() {
            return Err(text(&err));
        }
        Ok(Self { raw })
    }

    /// Decodes one colour JPEG as libfreenect2's CPU pipeline does; the ns
    /// it took.
    pub fn decode_ns(&mut self, jpeg: &[u8]) -> Result<u64, String> {
        let mut err = [0 as c_char; ERROR_CAPACITY];
        // SAFETY: `self.raw` is live (non-null from `new`, not yet freed);
        // `jpeg` is read only, `len` bytes; `err` is ERROR_CAPACITY bytes.
        let ns = unsafe {
            pcs_k2_colour_timing_decode(
                self.raw,
                jpeg.as_ptr(),
                jpeg.len(),
                err.as_mut_ptr(),
                err.len(),
            )
        };
        u64::try_from(ns).map_err(|_| text(&err))
    }

    /// Registers the last decoded colour frame to `depth_mm` (512 × 424)
    /// with `Registration::apply`; the ns it took.
    pub fn register_ns(&mut self, depth_mm: &[f32]) -> Result<u64, String> {
        if depth_mm.len() != PIXELS {
            return Err(format!("depth: {} pixels, need {PIXELS}", depth_mm.len()));
        }
        let mut err = [0 as c_char; ERROR_CAPACITY];
        // SAFETY: `self.raw` is live; `depth_mm` holds the 512 × 424 floats
        // the shim copies (checked above); `err` is ERROR_CAPACITY bytes.
        let ns = unsafe {
            pcs_k2_colour_timing_register(self.raw, depth_mm.as_ptr(), err.as_mut_ptr(), err.len())
        };
        u64::try_from(ns).map_err(|_| text(&err))
    }

    /// Decodes one colour JPEG with TurboJPEG straight to `width` ×
    /// `height` BGRX (a DCT-scaled size of the 1920 × 1080 JPEG: 960 × 540
    /// or 480 × 270; flags as libfreenect2's); the ns it took.
    pub fn turbojpeg_scaled_ns(
        &mut self,
        jpeg: &[u8],
        width: u16,
        height: u16,
    ) -> Result<u64, String> {
        let mut err = [0 as c_char; ERROR_CAPACITY];
        // SAFETY: `self.raw` is live; `jpeg` is read only, `len` bytes; the
        // shim checks the size against its 1920 × 1080 BGRX buffer; `err`
        // is ERROR_CAPACITY bytes.
        let ns = unsafe {
            pcs_k2_colour_timing_turbojpeg(
                self.raw,
                jpeg.as_ptr(),
                jpeg.len(),
                i32::from(width),
                i32::from(height),
                err.as_mut_ptr(),
                err.len(),
            )
        };
        u64::try_from(ns).map_err(|_| text(&err))
    }
}

impl Drop for ColourTiming {
    fn drop(&mut self) {
        // SAFETY: `self.raw` came from `pcs_k2_colour_timing_new` and is
        // freed only here.
        unsafe { pcs_k2_colour_timing_free(self.raw) }
    }
}

fn text(chars: &[c_char]) -> String {
    let bytes: Vec<u8> = chars
        .iter()
        .take_while(|&&c| c != 0)
        .map(|&c| c as u8)
        .collect();
    String::from_utf8_lossy(&bytes).into_owned()
}
