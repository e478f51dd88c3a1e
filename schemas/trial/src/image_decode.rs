//! Image payloads decoded into a [`crate::Frame`]'s pixels: PNG (8-bit RGB, RGBA or grey
//! colour; 16-bit grey depth, millimetres), JPEG colour, ROS's `compressedDepth` PNG (after
//! its 12-byte config header), and the raw encodings a ROS camera driver publishes (`rgb8`,
//! `bgr8`, `16UC1` millimetres, `32FC1` metres). Every size is checked against the
//! calibration's before pixels are handed on; a problem is a sentence for the caller's error.

use std::io::Cursor;

/// Width and height the calibration gives.
pub(crate) type Size = (u32, u32);

fn pixels(size: Size) -> usize {
    size.0 as usize * size.1 as usize
}

pub(crate) fn check_size(what: &str, got: Size, want: Size) -> Result<(), String> {
    if got != want {
        return Err(format!(
            "{what} is {}x{}, the calibration says {}x{}",
            got.0, got.1, want.0, want.1
        ));
    }
    Ok(())
}

/// Decodes a PNG into its samples (16-bit samples big-endian, as PNG stores them), its colour
/// type and bit depth.
fn png_samples(data: &[u8]) -> Result<(Vec<u8>, png::OutputInfo), String> {
    let mut decoder = png::Decoder::new(Cursor::new(data));
    // Palettes and low bit depths expanded to 8 bits; 16-bit samples kept.
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder
        .read_info()
        .map_err(|e| format!("the PNG does not decode: {e}"))?;
    let size = reader
        .output_buffer_size()
        .ok_or("the PNG's image is too large to decode")?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("the PNG does not decode: {e}"))?;
    buf.truncate(info.buffer_size());
    Ok((buf, info))
}

/// An 8-bit RGB image from a PNG of RGB, RGBA or grey pixels.
pub(crate) fn png_rgb(data: &[u8], size: Size) -> Result<Vec<u8>, String> {
    let (buf, info) = png_samples(data)?;
    check_size("the PNG", (info.width, info.height), size)?;
    if info.bit_depth != png::BitDepth::Eight {
        return Err(format!(
            "the colour PNG has {:?}-bit samples, not 8",
            info.bit_depth
        ));
    }
    let n = pixels(size);
    Ok(match info.color_type {
        png::ColorType::Rgb => buf,
        png::ColorType::Rgba => buf
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        png::ColorType::Grayscale => buf.iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => buf
            .chunks_exact(2)
            .flat_map(|p| [p[0], p[0], p[0]])
            .collect(),
        png::ColorType::Indexed => {
            return Err("the colour PNG's palette did not expand".into());
        }
    })
    .and_then(|rgb: Vec<u8>| {
        if rgb.len() == n * 3 {
            Ok(rgb)
        } else {
            Err(format!(
                "the colour PNG holds {} bytes, not {}",
                rgb.len(),
                n * 3
            ))
        }
    })
}

/// Depth in millimetres from a 16-bit greyscale PNG.
pub(crate) fn png_depth(data: &[u8], size: Size) -> Result<Vec<u16>, String> {
    let (buf, info) = png_samples(data)?;
    check_size("the depth PNG", (info.width, info.height), size)?;
    if info.color_type != png::ColorType::Grayscale || info.bit_depth != png::BitDepth::Sixteen {
        return Err(format!(
            "the depth PNG is {:?} with {:?}-bit samples, not 16-bit greyscale",
            info.color_type, info.bit_depth
        ));
    }
    if buf.len() != pixels(size) * 2 {
        return Err(format!(
            "the depth PNG holds {} bytes, not {}",
            buf.len(),
            pixels(size) * 2
        ));
    }
    Ok(buf
        .chunks_exact(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]))
        .collect())
}

/// An 8-bit RGB image from a JPEG.
pub(crate) fn jpeg_rgb(data: &[u8], size: Size) -> Result<Vec<u8>, String> {
    use zune_jpeg::zune_core::colorspace::ColorSpace;
    use zune_jpeg::zune_core::options::DecoderOptions;
    let options = DecoderOptions::default().jpeg_set_out_colorspace(ColorSpace::RGB);
    let mut decoder = zune_jpeg::JpegDecoder::new_with_options(Cursor::new(data), options);
    decoder
        .decode_headers()
        .map_err(|e| format!("the JPEG does not decode: {e}"))?;
    let info = decoder.info().ok_or("the JPEG has no frame header")?;
    check_size(
        "the JPEG",
        (u32::from(info.width), u32::from(info.height)),
        size,
    )?;
    let rgb = decoder
        .decode()
        .map_err(|e| format!("the JPEG does not decode: {e}"))?;
    if rgb.len() != pixels(size) * 3 {
        return Err(format!(
            "the JPEG decodes to {} bytes, not {}",
            rgb.len(),
            pixels(size) * 3
        ));
    }
    Ok(rgb)
}

/// A compressed colour image by its format string (`png`, `jpeg`, or ROS's `rgb8; jpeg
/// compressed bgr8` and the like: the codec is the word `png`, `jpeg` or `jpg` in it; ROS's
/// image_transport compresses the bgr8 order as the JPEG and PNG standards' RGB, so the
/// pixels come out RGB either way).
pub(crate) fn compressed_rgb(format: &str, data: &[u8], size: Size) -> Result<Vec<u8>, String> {
    let f = format.to_ascii_lowercase();
    if f.contains("png") {
        png_rgb(data, size)
    } else if f.contains("jpeg") || f.contains("jpg") {
        jpeg_rgb(data, size)
    } else {
        Err(format!(
            "colour format {format:?} is not supported (png or jpeg)"
        ))
    }
}

/// Bytes of compressed_depth_image_transport's config header before the PNG: the format
/// (i32), then depthQuantA and depthQuantB (f32), used only for 32-bit inverse-depth RVL/PNG.
pub(crate) const COMPRESSED_DEPTH_HEADER: usize = 12;

/// Depth in millimetres from a compressed depth image: `png` (softspin's own, 16-bit grey) or
/// compressed_depth_image_transport's `16UC1; compressedDepth png` (its 12-byte config header,
/// then the PNG). Other formats (`32FC1; compressedDepth`, RVL) are refused naming them.
pub(crate) fn compressed_depth(format: &str, data: &[u8], size: Size) -> Result<Vec<u16>, String> {
    let f = format.trim();
    if f == "png" {
        return png_depth(data, size);
    }
    let lower = f.to_ascii_lowercase();
    if lower.starts_with("16uc1") && lower.contains("compresseddepth") && !lower.contains("rvl") {
        let png = data.get(COMPRESSED_DEPTH_HEADER..).ok_or_else(|| {
            format!(
                "the compressedDepth image has {} bytes, fewer than its {COMPRESSED_DEPTH_HEADER}-byte header",
                data.len()
            )
        })?;
        return png_depth(png, size);
    }
    Err(format!(
        "depth format {format:?} is not supported (\"16UC1; compressedDepth png\" or softspin's \"png\")"
    ))
}

/// RGB from a raw `rgb8` or `bgr8` image of `step` bytes per row.
pub(crate) fn raw_rgb(
    encoding: &str,
    step: u32,
    data: &[u8],
    size: Size,
) -> Result<Vec<u8>, String> {
    let swap = match encoding {
        "rgb8" => false,
        "bgr8" => true,
        other => {
            return Err(format!(
                "colour encoding {other:?} is not supported (rgb8 or bgr8)"
            ));
        }
    };
    let rows = rows(step, 3, data, size)?;
    let mut out = Vec::with_capacity(pixels(size) * 3);
    for row in rows {
        if swap {
            out.extend(row.chunks_exact(3).flat_map(|p| [p[2], p[1], p[0]]));
        } else {
            out.extend_from_slice(row);
        }
    }
    Ok(out)
}

/// Depth in millimetres from a raw `16UC1` (millimetres) or `32FC1` (metres) image; a 32-bit
/// depth that is not a finite positive number, or beyond 65.535 m, is 0 (no reading).
pub(crate) fn raw_depth(
    encoding: &str,
    big_endian: bool,
    step: u32,
    data: &[u8],
    size: Size,
) -> Result<Vec<u16>, String> {
    let mut out = Vec::with_capacity(pixels(size));
    match encoding {
        "16UC1" | "mono16" => {
            for row in rows(step, 2, data, size)? {
                out.extend(row.chunks_exact(2).map(|b| {
                    if big_endian {
                        u16::from_be_bytes([b[0], b[1]])
                    } else {
                        u16::from_le_bytes([b[0], b[1]])
                    }
                }));
            }
        }
        "32FC1" => {
            for row in rows(step, 4, data, size)? {
                out.extend(row.chunks_exact(4).map(|b| {
                    let b = [b[0], b[1], b[2], b[3]];
                    let m = if big_endian {
                        f32::from_be_bytes(b)
                    } else {
                        f32::from_le_bytes(b)
                    };
                    metres_to_mm(m)
                }));
            }
        }
        other => {
            return Err(format!(
                "depth encoding {other:?} is not supported (16UC1 millimetres or 32FC1 metres)"
            ));
        }
    }
    Ok(out)
}

/// Metres to whole millimetres; no reading (0) for what is not a depth.
fn metres_to_mm(m: f32) -> u16 {
    let mm = f64::from(m) * 1000.0;
    if (0.5..65535.5).contains(&mm) {
        mm.round() as u16
    } else {
        0
    }
}

/// The rows of a raw image, each `width * bytes_per_pixel` bytes of a `step`-byte row.
fn rows(step: u32, bytes_per_pixel: usize, data: &[u8], size: Size) -> Result<Vec<&[u8]>, String> {
    let row = size.0 as usize * bytes_per_pixel;
    let step = step as usize;
    if step < row {
        return Err(format!(
            "its step is {step} bytes, fewer than {row} for {} pixels",
            size.0
        ));
    }
    let h = size.1 as usize;
    let need = step * h.saturating_sub(1) + row;
    if h == 0 || data.len() < need {
        return Err(format!(
            "it holds {} bytes, {need} needed for {}x{} at step {step}",
            data.len(),
            size.0,
            size.1
        ));
    }
    Ok((0..h).map(|y| &data[y * step..y * step + row]).collect())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use super::*;

    fn png_of(w: u32, h: u32, color: png::ColorType, depth: png::BitDepth, data: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        let mut e = png::Encoder::new(&mut out, w, h);
        e.set_color(color);
        e.set_depth(depth);
        e.write_header().unwrap().write_image_data(data).unwrap();
        out
    }

    #[test]
    fn sixteen_bit_png_depth_and_its_compressed_depth_form_decode_to_the_same_millimetres() {
        let mm: Vec<u16> = (0..12u16).map(|i| i * 4000 + 7).collect();
        let be: Vec<u8> = mm.iter().flat_map(|d| d.to_be_bytes()).collect();
        let png = png_of(4, 3, png::ColorType::Grayscale, png::BitDepth::Sixteen, &be);
        assert_eq!(png_depth(&png, (4, 3)).unwrap(), mm);
        let mut ros = vec![0u8; COMPRESSED_DEPTH_HEADER];
        ros.extend_from_slice(&png);
        assert_eq!(
            compressed_depth("16UC1; compressedDepth png", &ros, (4, 3)).unwrap(),
            mm
        );
        let e = compressed_depth("32FC1; compressedDepth png", &ros, (4, 3)).unwrap_err();
        assert!(e.contains("32FC1; compressedDepth png"), "{e}");
        let e = png_depth(&png, (3, 4)).unwrap_err();
        assert!(e.contains("4x3") && e.contains("3x4"), "{e}");
    }

    #[test]
    fn bgr8_is_swapped_and_padded_rows_are_cut_to_width() {
        // 2x2, step 8 (2 bytes of padding per row).
        let data = [1, 2, 3, 4, 5, 6, 0, 0, 7, 8, 9, 10, 11, 12, 0, 0];
        assert_eq!(
            raw_rgb("bgr8", 8, &data, (2, 2)).unwrap(),
            vec![3, 2, 1, 6, 5, 4, 9, 8, 7, 12, 11, 10]
        );
        assert_eq!(
            raw_rgb("rgb8", 8, &data, (2, 2)).unwrap(),
            vec![1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]
        );
        assert!(raw_rgb("rgb8", 8, &data[..13], (2, 2)).is_err());
        assert!(
            raw_rgb("yuv422", 8, &data, (2, 2))
                .unwrap_err()
                .contains("yuv422")
        );
    }

    #[test]
    fn metres_become_millimetres_and_non_depths_no_reading() {
        let m = [0.4213_f32, f32::NAN, -1.0, 0.0, 70.0, f32::INFINITY];
        let data: Vec<u8> = m.iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(
            raw_depth("32FC1", false, 24, &data, (6, 1)).unwrap(),
            vec![421, 0, 0, 0, 0, 0]
        );
        let e = raw_depth("8UC1", false, 6, &data, (6, 1)).unwrap_err();
        assert!(e.contains("\"8UC1\""), "{e}");
    }
}
