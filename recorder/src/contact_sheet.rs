//! A contact sheet: a grid of a trial's colour frames above their depth frames, as one PNG, for
//! a person to look at.

use std::path::Path;

/// One frame to put on the sheet.
pub struct SheetFrame<'a> {
    /// `rgb8` pixels.
    pub rgb: &'a [u8],
    /// Depth, millimetres, 0 = invalid.
    pub depth_mm: &'a [u16],
}

/// Why a contact sheet could not be written.
#[derive(Debug, thiserror::Error)]
pub enum SheetError {
    /// Nothing to draw.
    #[error("no frames to put on the contact sheet")]
    Empty,
    /// A frame's buffers do not match the size.
    #[error("frame {index} has the wrong size for {width}x{height}")]
    Size {
        /// Frame index on the sheet.
        index: usize,
        /// Expected width.
        width: u32,
        /// Expected height.
        height: u32,
    },
    /// Writing the PNG failed.
    #[error("cannot write {path}: {source}")]
    Write {
        /// Output file.
        path: String,
        /// What failed: the PNG encoder or the file system.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
}

/// Writes `frames` (each `width x height`) as a sheet of `columns` thumbnails per row, each
/// downscaled by `scale`: colour rows first, then the matching depth rows (near = bright,
/// invalid = black, range `near_mm..far_mm`).
pub fn write_contact_sheet(
    path: &Path,
    frames: &[SheetFrame<'_>],
    width: u32,
    height: u32,
    columns: usize,
    scale: u32,
    (near_mm, far_mm): (u16, u16),
) -> Result<(), SheetError> {
    if frames.is_empty() || columns == 0 || scale == 0 {
        return Err(SheetError::Empty);
    }
    let (w, h) = (width as usize, height as usize);
    for (index, f) in frames.iter().enumerate() {
        if f.rgb.len() != w * h * 3 || f.depth_mm.len() != w * h {
            return Err(SheetError::Size {
                index,
                width,
                height,
            });
        }
    }
    let s = scale as usize;
    let (tw, th) = (w / s, h / s);
    let rows = frames.len().div_ceil(columns);
    let gap = 4;
    let sheet_w = columns * (tw + gap) + gap;
    let sheet_h = 2 * rows * (th + gap) + gap;
    let mut img = vec![255u8; sheet_w * sheet_h * 3];
    let span = f32::from(far_mm.saturating_sub(near_mm).max(1));
    for (i, f) in frames.iter().enumerate() {
        let (r, c) = (i / columns, i % columns);
        let x0 = gap + c * (tw + gap);
        let y_color = gap + r * (th + gap);
        let y_depth = gap + (rows + r) * (th + gap);
        for ty in 0..th {
            for tx in 0..tw {
                let src = (ty * s) * w + tx * s;
                let dst_c = ((y_color + ty) * sheet_w + x0 + tx) * 3;
                img[dst_c..dst_c + 3].copy_from_slice(&f.rgb[src * 3..src * 3 + 3]);
                let d = f.depth_mm[src];
                let v = if d == 0 {
                    0
                } else {
                    let t = (f32::from(d.saturating_sub(near_mm)) / span).clamp(0.0, 1.0);
                    (255.0 * (1.0 - t) * 0.9 + 25.0) as u8
                };
                let dst_d = ((y_depth + ty) * sheet_w + x0 + tx) * 3;
                // A warm colour ramp makes depth easier to read than grey.
                img[dst_d] = v;
                img[dst_d + 1] = (f32::from(v) * 0.75) as u8;
                img[dst_d + 2] = (f32::from(v) * 0.45) as u8;
            }
        }
    }
    let err = |source: Box<dyn std::error::Error + Send + Sync + 'static>| SheetError::Write {
        path: path.display().to_string(),
        source,
    };
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, sheet_w as u32, sheet_h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().map_err(|e| err(e.into()))?;
        writer.write_image_data(&img).map_err(|e| err(e.into()))?;
    }
    softspin_schemas::atomic_file::write_atomically(path, &bytes).map_err(|e| err(e.into()))
}
