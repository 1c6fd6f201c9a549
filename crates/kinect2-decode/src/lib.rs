//! Kinect v2 raw depth decoding: one raw depth packet (ten 11-bit infrared
//! phase images) and the device's tables → depth in mm and IR, the same
//! numbers libfreenect2's CPU depth processor computes, several times
//! faster.
//!
//! A Kinect v2 does not send depth. Each frame it sends nine phase images
//! (three modulation frequencies × three phase offsets; a tenth is unused)
//! and the host computes depth from them: per frequency the phase and
//! amplitude of the returned light, a joint bilateral filter of the three
//! complex measurements, phase unwrapping across the frequencies, the
//! conversion to mm through the camera's x/z tables, and an edge-aware
//! filter that drops flying pixels at depth edges. libfreenect2's
//! `DumpPacketPipeline` hands the raw packets and tables out; this crate
//! does the rest ([`Decoder`]).
//!
//! The colour side: [`colour`] decodes the 1920 × 1080 colour JPEG and
//! [`registration`] maps it onto the depth pixels as libfreenect2's
//! `Registration::apply` does. [`FrameDecoder`] runs the three for a
//! frame, on one thread or, with a second core free, two.
//!
//! What it is not: no USB, no libfreenect2; it knows nothing
//! of pcs's frames (the caller copies [`DepthIrFrame`] where it needs it).
//! No `unsafe`: packets and tables may come from files.
//!
//! Equivalence with libfreenect2 is tested on committed fixtures made by
//! `harness/` (libfreenect2's own processor run on [`synthetic`] inputs).

pub mod colour;
mod decode;
mod fastmath;
pub mod frame;
pub mod registration;
pub mod synthetic;

pub use colour::{ColourDecoder, ColourError, ColourImage, ColourScale};
pub use decode::{Decoder, DepthIrFrame, Kernels};
pub use frame::{DecodeThreads, FrameDecoder, FrameError, FrameTimings};
pub use registration::{ColourCameraParams, IrCameraParams, Registration, RegistrationError};

/// Width of the depth and IR images (pixels).
pub const WIDTH: usize = 512;
/// Height of the depth and IR images (pixels).
pub const HEIGHT: usize = 424;
/// Pixels of an image.
pub const PIXELS: usize = WIDTH * HEIGHT;
/// Bytes of one sub-image: 512 × 424 codes of 11 bits.
pub const SUB_IMAGE_BYTES: usize = PIXELS * 11 / 8;
/// Bytes of a raw depth packet: ten sub-images.
pub const PACKET_BYTES: usize = 10 * SUB_IMAGE_BYTES;
/// Entries of the 11-bit → i16 lookup table.
pub const LUT_SIZE: usize = 2048;
/// Where the three P0 tables (512 × 424 little-endian u16 each) start in
/// the P0 tables command response: after a 32-byte header and a u16, each
/// table followed by two u16s.
pub const P0_TABLE_OFFSETS: [usize; 3] = [34, 34 + 2 * PIXELS + 4, 34 + 2 * (2 * PIXELS + 4)];
/// Smallest P0 tables response: the three tables and the u16 after the last.
pub const P0_TABLES_BYTES: usize = P0_TABLE_OFFSETS[2] + 2 * PIXELS + 2;

/// Decoding options, libfreenect2's `Config` (the depth range in mm here).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Config {
    /// Readings nearer than this become 0 (mm; only with the edge-aware
    /// filter on, as in libfreenect2).
    pub min_depth_mm: f32,
    /// Readings farther than this become 0 (mm; only with the edge-aware
    /// filter on).
    pub max_depth_mm: f32,
    /// The joint bilateral filter of the phase measurements.
    pub bilateral_filter: bool,
    /// The edge-aware filter (drops flying pixels) and the depth range.
    pub edge_aware_filter: bool,
}

impl Default for Config {
    /// libfreenect2's defaults with the range pcs uses (0.5–8 m rather than
    /// libfreenect2's 4.5 m), both filters on.
    fn default() -> Self {
        Self {
            min_depth_mm: 500.0,
            max_depth_mm: 8000.0,
            bilateral_filter: true,
            edge_aware_filter: true,
        }
    }
}

/// Input that cannot be decoded, naming what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// A raw depth packet shorter than ten sub-images.
    #[error("raw depth packet: {len} bytes, need at least {PACKET_BYTES} (10 sub-images)")]
    PacketLength { len: usize },
    /// A P0 tables response too short to hold the three tables.
    #[error("P0 tables response: {len} bytes, need at least {P0_TABLES_BYTES}")]
    P0Length { len: usize },
    /// A table with the wrong number of entries.
    #[error("{table}: {len} entries, need {need}")]
    TableLength {
        table: &'static str,
        len: usize,
        need: usize,
    },
}

/// The device tables the decoder needs, as libfreenect2's
/// `DumpPacketPipeline` hands them out, checked.
#[derive(Debug, Clone)]
pub struct DeviceTables {
    /// The three P0 tables in decoding order (the response's rows flipped
    /// vertically, as libfreenect2 does).
    p0: [Vec<u16>; 3],
    x: Vec<f32>,
    z: Vec<f32>,
    lut: Vec<i16>,
}

impl DeviceTables {
    /// Checks and keeps the tables: `p0_response` is `getDepthP0Tables`'s
    /// bytes, `x_table`/`z_table` 512·424 values each, `lut` 2048.
    pub fn new(
        p0_response: &[u8],
        x_table: &[f32],
        z_table: &[f32],
        lut: &[i16],
    ) -> Result<Self, DecodeError> {
        if p0_response.len() < P0_TABLES_BYTES {
            return Err(DecodeError::P0Length {
                len: p0_response.len(),
            });
        }
        for (table, len, need) in [
            ("x table", x_table.len(), PIXELS),
            ("z table", z_table.len(), PIXELS),
            ("lookup table", lut.len(), LUT_SIZE),
        ] {
            if len != need {
                return Err(DecodeError::TableLength { table, len, need });
            }
        }
        let p0 = P0_TABLE_OFFSETS.map(|offset| {
            let table = &p0_response[offset..offset + 2 * PIXELS];
            let mut flipped = vec![0u16; PIXELS];
            for (y, row) in flipped.chunks_exact_mut(WIDTH).enumerate() {
                let from = &table[(HEIGHT - 1 - y) * 2 * WIDTH..][..2 * WIDTH];
                for (v, b) in row.iter_mut().zip(from.chunks_exact(2)) {
                    *v = u16::from_le_bytes([b[0], b[1]]);
                }
            }
            flipped
        });
        Ok(Self {
            p0,
            x: x_table.to_vec(),
            z: z_table.to_vec(),
            lut: lut.to_vec(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::synthetic_tables;

    #[test]
    fn bad_tables_and_packets_are_errors_naming_what_and_how_long() {
        let raw = synthetic_tables(1);
        let (p0, x, z, lut) = (&raw.p0_response, &raw.x_table, &raw.z_table, &raw.lut);
        let message = |r: Result<DeviceTables, DecodeError>| r.unwrap_err().to_string();
        assert_eq!(
            message(DeviceTables::new(&p0[..1000], x, z, lut)),
            format!("P0 tables response: 1000 bytes, need at least {P0_TABLES_BYTES}")
        );
        assert_eq!(
            message(DeviceTables::new(p0, &x[1..], z, lut)),
            format!("x table: {} entries, need {PIXELS}", PIXELS - 1)
        );
        assert_eq!(
            message(DeviceTables::new(p0, x, &[], lut)),
            format!("z table: 0 entries, need {PIXELS}")
        );
        assert_eq!(
            message(DeviceTables::new(p0, x, z, &lut[..2047])),
            "lookup table: 2047 entries, need 2048"
        );
        let tables = DeviceTables::new(p0, x, z, lut).expect("whole tables");
        let mut decoder = Decoder::new(&tables, Config::default());
        let mut out = DepthIrFrame::default();
        let short = vec![0u8; PACKET_BYTES - 1];
        assert_eq!(
            decoder.decode(&short, &mut out).unwrap_err().to_string(),
            format!(
                "raw depth packet: {} bytes, need at least {PACKET_BYTES} (10 sub-images)",
                PACKET_BYTES - 1
            )
        );
    }
}
