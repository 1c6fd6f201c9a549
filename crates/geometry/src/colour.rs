use bytemuck::{Pod, Zeroable};

/// An 8-bit-per-channel colour.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct Rgb8 {
    pub r: u8,
    pub g: u8,
    pub b: u8,
}

impl Rgb8 {
    pub const fn new(r: u8, g: u8, b: u8) -> Self {
        Self { r, g, b }
    }

    /// The 5 high bits of each channel, red highest (bit 15 clear): the
    /// colour of a field-hop point (`pcs_frame::FieldCloud`) and of a point on the wire.
    #[inline(always)]
    pub const fn to_rgb555(self) -> u16 {
        (((self.r >> 3) as u16) << 10) | (((self.g >> 3) as u16) << 5) | ((self.b >> 3) as u16)
    }
}
