//! How a trial stores its camera frames (`softspin-record run --images raw|png|jpeg`), and the
//! encoders: raw `foxglove.RawImage` (`rgb8`, `16UC1`), or `foxglove.CompressedImage` with
//! depth always lossless as a 16-bit greyscale PNG and colour as an 8-bit RGB PNG (`png`) or a
//! JPEG (`jpeg`). PNGs use the `png` crate's fast mode (fdeflate), JPEGs the
//! `jpeg-encoder` crate (AVX2 when the CPU has it); both were chosen by measurement (`softspin-record-bench --images`) to keep
//! up with the camera on one core with room to spare.

use std::fmt;
use std::str::FromStr;

/// JPEG quality of `--images jpeg` unless `--jpeg-quality` says otherwise, chosen by
/// measurement (`scripts/bench-images.sh`, 50 simulated trials): at 85 (4:2:0 chroma) a trial
/// is 25.6 MB against 86.4 MB raw, with the same success labels and rewards within 0.001 turn
/// of the raw trials'; 90 (4:4:4) is 28.5 MB, just over a third of raw.
pub const DEFAULT_JPEG_QUALITY: u8 = 85;

/// How a trial's colour and depth frames are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ImageFormat {
    /// `foxglove.RawImage`: `rgb8` colour, `16UC1` little-endian depth (the chunks' zstd is
    /// the only compression).
    #[default]
    Raw,
    /// `foxglove.CompressedImage` `png`: lossless colour and depth.
    Png,
    /// `foxglove.CompressedImage`: colour `jpeg` at this quality (1..=100), depth `png`.
    Jpeg {
        /// JPEG quality, 1..=100.
        quality: u8,
    },
}

impl ImageFormat {
    /// The frames are `foxglove.CompressedImage`.
    pub fn is_compressed(self) -> bool {
        self != ImageFormat::Raw
    }

    /// `raw`, `png` or `jpeg`.
    pub fn name(self) -> &'static str {
        match self {
            ImageFormat::Raw => "raw",
            ImageFormat::Png => "png",
            ImageFormat::Jpeg { .. } => "jpeg",
        }
    }
}

impl fmt::Display for ImageFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ImageFormat::Jpeg { quality } => write!(f, "jpeg (quality {quality})"),
            other => f.write_str(other.name()),
        }
    }
}

impl FromStr for ImageFormat {
    type Err = String;

    /// `raw`, `png` or `jpeg` (at [`DEFAULT_JPEG_QUALITY`]).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "raw" => Ok(ImageFormat::Raw),
            "png" => Ok(ImageFormat::Png),
            "jpeg" | "jpg" => Ok(ImageFormat::Jpeg {
                quality: DEFAULT_JPEG_QUALITY,
            }),
            other => Err(format!(
                "{other:?} is not an image format: raw, png or jpeg"
            )),
        }
    }
}

/// Why a frame could not be encoded.
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    /// The PNG encoder refused the image.
    #[error("cannot encode a {width}x{height} frame as PNG: {source}")]
    Png {
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
        /// What the encoder said.
        #[source]
        source: png::EncodingError,
    },
    /// JPEG holds at most 65535x65535 pixels.
    #[error("a {width}x{height} frame is too large for JPEG (65535 pixels a side at most)")]
    TooLarge {
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
    },
    /// The JPEG encoder refused the image.
    #[error("cannot encode a {width}x{height} frame as JPEG: {source}")]
    Jpeg {
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
        /// What the encoder said.
        #[source]
        source: jpeg_encoder::EncodingError,
    },
}

fn png_of(
    data: &[u8],
    width: u32,
    height: u32,
    color: png::ColorType,
    depth: png::BitDepth,
) -> Result<Vec<u8>, EncodeError> {
    let err = |source| EncodeError::Png {
        width,
        height,
        source,
    };
    let mut out = Vec::with_capacity(data.len() / 2);
    let mut e = png::Encoder::new(&mut out, width, height);
    e.set_color(color);
    e.set_depth(depth);
    e.set_compression(png::Compression::Fast);
    let mut w = e.write_header().map_err(err)?;
    w.write_image_data(data).map_err(err)?;
    w.finish().map_err(err)?;
    Ok(out)
}

/// `rgb8` pixels as an 8-bit RGB PNG.
pub fn color_png(rgb: &[u8], width: u32, height: u32) -> Result<Vec<u8>, EncodeError> {
    png_of(
        rgb,
        width,
        height,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
    )
}

/// Depth in millimetres as a 16-bit greyscale PNG (lossless; PNG's samples are big-endian).
pub fn depth_png(depth_mm: &[u16], width: u32, height: u32) -> Result<Vec<u8>, EncodeError> {
    let be: Vec<u8> = depth_mm.iter().flat_map(|d| d.to_be_bytes()).collect();
    png_of(
        &be,
        width,
        height,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
    )
}

/// `rgb8` pixels as a baseline JPEG of `quality` (1..=100).
pub fn color_jpeg(
    rgb: &[u8],
    width: u32,
    height: u32,
    quality: u8,
) -> Result<Vec<u8>, EncodeError> {
    let err = |source| EncodeError::Jpeg {
        width,
        height,
        source,
    };
    let (Ok(w), Ok(h)) = (u16::try_from(width), u16::try_from(height)) else {
        return Err(EncodeError::TooLarge { width, height });
    };
    let mut out = Vec::with_capacity(rgb.len() / 8);
    let encoder = jpeg_encoder::Encoder::new(&mut out, quality.clamp(1, 100));
    encoder
        .encode(rgb, w, h, jpeg_encoder::ColorType::Rgb)
        .map_err(err)?;
    Ok(out)
}

/// A frame's colour in `format`: the `CompressedImage` format string and its data (`None` for
/// [`ImageFormat::Raw`]).
pub fn encode_color(
    format: ImageFormat,
    rgb: &[u8],
    width: u32,
    height: u32,
) -> Result<Option<(&'static str, Vec<u8>)>, EncodeError> {
    Ok(match format {
        ImageFormat::Raw => None,
        ImageFormat::Png => Some(("png", color_png(rgb, width, height)?)),
        ImageFormat::Jpeg { quality } => Some(("jpeg", color_jpeg(rgb, width, height, quality)?)),
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use super::*;

    #[test]
    fn formats_parse_by_name_and_jpeg_takes_the_default_quality() {
        assert_eq!("raw".parse::<ImageFormat>().unwrap(), ImageFormat::Raw);
        assert_eq!("png".parse::<ImageFormat>().unwrap(), ImageFormat::Png);
        assert_eq!(
            "jpeg".parse::<ImageFormat>().unwrap(),
            ImageFormat::Jpeg {
                quality: DEFAULT_JPEG_QUALITY
            }
        );
        assert!("webp".parse::<ImageFormat>().unwrap_err().contains("webp"));
    }

    #[test]
    fn a_depth_png_holds_the_millimetres_big_endian() {
        let mm: Vec<u16> = (0..6).map(|i| 300 + i * 1000).collect();
        let png = depth_png(&mm, 3, 2).unwrap();
        let mut r = png::Decoder::new(std::io::Cursor::new(png))
            .read_info()
            .unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!(
            (info.width, info.height, info.bit_depth),
            (3, 2, png::BitDepth::Sixteen)
        );
        let back: Vec<u16> = buf
            .chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]))
            .collect();
        assert_eq!(back, mm);
    }

    #[test]
    fn a_jpeg_is_smaller_than_its_pixels() {
        let rgb: Vec<u8> = (0..64 * 48 * 3).map(|i| (i % 251) as u8).collect();
        let j = color_jpeg(&rgb, 64, 48, 90).unwrap();
        assert!(j.starts_with(&[0xFF, 0xD8]) && j.len() < rgb.len());
    }
}
