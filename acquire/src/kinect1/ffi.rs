//! The few libfreenect C functions the Kinect v1 source calls, declared
//! here from `/usr/include/libfreenect.h` (0.5) and loaded at run time,
//! and the one safe type over them, [`Device`]. The only `unsafe` of
//! pcs-acquire, each block with its `// SAFETY:` argument.
//!
//! Why loaded at run time (libloading) rather than linked: a pcs built
//! with `kinect1` then needs no libfreenect to build or to start (CI and a
//! developer's machine build the feature without it; a field PC without
//! the library gets an error naming it, not a binary that will not run),
//! and the library is chosen when the source opens: `PCS_LIBFREENECT`
//! names the file (fakenect's replacement library in the tests), else the
//! dynamic loader finds `libfreenect.so.0.5` (which is also how
//! Debian's `fakenect` wrapper, by `LD_PRELOAD`, still works).
//!
//! libfreenect's asynchronous API calls its frame callbacks from inside
//! `freenect_process_events`, on the caller's thread: the callbacks copy
//! the frame into that thread's [`Frames`], read back by
//! [`with_frames`]. One device per thread (one acquire stage, one camera).

#![allow(unsafe_code)]

use std::cell::RefCell;
use std::ffi::{CStr, c_char, c_int, c_void};
use std::sync::OnceLock;
use std::time::Duration;

use super::convert;

/// `freenect_context` and `freenect_device`: opaque to callers.
#[repr(C)]
struct Context {
    _opaque: [u8; 0],
}
#[repr(C)]
struct RawDevice {
    _opaque: [u8; 0],
}

/// `freenect_frame_mode`.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
struct FrameMode {
    reserved: u32,
    resolution: i32,
    /// The union of video and depth format (both 32-bit enums).
    format: i32,
    bytes: i32,
    width: i16,
    height: i16,
    data_bits_per_pixel: i8,
    padding_bits_per_pixel: i8,
    framerate: i8,
    is_valid: i8,
}

/// `struct freenect_device_attributes`.
#[repr(C)]
struct DeviceAttributes {
    next: *mut DeviceAttributes,
    camera_serial: *const c_char,
}

const RESOLUTION_MEDIUM: i32 = 1;
const VIDEO_RGB: i32 = 0;
const DEPTH_11BIT: i32 = 0;
const DEPTH_REGISTERED: i32 = 4;
const DEVICE_CAMERA: c_int = 0x02;
const LOG_ERROR: c_int = 1;

type FrameCallback = extern "C" fn(*mut RawDevice, *mut c_void, u32);
type LogCallback = extern "C" fn(*mut Context, c_int, *const c_char);

/// The functions, copied out of the library (which is never unloaded).
struct Api {
    init: unsafe extern "C" fn(*mut *mut Context, *mut c_void) -> c_int,
    shutdown: unsafe extern "C" fn(*mut Context) -> c_int,
    set_log_level: unsafe extern "C" fn(*mut Context, c_int),
    set_log_callback: unsafe extern "C" fn(*mut Context, Option<LogCallback>),
    select_subdevices: unsafe extern "C" fn(*mut Context, c_int),
    num_devices: unsafe extern "C" fn(*mut Context) -> c_int,
    open_device: unsafe extern "C" fn(*mut Context, *mut *mut RawDevice, c_int) -> c_int,
    close_device: unsafe extern "C" fn(*mut RawDevice) -> c_int,
    set_depth_callback: unsafe extern "C" fn(*mut RawDevice, Option<FrameCallback>),
    set_video_callback: unsafe extern "C" fn(*mut RawDevice, Option<FrameCallback>),
    find_depth_mode: unsafe extern "C" fn(i32, i32) -> FrameMode,
    find_video_mode: unsafe extern "C" fn(i32, i32) -> FrameMode,
    set_depth_mode: unsafe extern "C" fn(*mut RawDevice, FrameMode) -> c_int,
    set_video_mode: unsafe extern "C" fn(*mut RawDevice, FrameMode) -> c_int,
    start_depth: unsafe extern "C" fn(*mut RawDevice) -> c_int,
    start_video: unsafe extern "C" fn(*mut RawDevice) -> c_int,
    stop_depth: unsafe extern "C" fn(*mut RawDevice) -> c_int,
    stop_video: unsafe extern "C" fn(*mut RawDevice) -> c_int,
    process_events_timeout: unsafe extern "C" fn(*mut Context, *mut libc::timeval) -> c_int,
    /// Absent from fakenect, which has no registration.
    camera_to_world:
        Option<unsafe extern "C" fn(*mut RawDevice, c_int, c_int, c_int, *mut f64, *mut f64)>,
    /// Absent from fakenect.
    list_device_attributes:
        Option<unsafe extern "C" fn(*mut Context, *mut *mut DeviceAttributes) -> c_int>,
    free_device_attributes: Option<unsafe extern "C" fn(*mut DeviceAttributes)>,
}

struct Library {
    api: Api,
    /// Where it was loaded from (for messages).
    name: String,
    /// Kept loaded for the life of the process: the function pointers
    /// above point into it.
    _library: libloading::Library,
}

/// The library the source uses: `PCS_LIBFREENECT` or the loader's
/// `libfreenect.so.0.5`, loaded once per process.
fn library() -> Result<&'static Library, String> {
    static LIBRARY: OnceLock<Result<Library, String>> = OnceLock::new();
    LIBRARY
        .get_or_init(|| {
            let name = std::env::var("PCS_LIBFREENECT")
                .unwrap_or_else(|_| "libfreenect.so.0.5".to_owned());
            load(&name)
        })
        .as_ref()
        .map_err(Clone::clone)
}

fn load(name: &str) -> Result<Library, String> {
    // SAFETY: loading runs the library's initialisers; libfreenect's and
    // fakenect's only set up their own static data and start no thread.
    let library = unsafe { libloading::Library::new(name) }.map_err(|e| {
        format!(
            "cannot load libfreenect ({name}): {e}; install it (Debian: apt-get install \
             libfreenect0.5) or name the file with PCS_LIBFREENECT"
        )
    })?;
    macro_rules! required {
        ($symbol:literal) => {
            // SAFETY: the symbol is the libfreenect 0.5 function of that
            // name, whose C signature (libfreenect.h) is the field's type.
            *unsafe { library.get(concat!($symbol, "\0").as_bytes()) }
                .map_err(|e| format!("{name} is not libfreenect 0.5: {e}"))?
        };
    }
    macro_rules! optional {
        ($symbol:literal) => {
            // SAFETY: as `required!`.
            unsafe { library.get(concat!($symbol, "\0").as_bytes()) }
                .ok()
                .map(|s| *s)
        };
    }
    let api = Api {
        init: required!("freenect_init"),
        shutdown: required!("freenect_shutdown"),
        set_log_level: required!("freenect_set_log_level"),
        set_log_callback: required!("freenect_set_log_callback"),
        select_subdevices: required!("freenect_select_subdevices"),
        num_devices: required!("freenect_num_devices"),
        open_device: required!("freenect_open_device"),
        close_device: required!("freenect_close_device"),
        set_depth_callback: required!("freenect_set_depth_callback"),
        set_video_callback: required!("freenect_set_video_callback"),
        find_depth_mode: required!("freenect_find_depth_mode"),
        find_video_mode: required!("freenect_find_video_mode"),
        set_depth_mode: required!("freenect_set_depth_mode"),
        set_video_mode: required!("freenect_set_video_mode"),
        start_depth: required!("freenect_start_depth"),
        start_video: required!("freenect_start_video"),
        stop_depth: required!("freenect_stop_depth"),
        stop_video: required!("freenect_stop_video"),
        process_events_timeout: required!("freenect_process_events_timeout"),
        camera_to_world: optional!("freenect_camera_to_world"),
        list_device_attributes: optional!("freenect_list_device_attributes"),
        free_device_attributes: optional!("freenect_free_device_attributes"),
    };
    Ok(Library {
        api,
        name: name.to_owned(),
        _library: library,
    })
}

/// A libfreenect context; shut down when dropped.
struct Session {
    lib: &'static Library,
    ctx: *mut Context,
}

impl Session {
    fn new() -> Result<Session, String> {
        let lib = library()?;
        let mut ctx = std::ptr::null_mut();
        // SAFETY: `ctx` is a valid place for the new context's pointer; no
        // libusb context of ours is passed (null: libfreenect makes one).
        let rc = unsafe { (lib.api.init)(&mut ctx, std::ptr::null_mut()) };
        if rc < 0 || ctx.is_null() {
            return Err(format!("{}: freenect_init failed ({rc})", lib.name));
        }
        // SAFETY: `ctx` is the live context just made; the callback is an
        // `extern "C"` function of the declared type, alive for the program.
        unsafe {
            (lib.api.set_log_level)(ctx, LOG_ERROR);
            (lib.api.set_log_callback)(ctx, Some(on_log));
            (lib.api.select_subdevices)(ctx, DEVICE_CAMERA);
        }
        Ok(Session { lib, ctx })
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        // SAFETY: the context is live, and every device opened in it has
        // been closed (a `Device` owns its `Session` and closes first).
        unsafe { (self.lib.api.shutdown)(self.ctx) };
    }
}

/// The cameras libfreenect sees: (index, serial when the library tells).
pub fn list() -> Result<Vec<(u32, Option<String>)>, String> {
    let session = Session::new()?;
    let api = &session.lib.api;
    if let (Some(list), Some(free)) = (api.list_device_attributes, api.free_device_attributes) {
        let mut first = std::ptr::null_mut();
        // SAFETY: `first` is a valid place for the list's head.
        let count = unsafe { list(session.ctx, &mut first) };
        if count < 0 {
            return Err(format!(
                "{}: listing devices failed ({count})",
                session.lib.name
            ));
        }
        let mut devices = Vec::new();
        let mut node = first;
        while !node.is_null() {
            // SAFETY: `node` is an element of the list libfreenect just
            // made and has not freed; its serial is null or a C string.
            let (next, serial) = unsafe {
                let n = &*node;
                let serial = (!n.camera_serial.is_null()).then(|| {
                    CStr::from_ptr(n.camera_serial)
                        .to_string_lossy()
                        .into_owned()
                });
                (n.next, serial)
            };
            devices.push((devices.len() as u32, serial));
            node = next;
        }
        // SAFETY: the list came from `list_device_attributes` and is freed once.
        unsafe { free(first) };
        return Ok(devices);
    }
    // SAFETY: the context is live.
    let count = unsafe { (api.num_devices)(session.ctx) };
    if count < 0 {
        return Err(format!(
            "{}: counting devices failed ({count})",
            session.lib.name
        ));
    }
    Ok((0..count as u32).map(|i| (i, None)).collect())
}

/// Which depth the device sends.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DepthFormat {
    /// mm, registered to the colour image (a real device).
    Registered,
    /// Raw 11-bit (fakenect, which has no registration).
    Raw11,
}

/// The latest frames the callbacks copied, per thread.
pub struct Frames {
    device: usize,
    pub depth: Vec<u8>,
    pub depth_ticks: u32,
    /// Depth frames received since the device opened.
    pub depth_count: u64,
    pub rgb: Vec<u8>,
    pub rgb_count: u64,
}

thread_local! {
    static FRAMES: RefCell<Frames> = const {
        RefCell::new(Frames {
            device: 0,
            depth: Vec::new(),
            depth_ticks: 0,
            depth_count: 0,
            rgb: Vec::new(),
            rgb_count: 0,
        })
    };
}

/// Runs `f` on this thread's latest frames.
pub fn with_frames<R>(f: impl FnOnce(&Frames) -> R) -> R {
    FRAMES.with(|frames| f(&frames.borrow()))
}

/// Copies a frame handed to a callback; `depth` picks the buffer. Never
/// panics (a panic cannot unwind through libfreenect).
fn receive(device: *mut RawDevice, data: *mut c_void, timestamp: u32, depth: bool) {
    let _ = FRAMES.try_with(|frames| {
        let Ok(mut frames) = frames.try_borrow_mut() else {
            return;
        };
        if frames.device != device as usize || data.is_null() {
            return;
        }
        let buffer = if depth {
            &mut frames.depth
        } else {
            &mut frames.rgb
        };
        // SAFETY: libfreenect passes a frame of the mode set on this
        // device (checked at open to be `buffer.len()` bytes, 640 × 480),
        // valid until the callback returns; nothing else writes it now.
        let bytes = unsafe { std::slice::from_raw_parts(data.cast::<u8>(), buffer.len()) };
        buffer.copy_from_slice(bytes);
        if depth {
            frames.depth_ticks = timestamp;
            frames.depth_count += 1;
        } else {
            frames.rgb_count += 1;
        }
    });
}

/// libfreenect's messages as lines of their own on stderr (it writes
/// them without a newline by default).
extern "C" fn on_log(_ctx: *mut Context, _level: c_int, message: *const c_char) {
    if message.is_null() {
        return;
    }
    // SAFETY: libfreenect passes a C string valid for the call.
    let text = unsafe { CStr::from_ptr(message) }.to_string_lossy();
    let text = text.trim_end();
    if !text.is_empty() {
        // Not eprintln!: it panics when stderr is gone, and a panic
        // cannot unwind through libfreenect.
        use std::io::Write;
        let _ = writeln!(std::io::stderr(), "pcs: libfreenect: {text}");
    }
}

extern "C" fn on_depth(device: *mut RawDevice, data: *mut c_void, timestamp: u32) {
    receive(device, data, timestamp, true);
}

extern "C" fn on_video(device: *mut RawDevice, data: *mut c_void, timestamp: u32) {
    receive(device, data, timestamp, false);
}

/// An open Kinect v1 streaming depth and RGB at 640 × 480; stopped and
/// closed when dropped. Its frames arrive in this thread's [`Frames`].
pub struct Device {
    session: Session,
    device: *mut RawDevice,
    pub depth_format: DepthFormat,
}

impl Device {
    /// Opens device `index` and starts both streams: registered depth when
    /// the library has registration (a real libfreenect), raw otherwise.
    pub fn open(index: u32) -> Result<Device, String> {
        let session = Session::new()?;
        let (lib, api) = (session.lib, &session.lib.api);
        let index_c = c_int::try_from(index).map_err(|_| "too large for libfreenect".to_owned())?;
        let mut device = std::ptr::null_mut();
        // SAFETY: the context is live; `device` is a valid place for the
        // opened device's pointer.
        let rc = unsafe { (api.open_device)(session.ctx, &mut device, index_c) };
        if rc < 0 || device.is_null() {
            // SAFETY: the context is live.
            let count = unsafe { (api.num_devices)(session.ctx) };
            return Err(format!(
                "{}: cannot open Kinect v1 number {index} ({rc}; libfreenect sees {count})",
                lib.name
            ));
        }
        let depth_format = if api.camera_to_world.is_some() {
            DepthFormat::Registered
        } else {
            DepthFormat::Raw11
        };
        // Mode and callbacks before the frames' owner is named, so no
        // frame of another size can be copied.
        FRAMES.with(|f| {
            let mut f = f.borrow_mut();
            f.device = device as usize;
            f.depth = vec![0; convert::DEPTH_BYTES];
            f.rgb = vec![0; convert::RGB_BYTES];
            f.depth_count = 0;
            f.rgb_count = 0;
        });
        let opened = Device {
            session,
            device,
            depth_format,
        };
        opened.start()?;
        Ok(opened)
    }

    fn start(&self) -> Result<(), String> {
        let (lib, api) = (self.session.lib, &self.session.lib.api);
        let depth = match self.depth_format {
            DepthFormat::Registered => DEPTH_REGISTERED,
            DepthFormat::Raw11 => DEPTH_11BIT,
        };
        // SAFETY: plain value functions (fakenect asserts these two
        // format/resolution pairs, the only ones it has).
        let (depth_mode, video_mode) = unsafe {
            (
                (api.find_depth_mode)(RESOLUTION_MEDIUM, depth),
                (api.find_video_mode)(RESOLUTION_MEDIUM, VIDEO_RGB),
            )
        };
        for (what, mode, bytes) in [
            ("depth", depth_mode, convert::DEPTH_BYTES),
            ("RGB", video_mode, convert::RGB_BYTES),
        ] {
            if mode.is_valid == 0 || mode.bytes as usize != bytes {
                return Err(format!("{}: no 640 × 480 {what} mode ({mode:?})", lib.name));
            }
        }
        // SAFETY: the device is open; the modes came from the library; the
        // callbacks are `extern "C"` functions of the declared type that
        // live for the whole program.
        let rc = unsafe {
            let mut rc = (api.set_depth_mode)(self.device, depth_mode);
            rc = rc.min((api.set_video_mode)(self.device, video_mode));
            (api.set_depth_callback)(self.device, Some(on_depth));
            (api.set_video_callback)(self.device, Some(on_video));
            rc = rc.min((api.start_depth)(self.device));
            rc.min((api.start_video)(self.device))
        };
        if rc < 0 {
            return Err(format!(
                "{}: cannot start the Kinect v1's streams ({rc})",
                lib.name
            ));
        }
        Ok(())
    }

    /// Handles what the device sent within `timeout` (frames land in
    /// [`Frames`]); an error when libfreenect reports one (an unplugged
    /// device, the end of a fakenect replay).
    pub fn process_events(&mut self, timeout: Duration) -> Result<(), String> {
        let mut tv = libc::timeval {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_usec: timeout.subsec_micros() as libc::suseconds_t,
        };
        // SAFETY: the context is live and `tv` a valid timeval; callbacks
        // run on this thread, inside this call.
        let rc =
            unsafe { (self.session.lib.api.process_events_timeout)(self.session.ctx, &mut tv) };
        if rc < 0 {
            return Err(format!(
                "{}: processing the Kinect v1's events failed ({rc}): unplugged, or the end of a replay",
                self.session.lib.name
            ));
        }
        Ok(())
    }

    /// The lateral position (mm) libfreenect gives pixel (u, v) at depth
    /// `z_mm` of the registered image; `None` without registration.
    pub fn camera_to_world(&self, u: i32, v: i32, z_mm: i32) -> Option<(f64, f64)> {
        let f = self.session.lib.api.camera_to_world?;
        let (mut x, mut y) = (0.0, 0.0);
        // SAFETY: the device is open; `x` and `y` are valid places.
        unsafe { f(self.device, u, v, z_mm, &mut x, &mut y) };
        Some((x, y))
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        let api = &self.session.lib.api;
        // SAFETY: the device is open; stopping a stream that failed to
        // start is harmless; after close it is not used again (the
        // session's shutdown follows, as a field).
        unsafe {
            (api.stop_video)(self.device);
            (api.stop_depth)(self.device);
            (api.close_device)(self.device);
        }
        let _ = FRAMES.try_with(|f| {
            if let Ok(mut f) = f.try_borrow_mut()
                && f.device == self.device as usize
            {
                f.device = 0;
            }
        });
    }
}
