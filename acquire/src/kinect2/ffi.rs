//! The C functions of pcs's own Kinect v2 shim (`acquire/kinect2-shim/`,
//! `shim.h`: keep the two in step), linked by `build.rs` against the
//! libfreenect2 pkg-config finds, and the one safe type over them,
//! [`Device`]. The only `unsafe` of the Kinect v2 source, each block with
//! its `// SAFETY:` argument.
//!
//! What it is not: no conversion (`convert.rs`) and no retry policy
//! (acquire's `--reconnect` reopens). The shim catches every C++
//! exception, so none unwinds into Rust.

#![allow(unsafe_code)]

use std::ffi::{CString, c_char, c_int};
use std::time::Duration;

use super::convert::PIXELS;

/// `PCS_K2_TEXT`: capacity of a device description's strings.
const TEXT: usize = 64;
/// Room for the shim's error messages.
const ERROR_CAPACITY: usize = 512;

/// `pcs_k2_device_info`.
#[repr(C)]
struct RawInfo {
    serial: [c_char; TEXT],
    firmware: [c_char; TEXT],
}

/// `pcs_k2_intrinsics`: the IR camera's, in pixels.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct IrIntrinsics {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

/// `pcs_k2_device`: opaque.
#[repr(C)]
struct RawDevice {
    _opaque: [u8; 0],
}

/// `pcs_k2_camera_params`: libfreenect2's `IrCameraParams` and
/// `ColorCameraParams`, each field in its declared order.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraParams {
    pub ir: [f32; 9],
    pub colour: [f32; 26],
}

/// `pcs_k2_raw_info`: the stamps that came with one raw frame.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RawFrameStamps {
    pub depth_timestamp: u32,
    pub depth_sequence: u32,
    pub colour_timestamp: u32,
    pub colour_sequence: u32,
    pub exposure: f32,
    pub gain: f32,
    pub gamma: f32,
}

unsafe extern "C" {
    fn pcs_k2_pipelines_built() -> u32;
    fn pcs_k2_camera_params_of(device: *const RawDevice, params: *mut CameraParams);
    fn pcs_k2_raw_tables(
        device: *const RawDevice,
        p0: *mut u8,
        p0_capacity: usize,
        p0_len: *mut usize,
        x_table: *mut f32,
        z_table: *mut f32,
        lut: *mut i16,
        err: *mut c_char,
        err_len: usize,
    ) -> c_int;
    fn pcs_k2_read_raw(
        device: *mut RawDevice,
        timeout_ms: c_int,
        packet: *mut u8,
        jpeg: *mut u8,
        jpeg_capacity: usize,
        jpeg_len: *mut usize,
        info: *mut RawFrameStamps,
        err: *mut c_char,
        err_len: usize,
    ) -> c_int;
    fn pcs_k2_list(out: *mut RawInfo, capacity: c_int, err: *mut c_char, err_len: usize) -> c_int;
    fn pcs_k2_open(
        serial: *const c_char,
        pipeline: c_int,
        max_depth_m: f32,
        colour_exposure_ms: f32,
        err: *mut c_char,
        err_len: usize,
    ) -> *mut RawDevice;
    fn pcs_k2_describe(device: *const RawDevice, info: *mut RawInfo, intrinsics: *mut IrIntrinsics);
    fn pcs_k2_read(
        device: *mut RawDevice,
        timeout_ms: c_int,
        depth_mm: *mut f32,
        bgrx: *mut u32,
        device_timestamp: *mut u32,
        sequence: *mut u32,
        err: *mut c_char,
        err_len: usize,
    ) -> c_int;
    fn pcs_k2_last_log(out: *mut c_char, out_len: usize);
    fn pcs_k2_close(device: *mut RawDevice);
    fn pcs_k2_cpu_depth_new(
        p0_response: *const u8,
        p0_len: usize,
        x_table: *const f32,
        z_table: *const f32,
        lut: *const i16,
        max_depth_m: f32,
        err: *mut c_char,
        err_len: usize,
    ) -> *mut RawCpuDepth;
    fn pcs_k2_cpu_depth_process(
        processor: *mut RawCpuDepth,
        packet: *const u8,
        packet_len: usize,
        err: *mut c_char,
        err_len: usize,
    ) -> i64;
    fn pcs_k2_cpu_depth_free(processor: *mut RawCpuDepth);
}

/// `pcs_k2_cpu_depth`: opaque.
#[repr(C)]
struct RawCpuDepth {
    _opaque: [u8; 0],
}

/// Bytes of a raw depth packet (ten 512×424 sub-images of 11 bits), what
/// libfreenect2's depth processor reads.
pub const DEPTH_PACKET_BYTES: usize = 10 * PIXELS * 11 / 8;
/// Entries of the depth lookup table.
const LUT_ENTRIES: usize = 2048;
/// Room for the P0 tables command response (1 302 572 bytes as
/// libfreenect2 declares it; the raw format takes up to 2 MiB).
const P0_CAPACITY: usize = pcs_formats::kinect2_raw::P0_TABLES_MAX_BYTES;
/// Room for a colour JPEG: libfreenect2's colour frame buffer.
pub const JPEG_CAPACITY: usize = pcs_formats::kinect2_raw::MAX_JPEG_BYTES;

/// libfreenect2's CPU depth processor loaded with given tables, to time it
/// (`pcs bench --kinect2-decode`); freed on drop.
pub struct CpuDepthTiming {
    raw: *mut RawCpuDepth,
}

impl CpuDepthTiming {
    /// A processor with these tables (as libfreenect2's
    /// `DumpPacketPipeline` hands them out), depth up to `max_depth_m`.
    pub fn new(
        p0_response: &[u8],
        x_table: &[f32],
        z_table: &[f32],
        lut: &[i16],
        max_depth_m: f32,
    ) -> Result<CpuDepthTiming, String> {
        for (name, len, need) in [
            ("x table", x_table.len(), PIXELS),
            ("z table", z_table.len(), PIXELS),
            ("lookup table", lut.len(), LUT_ENTRIES),
        ] {
            if len != need {
                return Err(format!("{name}: {len} entries, need {need}"));
            }
        }
        let mut err = [0 as c_char; ERROR_CAPACITY];
        // SAFETY: every pointer is to a live slice of the length given or
        // checked above (the shim reads PIXELS floats of each table and
        // LUT_ENTRIES of the lookup table; libfreenect2 checks the P0
        // response's length itself); the shim copies what it keeps.
        let raw = unsafe {
            pcs_k2_cpu_depth_new(
                p0_response.as_ptr(),
                p0_response.len(),
                x_table.as_ptr(),
                z_table.as_ptr(),
                lut.as_ptr(),
                max_depth_m,
                err.as_mut_ptr(),
                err.len(),
            )
        };
        if raw.is_null() {
            return Err(text(&err));
        }
        Ok(CpuDepthTiming { raw })
    }

    /// Decodes one raw depth packet; the ns it took.
    pub fn process_ns(&mut self, packet: &[u8]) -> Result<u64, String> {
        if packet.len() < DEPTH_PACKET_BYTES {
            return Err(format!(
                "raw depth packet: {} bytes, need {DEPTH_PACKET_BYTES}",
                packet.len()
            ));
        }
        let mut err = [0 as c_char; ERROR_CAPACITY];
        // SAFETY: `self.raw` is a live processor (non-null from `new`, not
        // yet freed); `packet` holds at least the bytes libfreenect2 reads
        // (checked above) and is only read; `err` is ERROR_CAPACITY bytes.
        let ns = unsafe {
            pcs_k2_cpu_depth_process(
                self.raw,
                packet.as_ptr(),
                packet.len(),
                err.as_mut_ptr(),
                err.len(),
            )
        };
        u64::try_from(ns).map_err(|_| text(&err))
    }
}

impl Drop for CpuDepthTiming {
    fn drop(&mut self) {
        // SAFETY: `self.raw` came from `pcs_k2_cpu_depth_new` and is freed
        // only here, once.
        unsafe { pcs_k2_cpu_depth_free(self.raw) };
    }
}

/// libfreenect2's packet pipelines, in the shim's numbering
/// (`PCS_K2_PIPELINE_*`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pipeline {
    Cpu = 0,
    Gl = 1,
    Cl = 2,
    Cuda = 3,
    /// libfreenect2's `DumpPacketPipeline`: raw packets, decoded by pcs.
    Pcs = 4,
}

impl Pipeline {
    /// Whether the libfreenect2 linked was built with it.
    pub fn is_built(self) -> bool {
        // SAFETY: takes nothing, reads compile-time constants of the shim.
        let bits = unsafe { pcs_k2_pipelines_built() };
        bits & (1 << self as u32) != 0
    }
}

/// A string the shim wrote into a fixed array (NUL-terminated, or the
/// whole array if it filled it).
fn text(chars: &[c_char]) -> String {
    let bytes: Vec<u8> = chars
        .iter()
        .take_while(|&&c| c != 0)
        .map(|&c| c as u8)
        .collect();
    String::from_utf8_lossy(&bytes).into_owned()
}

/// Serial and firmware version ("" where not known) of a device.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Described {
    pub serial: String,
    pub firmware: String,
}

/// The serials of the devices connected (firmware ""): none is opened.
pub fn list() -> Result<Vec<Described>, String> {
    const CAPACITY: usize = 16;
    let mut out: Vec<RawInfo> = (0..CAPACITY)
        .map(|_| RawInfo {
            serial: [0; TEXT],
            firmware: [0; TEXT],
        })
        .collect();
    let mut err = [0 as c_char; ERROR_CAPACITY];
    // SAFETY: `out` holds CAPACITY writable `RawInfo` (the C layout of
    // `pcs_k2_device_info`), `err` ERROR_CAPACITY bytes; the shim writes
    // within both and keeps neither pointer.
    let count = unsafe {
        pcs_k2_list(
            out.as_mut_ptr(),
            CAPACITY as c_int,
            err.as_mut_ptr(),
            err.len(),
        )
    };
    if count < 0 {
        return Err(text(&err));
    }
    Ok(out
        .iter()
        .take(count as usize)
        .map(|i| Described {
            serial: text(&i.serial),
            firmware: text(&i.firmware),
        })
        .collect())
}

/// The device tables as libfreenect2's `DumpPacketPipeline` hands them out.
pub struct Tables {
    pub p0_response: Vec<u8>,
    pub x_table: Vec<f32>,
    pub z_table: Vec<f32>,
    pub lut: Vec<i16>,
}

/// What one raw read gave.
pub enum ReadRaw {
    /// A frame: the packet and JPEG buffers hold it.
    Frame(RawFrameStamps),
    /// None within the timeout.
    Timeout,
}

/// What one read gave.
pub enum Read {
    /// A frame: the buffers hold it; its device time in 0.125 ms ticks.
    Frame { device_timestamp: u32 },
    /// None within the timeout.
    Timeout,
}

/// An open, streaming Kinect v2 (stopped and closed on drop).
pub struct Device {
    raw: *mut RawDevice,
}

impl Device {
    /// Opens `serial` (`None`: the first device) on `pipeline`, depth up
    /// to `max_depth_m`, and starts its streams; the colour camera's
    /// exposure fixed at `colour_exposure_ms` if given, else automatic.
    pub fn open(
        serial: Option<&str>,
        pipeline: Pipeline,
        max_depth_m: f32,
        colour_exposure_ms: Option<f32>,
    ) -> Result<Device, String> {
        let serial = serial
            .map(|s| CString::new(s).map_err(|_| format!("--serial {s:?}: contains a NUL byte")))
            .transpose()?;
        let mut err = [0 as c_char; ERROR_CAPACITY];
        // SAFETY: `serial` is null or a NUL-terminated string alive for the
        // call; `err` is ERROR_CAPACITY writable bytes. The shim keeps
        // neither pointer.
        let raw = unsafe {
            pcs_k2_open(
                serial.as_ref().map_or(std::ptr::null(), |s| s.as_ptr()),
                pipeline as c_int,
                max_depth_m,
                colour_exposure_ms.unwrap_or(0.0),
                err.as_mut_ptr(),
                err.len(),
            )
        };
        if raw.is_null() {
            return Err(text(&err));
        }
        Ok(Device { raw })
    }

    /// Serial, firmware and the IR camera's intrinsics.
    pub fn describe(&self) -> (Described, IrIntrinsics) {
        let mut info = RawInfo {
            serial: [0; TEXT],
            firmware: [0; TEXT],
        };
        let mut intrinsics = IrIntrinsics::default();
        // SAFETY: `self.raw` is an open device (non-null from `open`, not
        // yet closed); both out-pointers are to live values of the C layout.
        unsafe { pcs_k2_describe(self.raw, &mut info, &mut intrinsics) };
        (
            Described {
                serial: text(&info.serial),
                firmware: text(&info.firmware),
            },
            intrinsics,
        )
    }

    /// Waits up to `timeout` for a frame into `depth_mm` and `bgrx`, both
    /// exactly 512 × 424 long.
    pub fn read(
        &mut self,
        timeout: Duration,
        depth_mm: &mut [f32],
        bgrx: &mut [u32],
    ) -> Result<Read, String> {
        if depth_mm.len() != PIXELS || bgrx.len() != PIXELS {
            return Err(format!(
                "read buffers of {} and {} pixels, expected {PIXELS}",
                depth_mm.len(),
                bgrx.len()
            ));
        }
        let (mut timestamp, mut sequence) = (0u32, 0u32);
        let mut err = [0 as c_char; ERROR_CAPACITY];
        let timeout_ms = c_int::try_from(timeout.as_millis()).unwrap_or(c_int::MAX);
        // SAFETY: `self.raw` is open; both buffers hold PIXELS elements
        // (checked above), as the shim writes, and are aligned for their
        // types; the other pointers are to live locals. The shim keeps none.
        let got = unsafe {
            pcs_k2_read(
                self.raw,
                timeout_ms,
                depth_mm.as_mut_ptr(),
                bgrx.as_mut_ptr(),
                &mut timestamp,
                &mut sequence,
                err.as_mut_ptr(),
                err.len(),
            )
        };
        match got {
            // The device's sequence number is not needed: acquire numbers
            // frames, and gaps show in the device ticks.
            0 => Ok(Read::Frame {
                device_timestamp: timestamp,
            }),
            1 => Ok(Read::Timeout),
            _ => Err(text(&err)),
        }
    }
}

impl Device {
    /// The factory IR and colour camera parameters (read when it started).
    pub fn camera_params(&self) -> CameraParams {
        let mut params = CameraParams {
            ir: [0.0; 9],
            colour: [0.0; 26],
        };
        // SAFETY: `self.raw` is open; `params` is a live value of the C
        // layout of `pcs_k2_camera_params` (checked below), only written.
        unsafe { pcs_k2_camera_params_of(self.raw, &mut params) };
        params
    }

    /// On [`Pipeline::Pcs`]: the device's decoding tables.
    pub fn raw_tables(&self) -> Result<Tables, String> {
        let mut tables = Tables {
            p0_response: vec![0; P0_CAPACITY],
            x_table: vec![0.0; PIXELS],
            z_table: vec![0.0; PIXELS],
            lut: vec![0; LUT_ENTRIES],
        };
        let mut p0_len = 0usize;
        let mut err = [0 as c_char; ERROR_CAPACITY];
        // SAFETY: `self.raw` is open; `p0_response` holds P0_CAPACITY
        // bytes, passed as its capacity (the shim refuses a longer
        // response), the x and z tables PIXELS floats and `lut`
        // LUT_ENTRIES, what the shim copies; `err` is ERROR_CAPACITY
        // bytes. The shim keeps no pointer.
        let got = unsafe {
            pcs_k2_raw_tables(
                self.raw,
                tables.p0_response.as_mut_ptr(),
                tables.p0_response.len(),
                &mut p0_len,
                tables.x_table.as_mut_ptr(),
                tables.z_table.as_mut_ptr(),
                tables.lut.as_mut_ptr(),
                err.as_mut_ptr(),
                err.len(),
            )
        };
        if got != 0 {
            return Err(text(&err));
        }
        tables.p0_response.truncate(p0_len);
        Ok(tables)
    }

    /// On [`Pipeline::Pcs`]: waits up to `timeout` for a raw depth packet
    /// into `packet` (exactly [`DEPTH_PACKET_BYTES`]) and its colour JPEG
    /// into `jpeg` (resized to its length; capacity [`JPEG_CAPACITY`]).
    pub fn read_raw(
        &mut self,
        timeout: Duration,
        packet: &mut [u8],
        jpeg: &mut Vec<u8>,
    ) -> Result<ReadRaw, String> {
        if packet.len() != DEPTH_PACKET_BYTES {
            return Err(format!(
                "raw packet buffer of {} bytes, expected {DEPTH_PACKET_BYTES}",
                packet.len()
            ));
        }
        jpeg.resize(JPEG_CAPACITY, 0);
        let mut jpeg_len = 0usize;
        let mut info = RawFrameStamps::default();
        let mut err = [0 as c_char; ERROR_CAPACITY];
        let timeout_ms = c_int::try_from(timeout.as_millis()).unwrap_or(c_int::MAX);
        // SAFETY: `self.raw` is open; `packet` holds DEPTH_PACKET_BYTES
        // (checked above), what the shim copies; `jpeg` holds
        // JPEG_CAPACITY bytes, passed as its capacity (a longer JPEG is
        // refused); the other pointers are to live locals. The shim keeps
        // none.
        let got = unsafe {
            pcs_k2_read_raw(
                self.raw,
                timeout_ms,
                packet.as_mut_ptr(),
                jpeg.as_mut_ptr(),
                jpeg.len(),
                &mut jpeg_len,
                &mut info,
                err.as_mut_ptr(),
                err.len(),
            )
        };
        match got {
            0 => {
                jpeg.truncate(jpeg_len);
                Ok(ReadRaw::Frame(info))
            }
            1 => {
                jpeg.clear();
                Ok(ReadRaw::Timeout)
            }
            _ => {
                jpeg.clear();
                Err(text(&err))
            }
        }
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        // SAFETY: `self.raw` came from `pcs_k2_open` and is closed once,
        // here; nothing uses it after.
        unsafe { pcs_k2_close(self.raw) };
    }
}

/// The last warning or error libfreenect2 logged ("" if none).
pub fn last_log() -> String {
    let mut out = [0 as c_char; ERROR_CAPACITY];
    // SAFETY: `out` is ERROR_CAPACITY writable bytes; the shim writes a
    // NUL-terminated string within them.
    unsafe { pcs_k2_last_log(out.as_mut_ptr(), out.len()) };
    text(&out)
}

// `pcs_k2_device_info` and `pcs_k2_intrinsics` as shim.h has them.
const _: () = assert!(std::mem::size_of::<RawInfo>() == 2 * TEXT);
const _: () = assert!(std::mem::size_of::<IrIntrinsics>() == 16);
// `pcs_k2_camera_params` and `pcs_k2_raw_info` as shim.h has them.
const _: () = assert!(std::mem::size_of::<CameraParams>() == 35 * 4);
const _: () = assert!(std::mem::size_of::<RawFrameStamps>() == 7 * 4);

#[cfg(test)]
mod tests {
    use super::*;
    use std::ffi::CStr;

    fn from_cstr(s: &CStr) -> Vec<c_char> {
        s.to_bytes_with_nul().iter().map(|&b| b as c_char).collect()
    }

    #[test]
    fn shim_strings_stop_at_nul_or_fill_the_array() {
        assert_eq!(text(&from_cstr(c"011054343347")), "011054343347");
        assert_eq!(text(&[b'a' as c_char; 4]), "aaaa");
        assert_eq!(text(&[0; 4]), "");
    }

    #[test]
    fn the_linked_library_has_the_cpu_pipeline_and_sees_no_device_here() {
        assert!(Pipeline::Cpu.is_built());
        assert!(Pipeline::Pcs.is_built(), "the raw pipeline is always built");
        // CI and this machine have no Kinect v2: a listing that works
        // lists none, and opening names what is missing.
        if let Ok(devices) = list()
            && devices.is_empty()
        {
            let e = Device::open(Some("000000000042"), Pipeline::Cpu, 8.0, None)
                .err()
                .expect("no device to open");
            assert!(e.contains("no Kinect v2 connected"), "{e}");
            let e = Device::open(None, Pipeline::Pcs, 8.0, Some(16.0))
                .err()
                .expect("no device to open");
            assert!(e.contains("no Kinect v2 connected"), "{e}");
        }
    }
}
