//! The 8-byte point record and its RGB555 colour.

/// Nearest millimetre, halves away from zero. `f32::round` would do, but
/// on baseline x86-64 it is a libm call per coordinate; adding ±0.5 and
/// truncating is a couple of instructions. (`as` saturates and maps NaN to 0.)
#[inline]
fn round_mm(v: f32) -> i16 {
    (v + 0.5f32.copysign(v)) as i16
}

/// Size of one point on the wire, in bytes.
pub const POINT_LEN: usize = 8;

/// Bit 15 of the colour word is reserved: senders write 0, receivers clear it.
const RESERVED_COLOUR_BIT: u16 = 0x8000;

/// One point as carried on the wire: field coordinates in millimetres and an
/// RGB555 colour.
///
/// Field coordinates: origin at the field centre, z up, x along the line
/// from goal to goal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Hash)]
pub struct WirePoint {
    pub x_mm: i16,
    pub y_mm: i16,
    pub z_mm: i16,
    /// Bits 14..10 red, 9..5 green, 4..0 blue; bit 15 reserved (0).
    pub rgb555: u16,
}

impl WirePoint {
    pub const fn new(x_mm: i16, y_mm: i16, z_mm: i16, rgb555: u16) -> Self {
        Self {
            x_mm,
            y_mm,
            z_mm,
            rgb555,
        }
    }

    /// Builds a point from field coordinates in millimetres.
    ///
    /// Each coordinate is rounded to the nearest millimetre, halves away from
    /// zero, and saturated to the `i16` range (NaN becomes 0). Saturation is
    /// only a guard: the sender's crop box keeps real points far inside
    /// ±32.767 m.
    pub fn from_mm_f32(x_mm: f32, y_mm: f32, z_mm: f32, rgb: [u8; 3]) -> Self {
        let [r, g, b] = rgb;
        Self {
            x_mm: round_mm(x_mm),
            y_mm: round_mm(y_mm),
            z_mm: round_mm(z_mm),
            rgb555: pack_rgb555(r, g, b),
        }
    }

    /// The colour expanded back to 8 bits per channel.
    pub fn rgb(&self) -> [u8; 3] {
        unpack_rgb555(self.rgb555)
    }

    /// Little-endian wire form. The reserved colour bit is written as 0.
    pub fn to_le_bytes(&self) -> [u8; POINT_LEN] {
        let [x0, x1] = self.x_mm.to_le_bytes();
        let [y0, y1] = self.y_mm.to_le_bytes();
        let [z0, z1] = self.z_mm.to_le_bytes();
        let [c0, c1] = (self.rgb555 & !RESERVED_COLOUR_BIT).to_le_bytes();
        [x0, x1, y0, y1, z0, z1, c0, c1]
    }

    /// Parses the wire form. The reserved colour bit is ignored (cleared).
    pub fn from_le_bytes(bytes: [u8; POINT_LEN]) -> Self {
        let [x0, x1, y0, y1, z0, z1, c0, c1] = bytes;
        Self {
            x_mm: i16::from_le_bytes([x0, x1]),
            y_mm: i16::from_le_bytes([y0, y1]),
            z_mm: i16::from_le_bytes([z0, z1]),
            rgb555: u16::from_le_bytes([c0, c1]) & !RESERVED_COLOUR_BIT,
        }
    }
}

/// Packs 8-bit channels into RGB555, keeping the top 5 bits of each (`c >> 3`).
pub const fn pack_rgb555(r: u8, g: u8, b: u8) -> u16 {
    (((r >> 3) as u16) << 10) | (((g >> 3) as u16) << 5) | ((b >> 3) as u16)
}

/// Expands RGB555 to 8 bits per channel with `(c5 << 3) | (c5 >> 2)`, so 0
/// maps to 0 and 31 to 255. Bit 15 is ignored.
pub const fn unpack_rgb555(rgb555: u16) -> [u8; 3] {
    const fn expand(c5: u16) -> u8 {
        let c5 = (c5 & 0x1f) as u8;
        (c5 << 3) | (c5 >> 2)
    }
    [expand(rgb555 >> 10), expand(rgb555 >> 5), expand(rgb555)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_bit_order() {
        assert_eq!(pack_rgb555(255, 0, 0), 0x7c00);
        assert_eq!(pack_rgb555(0, 255, 0), 0x03e0);
        assert_eq!(pack_rgb555(0, 0, 255), 0x001f);
        assert_eq!(pack_rgb555(0x7, 0x7, 0x7), 0);
        assert_eq!(pack_rgb555(0x08, 0x10, 0x18), (1 << 10) | (2 << 5) | 3);
    }

    #[test]
    fn colour_expansion() {
        assert_eq!(unpack_rgb555(0x7fff), [255, 255, 255]);
        assert_eq!(unpack_rgb555(0xffff), [255, 255, 255]);
        assert_eq!(unpack_rgb555(0), [0, 0, 0]);
        assert_eq!(unpack_rgb555(0x8000), [0, 0, 0]);
        // c5 = 16 -> 128 | 4
        assert_eq!(unpack_rgb555(16 << 10), [132, 0, 0]);
        for c in 0..=255u8 {
            let [r, g, b] = unpack_rgb555(pack_rgb555(c, c, c));
            assert_eq!(r, g);
            assert_eq!(g, b);
            assert_eq!(r >> 3, c >> 3, "top 5 bits survive");
        }
    }

    #[test]
    fn from_mm_rounds_and_saturates() {
        let p = WirePoint::from_mm_f32(1.5, -1.5, 0.49, [255, 128, 0]);
        assert_eq!((p.x_mm, p.y_mm, p.z_mm), (2, -2, 0));
        assert_eq!(p.rgb555, pack_rgb555(255, 128, 0));
        let p = WirePoint::from_mm_f32(1e9, -1e9, f32::NAN, [0, 0, 0]);
        assert_eq!((p.x_mm, p.y_mm, p.z_mm), (i16::MAX, i16::MIN, 0));
        let p = WirePoint::from_mm_f32(f32::INFINITY, f32::NEG_INFINITY, -0.4, [0; 3]);
        assert_eq!((p.x_mm, p.y_mm, p.z_mm), (i16::MAX, i16::MIN, 0));
    }

    #[test]
    fn byte_roundtrip_and_reserved_bit() {
        let p = WirePoint::new(-1, 300, i16::MIN, 0x1234);
        assert_eq!(
            p.to_le_bytes(),
            [0xff, 0xff, 0x2c, 0x01, 0x00, 0x80, 0x34, 0x12]
        );
        assert_eq!(WirePoint::from_le_bytes(p.to_le_bytes()), p);
        let with_reserved = WirePoint::new(0, 0, 0, 0x8001);
        assert_eq!(with_reserved.to_le_bytes()[7], 0x00, "sender writes 0");
        let parsed = WirePoint::from_le_bytes([0, 0, 0, 0, 0, 0, 0x01, 0x80]);
        assert_eq!(parsed.rgb555, 0x0001, "receiver ignores bit 15");
    }
}
