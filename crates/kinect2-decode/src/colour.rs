//! Decoding the Kinect v2's colour JPEG (1920 × 1080, baseline, 4:2:2) to
//! the pixels registration takes.
//!
//! The device sends one JPEG per frame; libfreenect2 decodes it with
//! TurboJPEG to 1920 × 1080 BGRX. [`ColourDecoder`] decodes it with
//! `zune-jpeg` (plain Rust, no C) into a reused [`ColourImage`].
//!
//! What it is not: a general JPEG reader (only 1920 × 1080 images are
//! accepted, as registration needs), and it does not flip or scale.

use zune_jpeg::zune_core::bytestream::ZCursor;
use zune_jpeg::zune_core::colorspace::ColorSpace;
use zune_jpeg::zune_core::options::DecoderOptions;

/// Width of the colour image (pixels).
pub const COLOUR_WIDTH: usize = 1920;
/// Height of the colour image (pixels).
pub const COLOUR_HEIGHT: usize = 1080;
/// Pixels of the colour image.
pub const COLOUR_PIXELS: usize = COLOUR_WIDTH * COLOUR_HEIGHT;

/// A colour JPEG that cannot be decoded, naming what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ColourError {
    /// The JPEG decoder's own error (truncated data, bad markers, …).
    #[error("colour JPEG ({len} bytes): {message}")]
    Jpeg { len: usize, message: String },
    /// A JPEG of another size than the Kinect v2's.
    #[error("colour JPEG: {width} × {height} pixels, need 1920 × 1080")]
    Size { width: usize, height: usize },
    /// Pixels for [`ColourImage::from_bgrx`] of the wrong count.
    #[error("colour image: {len} pixels, need {COLOUR_PIXELS} (1920 × 1080)")]
    Pixels { len: usize },
}

/// One decoded colour frame, 1920 × 1080, in the JPEG's own orientation
/// (the one libfreenect2's colour frames have).
#[derive(Debug, Clone)]
pub struct ColourImage {
    /// B, G, R, 255 per pixel, row-major.
    bgrx: Vec<[u8; 4]>,
}

impl Default for ColourImage {
    fn default() -> Self {
        Self {
            bgrx: vec![[0, 0, 0, 255]; COLOUR_PIXELS],
        }
    }
}

impl ColourImage {
    /// An image from 1920 × 1080 B, G, R, X pixels (row-major).
    pub fn from_bgrx(bgrx: Vec<[u8; 4]>) -> Result<Self, ColourError> {
        if bgrx.len() != COLOUR_PIXELS {
            return Err(ColourError::Pixels { len: bgrx.len() });
        }
        Ok(Self { bgrx })
    }

    /// Pixel (x, y) as B, G, R, X.
    pub fn bgrx(&self, x: usize, y: usize) -> [u8; 4] {
        self.bgrx[y * COLOUR_WIDTH + x]
    }

    /// The pixel at row-major index `i` (< [`COLOUR_PIXELS`]).
    pub(crate) fn bgrx_at(&self, i: usize) -> [u8; 4] {
        self.bgrx[i]
    }
}

/// Decodes colour JPEGs into one reused image.
#[derive(Debug, Default)]
pub struct ColourDecoder {
    image: ColourImage,
    bytes: Vec<u8>,
}

impl ColourDecoder {
    /// A decoder (allocates its 8 MB image on first use).
    pub fn new() -> Self {
        Self::default()
    }

    /// Decodes one JPEG; the image stays valid until the next call.
    pub fn decode(&mut self, jpeg: &[u8]) -> Result<&ColourImage, ColourError> {
        let jpeg_err = |e: zune_jpeg::errors::DecodeErrors| ColourError::Jpeg {
            len: jpeg.len(),
            message: e.to_string(),
        };
        let options = DecoderOptions::default()
            .jpeg_set_out_colorspace(ColorSpace::BGRA)
            .set_max_width(COLOUR_WIDTH)
            .set_max_height(COLOUR_HEIGHT);
        let mut decoder = zune_jpeg::JpegDecoder::new_with_options(ZCursor::new(jpeg), options);
        decoder.decode_headers().map_err(jpeg_err)?;
        let (width, height) = decoder.dimensions().ok_or_else(|| ColourError::Jpeg {
            len: jpeg.len(),
            message: "no frame header".to_string(),
        })?;
        if (width, height) != (COLOUR_WIDTH, COLOUR_HEIGHT) {
            return Err(ColourError::Size { width, height });
        }
        if decoder.output_colorspace() != Some(ColorSpace::BGRA) {
            return Err(ColourError::Jpeg {
                len: jpeg.len(),
                message: format!(
                    "not a colour (YCbCr) JPEG: decodes to {:?}",
                    decoder.output_colorspace()
                ),
            });
        }
        self.bytes.resize(COLOUR_PIXELS * 4, 0);
        decoder.decode_into(&mut self.bytes).map_err(jpeg_err)?;
        if self.image.bgrx.len() != COLOUR_PIXELS {
            self.image.bgrx = vec![[0; 4]; COLOUR_PIXELS];
        }
        for (p, b) in self.image.bgrx.iter_mut().zip(self.bytes.chunks_exact(4)) {
            *p = [b[0], b[1], b[2], b[3]];
        }
        Ok(&self.image)
    }
}
