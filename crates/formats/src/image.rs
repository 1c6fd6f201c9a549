//! Depth and colour images as RGB-D datasets store them.
//!
//! Depth: 16-bit single-channel PNG or TIFF (uncompressed, PackBits, LZW or
//! Deflate), 0 = no reading. Datasets differ in the unit: PCL, Open3D's
//! Redwood frames and most sensors store millimetres (1000 units per metre);
//! the TUM RGB-D benchmark stores 1/5000 m. [`read_depth`] converts to
//! millimetres so every frame source hands the pipeline the same unit;
//! [`read_depth_raw`] keeps the stored values.
//!
//! Colour: 8-bit RGB from PNG (grey, grey+alpha, RGB, RGBA, palette; 16-bit
//! is reduced to 8), JPEG, or TIFF (grey, RGB or RGBA, interleaved).
//!
//! The format is recognised by the file's first bytes, not its name.

use std::io::Cursor;
use std::path::Path;

use crate::Error;
use crate::error::read_file;

/// Units per metre of millimetre depth (PCL, Open3D, Kinect, RealSense).
pub const MILLIMETRES_PER_M: f64 = 1000.0;
/// Units per metre of the TUM RGB-D benchmark's depth PNGs.
pub const TUM_UNITS_PER_M: f64 = 5000.0;

/// A depth image, row-major, 0 = no reading.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    pub depth: Vec<u16>,
}

/// An 8-bit colour image, row-major.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ColourImage {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<[u8; 3]>,
}

/// What is wrong with an image file's content.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImageError {
    #[error("not a PNG, TIFF or JPEG file (first bytes: {first_bytes})")]
    UnknownFormat { first_bytes: String },
    #[error("{format} decoding failed: {message}")]
    Decode {
        format: &'static str,
        message: String,
    },
    #[error("{format} is {layout}; depth must be 16-bit single-channel")]
    NotDepth {
        format: &'static str,
        layout: String,
    },
    #[error("{format} is {layout}; colour must be 8-bit grey, RGB or RGBA")]
    NotColour {
        format: &'static str,
        layout: String,
    },
    #[error("JPEG cannot hold 16-bit depth; depth must be PNG or TIFF")]
    JpegDepth,
    #[error("{format} decoder returned {found} samples for {width}×{height}×{channels}")]
    ShortData {
        format: &'static str,
        width: u32,
        height: u32,
        channels: u32,
        found: usize,
    },
    #[error("depth scale {value} units per metre is not a positive finite number")]
    BadDepthScale { value: f64 },
    #[error(
        "depth {raw} at pixel (u {u}, v {v}) is {mm} mm at {units_per_m} units per metre, more than 65535 mm"
    )]
    DepthOverflow {
        u: u32,
        v: u32,
        raw: u16,
        mm: f64,
        units_per_m: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Png,
    Tiff,
    Jpeg,
}

fn sniff(bytes: &[u8]) -> Result<Format, ImageError> {
    match bytes {
        [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A, ..] => Ok(Format::Png),
        // Classic TIFF (42) and BigTIFF (43), either byte order.
        [b'I', b'I', 42 | 43, 0, ..] | [b'M', b'M', 0, 42 | 43, ..] => Ok(Format::Tiff),
        [0xFF, 0xD8, 0xFF, ..] => Ok(Format::Jpeg),
        _ => Err(ImageError::UnknownFormat {
            first_bytes: bytes
                .iter()
                .take(8)
                .map(|b| format!("{b:02x}"))
                .collect::<Vec<_>>()
                .join(" "),
        }),
    }
}

fn image_error(path: &Path) -> impl FnOnce(ImageError) -> Error + '_ {
    move |source| Error::Image {
        file: path.to_path_buf(),
        source: Box::new(source),
    }
}

/// Reads a depth image and converts it to millimetres from `units_per_m`
/// ([`MILLIMETRES_PER_M`] for mm files, [`TUM_UNITS_PER_M`] for TUM).
pub fn read_depth(path: impl AsRef<Path>, units_per_m: f64) -> Result<DepthImage, Error> {
    let path = path.as_ref();
    let bytes = read_file(path)?;
    decode_depth(&bytes, units_per_m).map_err(image_error(path))
}

/// Reads a depth image keeping the stored values.
pub fn read_depth_raw(path: impl AsRef<Path>) -> Result<DepthImage, Error> {
    let path = path.as_ref();
    let bytes = read_file(path)?;
    decode_depth_raw(&bytes).map_err(image_error(path))
}

/// Reads a colour image.
pub fn read_colour(path: impl AsRef<Path>) -> Result<ColourImage, Error> {
    let path = path.as_ref();
    let bytes = read_file(path)?;
    decode_colour(&bytes).map_err(image_error(path))
}

/// Reads a registered depth/colour pair (depth converted to mm) and checks
/// they are the same size.
pub fn read_rgbd(
    depth_path: impl AsRef<Path>,
    colour_path: impl AsRef<Path>,
    units_per_m: f64,
) -> Result<(DepthImage, ColourImage), Error> {
    let (depth_path, colour_path) = (depth_path.as_ref(), colour_path.as_ref());
    let depth = read_depth(depth_path, units_per_m)?;
    let colour = read_colour(colour_path)?;
    if (depth.width, depth.height) != (colour.width, colour.height) {
        return Err(Error::SizeMismatch {
            depth_file: depth_path.to_path_buf(),
            depth_width: depth.width,
            depth_height: depth.height,
            colour_file: colour_path.to_path_buf(),
            colour_width: colour.width,
            colour_height: colour.height,
        });
    }
    Ok((depth, colour))
}

/// Decodes a depth image and converts it to millimetres.
pub fn decode_depth(bytes: &[u8], units_per_m: f64) -> Result<DepthImage, ImageError> {
    to_millimetres(decode_depth_raw(bytes)?, units_per_m)
}

/// Converts stored depth at `units_per_m` to millimetres, rounding to the
/// nearest millimetre (TUM: value × 1000 / 5000). 0 stays 0.
pub fn to_millimetres(image: DepthImage, units_per_m: f64) -> Result<DepthImage, ImageError> {
    if !(units_per_m.is_finite() && units_per_m > 0.0) {
        return Err(ImageError::BadDepthScale { value: units_per_m });
    }
    if units_per_m == MILLIMETRES_PER_M {
        return Ok(image);
    }
    let width = image.width.max(1);
    let mut depth = image.depth;
    for (i, d) in depth.iter_mut().enumerate() {
        let mm = (f64::from(*d) * MILLIMETRES_PER_M / units_per_m).round();
        if mm > f64::from(u16::MAX) {
            let i = i as u64;
            return Err(ImageError::DepthOverflow {
                u: (i % u64::from(width)) as u32,
                v: (i / u64::from(width)) as u32,
                raw: *d,
                mm,
                units_per_m,
            });
        }
        *d = mm as u16;
    }
    Ok(DepthImage { depth, ..image })
}

/// Decodes a 16-bit single-channel PNG or TIFF, keeping stored values.
pub fn decode_depth_raw(bytes: &[u8]) -> Result<DepthImage, ImageError> {
    match sniff(bytes)? {
        Format::Png => png_depth(bytes),
        Format::Tiff => tiff_depth(bytes),
        Format::Jpeg => Err(ImageError::JpegDepth),
    }
}

/// Decodes an 8-bit colour PNG, JPEG or TIFF.
pub fn decode_colour(bytes: &[u8]) -> Result<ColourImage, ImageError> {
    match sniff(bytes)? {
        Format::Png => png_colour(bytes),
        Format::Tiff => tiff_colour(bytes),
        Format::Jpeg => jpeg_colour(bytes),
    }
}

fn png_err(e: png::DecodingError) -> ImageError {
    ImageError::Decode {
        format: "PNG",
        message: e.to_string(),
    }
}

fn tiff_err(e: tiff::TiffError) -> ImageError {
    ImageError::Decode {
        format: "TIFF",
        message: e.to_string(),
    }
}

fn short(format: &'static str, width: u32, height: u32, channels: u32, found: usize) -> ImageError {
    ImageError::ShortData {
        format,
        width,
        height,
        channels,
        found,
    }
}

fn pixel_count(width: u32, height: u32) -> usize {
    (width as usize).saturating_mul(height as usize)
}

/// Decodes one PNG frame; the buffer is rows of `line_size` bytes.
fn png_frame(
    bytes: &[u8],
    transformations: png::Transformations,
) -> Result<(png::OutputInfo, Vec<u8>), ImageError> {
    let mut decoder = png::Decoder::new(Cursor::new(bytes));
    decoder.set_transformations(transformations);
    let mut reader = decoder.read_info().map_err(png_err)?;
    let size = reader.output_buffer_size().ok_or(ImageError::Decode {
        format: "PNG",
        message: "image too large".to_string(),
    })?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(png_err)?;
    Ok((info, buf))
}

fn png_depth(bytes: &[u8]) -> Result<DepthImage, ImageError> {
    let (info, buf) = png_frame(bytes, png::Transformations::IDENTITY)?;
    if (info.color_type, info.bit_depth) != (png::ColorType::Grayscale, png::BitDepth::Sixteen) {
        return Err(ImageError::NotDepth {
            format: "PNG",
            layout: format!("{:?} {:?}-bit", info.color_type, info.bit_depth as u8),
        });
    }
    let (w, h) = (info.width, info.height);
    let row_bytes = (w as usize).saturating_mul(2);
    let mut depth = Vec::with_capacity(pixel_count(w, h));
    for row in buf.chunks(info.line_size.max(1)).take(h as usize) {
        let row = row
            .get(..row_bytes)
            .ok_or(short("PNG", w, h, 1, depth.len()))?;
        // PNG stores 16-bit samples big endian.
        depth.extend(row.chunks_exact(2).map(|s| match s {
            &[hi, lo] => u16::from_be_bytes([hi, lo]),
            _ => 0,
        }));
    }
    if depth.len() != pixel_count(w, h) {
        return Err(short("PNG", w, h, 1, depth.len()));
    }
    Ok(DepthImage {
        width: w,
        height: h,
        depth,
    })
}

fn png_colour(bytes: &[u8]) -> Result<ColourImage, ImageError> {
    let (info, buf) = png_frame(bytes, png::Transformations::normalize_to_color8())?;
    let channels = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => {
            return Err(ImageError::NotColour {
                format: "PNG",
                layout: "indexed after expansion".to_string(),
            });
        }
    };
    let (w, h) = (info.width, info.height);
    let row_bytes = (w as usize).saturating_mul(channels);
    let mut interleaved = Vec::with_capacity(pixel_count(w, h).saturating_mul(channels));
    for row in buf.chunks(info.line_size.max(1)).take(h as usize) {
        let row =
            row.get(..row_bytes)
                .ok_or(short("PNG", w, h, channels as u32, interleaved.len()))?;
        interleaved.extend_from_slice(row);
    }
    to_rgb("PNG", w, h, channels, &interleaved)
}

/// Interleaved 8-bit samples (1–4 channels) to RGB pixels.
fn to_rgb(
    format: &'static str,
    width: u32,
    height: u32,
    channels: usize,
    samples: &[u8],
) -> Result<ColourImage, ImageError> {
    let n = pixel_count(width, height);
    if samples.len() != n.saturating_mul(channels) || channels == 0 {
        return Err(short(format, width, height, channels as u32, samples.len()));
    }
    let pixels = samples
        .chunks_exact(channels)
        .map(|p| match p {
            &[g] | &[g, _] => [g, g, g],
            &[r, g, b] | &[r, g, b, _] => [r, g, b],
            _ => [0, 0, 0],
        })
        .collect();
    Ok(ColourImage {
        width,
        height,
        pixels,
    })
}

fn tiff_decoder(bytes: &[u8]) -> Result<tiff::decoder::Decoder<Cursor<&[u8]>>, ImageError> {
    let mut decoder = tiff::decoder::Decoder::new(Cursor::new(bytes)).map_err(tiff_err)?;
    // Separate colour planes would come back as only the first plane.
    if let Ok(Some(2u16)) = decoder.find_tag_unsigned(tiff::tags::Tag::PlanarConfiguration) {
        return Err(ImageError::Decode {
            format: "TIFF",
            message: "planar (separate-plane) images are not supported".to_string(),
        });
    }
    Ok(decoder)
}

fn tiff_depth(bytes: &[u8]) -> Result<DepthImage, ImageError> {
    let mut decoder = tiff_decoder(bytes)?;
    let (w, h) = decoder.dimensions().map_err(tiff_err)?;
    let colour = decoder.colortype().map_err(tiff_err)?;
    if colour != tiff::ColorType::Gray(16) {
        return Err(ImageError::NotDepth {
            format: "TIFF",
            layout: format!("{colour:?}"),
        });
    }
    match decoder.read_image().map_err(tiff_err)? {
        tiff::decoder::DecodingResult::U16(depth) if depth.len() == pixel_count(w, h) => {
            Ok(DepthImage {
                width: w,
                height: h,
                depth,
            })
        }
        tiff::decoder::DecodingResult::U16(depth) => Err(short("TIFF", w, h, 1, depth.len())),
        _ => Err(ImageError::NotDepth {
            format: "TIFF",
            layout: "16-bit grey but not unsigned samples".to_string(),
        }),
    }
}

fn tiff_colour(bytes: &[u8]) -> Result<ColourImage, ImageError> {
    let mut decoder = tiff_decoder(bytes)?;
    let (w, h) = decoder.dimensions().map_err(tiff_err)?;
    let colour = decoder.colortype().map_err(tiff_err)?;
    let channels = match colour {
        tiff::ColorType::Gray(8) => 1,
        tiff::ColorType::GrayA(8) => 2,
        tiff::ColorType::RGB(8) => 3,
        tiff::ColorType::RGBA(8) => 4,
        other => {
            return Err(ImageError::NotColour {
                format: "TIFF",
                layout: format!("{other:?}"),
            });
        }
    };
    match decoder.read_image().map_err(tiff_err)? {
        tiff::decoder::DecodingResult::U8(samples) => to_rgb("TIFF", w, h, channels, &samples),
        _ => Err(ImageError::NotColour {
            format: "TIFF",
            layout: format!("{colour:?} with non-byte samples"),
        }),
    }
}

fn jpeg_colour(bytes: &[u8]) -> Result<ColourImage, ImageError> {
    use zune_jpeg::zune_core::bytestream::ZCursor;
    use zune_jpeg::zune_core::colorspace::ColorSpace;
    use zune_jpeg::zune_core::options::DecoderOptions;

    let jpeg_err = |e: zune_jpeg::errors::DecodeErrors| ImageError::Decode {
        format: "JPEG",
        message: e.to_string(),
    };
    let options = DecoderOptions::default().jpeg_set_out_colorspace(ColorSpace::RGB);
    let mut decoder = zune_jpeg::JpegDecoder::new_with_options(ZCursor::new(bytes), options);
    decoder.decode_headers().map_err(jpeg_err)?;
    let (w, h) = decoder.dimensions().ok_or(ImageError::Decode {
        format: "JPEG",
        message: "no image dimensions".to_string(),
    })?;
    let samples = decoder.decode().map_err(jpeg_err)?;
    let (w, h) = (w as u32, h as u32);
    let channels = decoder
        .output_colorspace()
        .map_or(3, |c| c.num_components());
    to_rgb("JPEG", w, h, channels, &samples)
}
