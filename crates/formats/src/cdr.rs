//! ROS 2's CDR (XCDR1) decoding of the two messages a depth bag needs:
//! `sensor_msgs/msg/Image` and `sensor_msgs/msg/CameraInfo`.
//!
//! CDR as rosbag2 writes it: a 4-byte encapsulation header (`00 01 00 00`
//! little-endian, `00 00 00 00` big-endian), then the fields in declaration
//! order, each primitive aligned to its own size counted from the end of
//! the header; a string is a `u32` length (the terminating NUL included),
//! its bytes and the NUL; a sequence is a `u32` count then its elements;
//! a fixed array is its elements only. Plain safe Rust: every read is
//! bounds-checked and a short or malformed message is an error naming the
//! field, never a panic. Not for: other message types, or writing CDR.

/// What is wrong with a CDR message: the field and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("CDR {message}: field {field}: {why}")]
pub struct CdrError {
    pub message: &'static str,
    pub field: &'static str,
    pub why: String,
}

struct Cursor<'a> {
    /// The message after the encapsulation header.
    body: &'a [u8],
    at: usize,
    little: bool,
    message: &'static str,
}

impl<'a> Cursor<'a> {
    fn new(data: &'a [u8], message: &'static str) -> Result<Cursor<'a>, CdrError> {
        let err = |why: String| CdrError {
            message,
            field: "encapsulation header",
            why,
        };
        let (header, body) = data.split_at_checked(4).ok_or_else(|| {
            err(format!(
                "{} bytes, a CDR message has at least 4",
                data.len()
            ))
        })?;
        let little = match header.get(..2) {
            Some([0, 1]) => true,
            Some([0, 0]) => false,
            other => {
                return Err(err(format!(
                    "representation {other:02x?}: only plain CDR (00 00 big-endian, 00 01 \
                     little-endian) is read"
                )));
            }
        };
        Ok(Cursor {
            body,
            at: 0,
            little,
            message,
        })
    }

    fn error(&self, field: &'static str, why: impl Into<String>) -> CdrError {
        CdrError {
            message: self.message,
            field,
            why: why.into(),
        }
    }

    fn take(&mut self, field: &'static str, align: usize, n: usize) -> Result<&'a [u8], CdrError> {
        let start = self.at.div_ceil(align) * align;
        let end = start.checked_add(n).filter(|&e| e <= self.body.len());
        let Some(end) = end else {
            return Err(self.error(
                field,
                format!(
                    "truncated: {n} bytes needed at byte {}, the message has {}",
                    start + 4,
                    self.body.len() + 4
                ),
            ));
        };
        self.at = end;
        Ok(self.body.get(start..end).unwrap_or_default())
    }

    fn u8(&mut self, field: &'static str) -> Result<u8, CdrError> {
        Ok(self.take(field, 1, 1)?.first().copied().unwrap_or(0))
    }

    fn u32(&mut self, field: &'static str) -> Result<u32, CdrError> {
        let b: [u8; 4] = self.take(field, 4, 4)?.try_into().unwrap_or([0; 4]);
        Ok(if self.little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }

    fn i32(&mut self, field: &'static str) -> Result<i32, CdrError> {
        Ok(self.u32(field)? as i32)
    }

    fn f64(&mut self, field: &'static str) -> Result<f64, CdrError> {
        let b: [u8; 8] = self.take(field, 8, 8)?.try_into().unwrap_or([0; 8]);
        Ok(if self.little {
            f64::from_le_bytes(b)
        } else {
            f64::from_be_bytes(b)
        })
    }

    fn string(&mut self, field: &'static str) -> Result<String, CdrError> {
        let len = self.u32(field)? as usize;
        let bytes = self.take(field, 1, len)?;
        // The length counts the terminating NUL (absent only when 0).
        let text = match bytes.split_last() {
            Some((0, text)) => text,
            Some(_) => return Err(self.error(field, "string not NUL-terminated")),
            None => &[],
        };
        String::from_utf8(text.to_vec()).map_err(|_| self.error(field, "string is not UTF-8"))
    }

    fn bytes(&mut self, field: &'static str) -> Result<&'a [u8], CdrError> {
        let len = self.u32(field)? as usize;
        self.take(field, 1, len)
    }

    fn f64_seq(&mut self, field: &'static str) -> Result<Vec<f64>, CdrError> {
        let n = self.u32(field)? as usize;
        if n > self.body.len() / 8 + 1 {
            return Err(self.error(field, format!("{n} elements cannot fit in the message")));
        }
        (0..n).map(|_| self.f64(field)).collect()
    }

    fn f64_array<const N: usize>(&mut self, field: &'static str) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(field)?;
        }
        Ok(out)
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Header {
    pub stamp_sec: i32,
    pub stamp_nanosec: u32,
    pub frame_id: String,
}

impl Header {
    /// The stamp in ns since the epoch (negative seconds as 0).
    pub fn stamp_ns(&self) -> u64 {
        u64::try_from(self.stamp_sec).unwrap_or(0) * 1_000_000_000 + u64::from(self.stamp_nanosec)
    }

    fn read(c: &mut Cursor<'_>) -> Result<Header, CdrError> {
        Ok(Header {
            stamp_sec: c.i32("header.stamp.sec")?,
            stamp_nanosec: c.u32("header.stamp.nanosec")?,
            frame_id: c.string("header.frame_id")?,
        })
    }
}

/// `sensor_msgs/msg/Image`, its pixels borrowed from the message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image<'a> {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: bool,
    pub step: u32,
    pub data: &'a [u8],
}

/// Decodes a CDR `sensor_msgs/msg/Image`.
pub fn image(data: &[u8]) -> Result<Image<'_>, CdrError> {
    let mut c = Cursor::new(data, "sensor_msgs/msg/Image")?;
    Ok(Image {
        header: Header::read(&mut c)?,
        height: c.u32("height")?,
        width: c.u32("width")?,
        encoding: c.string("encoding")?,
        is_bigendian: c.u8("is_bigendian")? != 0,
        step: c.u32("step")?,
        data: c.bytes("data")?,
    })
}

/// `sensor_msgs/msg/CameraInfo` up to the projection matrix (binning and
/// region of interest are not needed and not read).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    /// Row-major 3×3: fx 0 cx / 0 fy cy / 0 0 1.
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
}

/// Decodes a CDR `sensor_msgs/msg/CameraInfo`.
pub fn camera_info(data: &[u8]) -> Result<CameraInfo, CdrError> {
    let mut c = Cursor::new(data, "sensor_msgs/msg/CameraInfo")?;
    Ok(CameraInfo {
        header: Header::read(&mut c)?,
        height: c.u32("height")?,
        width: c.u32("width")?,
        distortion_model: c.string("distortion_model")?,
        d: c.f64_seq("d")?,
        k: c.f64_array("k")?,
        r: c.f64_array("r")?,
        p: c.f64_array("p")?,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A little-endian CDR writer for the tests (what rosbag2 writes).
    #[derive(Default)]
    pub(crate) struct Writer(pub Vec<u8>);

    impl Writer {
        pub fn new() -> Writer {
            Writer(vec![0, 1, 0, 0])
        }
        fn align(&mut self, n: usize) {
            while (self.0.len() - 4) % n != 0 {
                self.0.push(0);
            }
        }
        pub fn u32(&mut self, v: u32) -> &mut Self {
            self.align(4);
            self.0.extend_from_slice(&v.to_le_bytes());
            self
        }
        pub fn f64(&mut self, v: f64) -> &mut Self {
            self.align(8);
            self.0.extend_from_slice(&v.to_le_bytes());
            self
        }
        pub fn string(&mut self, s: &str) -> &mut Self {
            self.u32(s.len() as u32 + 1);
            self.0.extend_from_slice(s.as_bytes());
            self.0.push(0);
            self
        }
        pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
            self.u32(b.len() as u32);
            self.0.extend_from_slice(b);
            self
        }
    }

    pub(crate) fn image_message(w: u32, h: u32, encoding: &str, step: u32, data: &[u8]) -> Vec<u8> {
        let mut m = Writer::new();
        m.u32(7).u32(500).string("kinect2_ir_optical_frame");
        m.u32(h).u32(w).string(encoding);
        m.0.push(0);
        m.u32(step).bytes(data);
        m.0
    }

    #[test]
    fn an_image_decodes_field_by_field() {
        let data: Vec<u8> = (0..12).collect();
        let msg = image_message(3, 2, "16UC1", 6, &data);
        let img = image(&msg).unwrap();
        assert_eq!(img.header.stamp_ns(), 7_000_000_500);
        assert_eq!(img.header.frame_id, "kinect2_ir_optical_frame");
        assert_eq!((img.width, img.height, img.step), (3, 2, 6));
        assert_eq!(img.encoding, "16UC1");
        assert_eq!(img.data, &data[..]);
    }

    #[test]
    fn camera_info_aligns_its_doubles_to_eight() {
        let mut m = Writer::new();
        // An odd-length frame id makes the doubles need padding.
        m.u32(1)
            .u32(2)
            .string("ab")
            .u32(424)
            .u32(512)
            .string("plumb_bob");
        m.u32(5);
        for v in [0.1, 0.2, 0.0, 0.0, 0.3] {
            m.f64(v);
        }
        let k = [365.0, 0.0, 256.5, 0.0, 366.0, 212.5, 0.0, 0.0, 1.0];
        for v in k {
            m.f64(v);
        }
        for _ in 0..21 {
            m.f64(0.5);
        }
        m.u32(0).u32(0);
        let info = camera_info(&m.0).unwrap();
        assert_eq!((info.width, info.height), (512, 424));
        assert_eq!(info.d, vec![0.1, 0.2, 0.0, 0.0, 0.3]);
        assert_eq!(info.k, k);
        assert_eq!(info.p, [0.5; 12]);
    }

    #[test]
    fn every_cut_and_corruption_is_an_error_not_a_panic() {
        let data: Vec<u8> = (0..12).collect();
        let msg = image_message(3, 2, "16UC1", 6, &data);
        for n in 0..msg.len() {
            let e = image(&msg[..n]).unwrap_err();
            assert!(e.to_string().contains("CDR sensor_msgs/msg/Image"), "{e}");
        }
        for i in 0..msg.len() {
            for v in [0u8, 0x7f, 0xff] {
                let mut m = msg.clone();
                m[i] = v;
                let _ = image(&m);
                let _ = camera_info(&m);
            }
        }
        let e = image(&[0x00, 0x03, 0, 0, 1, 2, 3, 4]).unwrap_err();
        assert!(e.to_string().contains("encapsulation header"), "{e}");
    }
}
