//! The pen's red and green spherical markers on the first frame: OpenCV Hough circles on a
//! per-colour chroma image, each circle classified by the colour inside it. Their centres are
//! the prompts of the mask propagation and fix the axis's red-to-green orientation.

use opencv::core::{BORDER_DEFAULT, Mat, Size, Vec3f, Vector};
use opencv::imgproc;

use softspin_trial::Frame;

/// A detected marker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Marker {
    /// Centre, pixels (pixel centres at `u + 0.5`).
    pub center_px: [f64; 2],
    /// Radius, pixels.
    pub radius_px: f64,
}

/// Why the markers were not found.
#[derive(Debug, thiserror::Error)]
pub enum MarkerError {
    /// No circle of the colour in the first frame.
    #[error("no {colour} marker found in the first frame (is the object in view and lit?)")]
    NotFound {
        /// `red` or `green`.
        colour: &'static str,
    },
    /// Neither marker in the first frame.
    #[error(
        "no red or green marker found in the first frame (is the object in view and lit, and \
         are its markers on?)"
    )]
    NoneFound,
    /// Neither marker in any frame of the prompt window.
    #[error(
        "no red or green marker found in the first {window} frames (the prompt window, \
         `[markers] prompt_window_frames` of the scoring config; is the object in view and lit, \
         and are its markers on?)"
    )]
    NoneInWindow {
        /// The window, frames.
        window: u32,
    },
    /// OpenCV failed.
    #[error("OpenCV failed while looking for markers: {0}")]
    OpenCv(String),
}

/// How red (or green) each pixel is, 0..255: the channel's excess over the stronger of the
/// other two, so a yellow or orange object (red and green both high, as a screwdriver's
/// handle) is neither red nor green; the mean of the other two made it red.
fn chroma(rgb: &[u8], channel: usize) -> Vec<u8> {
    rgb.chunks_exact(3)
        .map(|p| {
            let c = i32::from(p[channel]);
            let others = (0..3)
                .filter(|&k| k != channel)
                .map(|k| i32::from(p[k]))
                .max()
                .unwrap_or(0);
            (2 * (c - others) - 40).clamp(0, 255) as u8
        })
        .collect()
}

fn detect(
    rgb: &[u8],
    width: u32,
    height: u32,
    channel: usize,
    colour: &'static str,
) -> Result<Marker, MarkerError> {
    let cv = |e: opencv::Error| MarkerError::OpenCv(e.to_string());
    let c = chroma(rgb, channel);
    let src = Mat::new_rows_cols_with_data(height as i32, width as i32, &c).map_err(cv)?;
    let mut blurred = Mat::default();
    imgproc::gaussian_blur(
        &src,
        &mut blurred,
        Size::new(5, 5),
        1.2,
        1.2,
        BORDER_DEFAULT,
    )
    .map_err(cv)?;
    let mut circles: Vector<Vec3f> = Vector::new();
    imgproc::hough_circles(
        &blurred,
        &mut circles,
        imgproc::HOUGH_GRADIENT,
        1.0,
        20.0,
        80.0,
        8.0,
        3,
        40,
    )
    .map_err(cv)?;
    // The circle with the most chroma inside wins.
    let w = width as i64;
    let h = height as i64;
    let mut best: Option<(f64, Marker)> = None;
    for circle in circles.iter() {
        let (cx, cy, r) = (
            f64::from(circle[0]),
            f64::from(circle[1]),
            f64::from(circle[2]),
        );
        let (mut sum, mut n) = (0.0, 0.0);
        let ri = r.ceil() as i64;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                let (x, y) = (cx as i64 + dx, cy as i64 + dy);
                if x < 0 || y < 0 || x >= w || y >= h || (dx * dx + dy * dy) as f64 > r * r {
                    continue;
                }
                sum += f64::from(c[(y * w + x) as usize]);
                n += 1.0;
            }
        }
        let mean = if n > 0.0 { sum / n } else { 0.0 };
        if mean > 60.0 && best.is_none_or(|(m, _)| mean > m) {
            // OpenCV's centres are in pixel-index coordinates; ours put pixel centres at +0.5.
            best = Some((
                mean,
                Marker {
                    center_px: [cx + 0.5, cy + 0.5],
                    radius_px: r,
                },
            ));
        }
    }
    best.map(|(_, m)| m).ok_or(MarkerError::NotFound { colour })
}

/// The red and green markers on the first frame, each if seen; an error only when OpenCV
/// fails.
pub fn detect_markers(
    frame: &Frame,
    width: u32,
    height: u32,
) -> Result<[Option<Marker>; 2], MarkerError> {
    let mut found = [None, None];
    for (channel, colour) in [(0, "red"), (1, "green")] {
        match detect(&frame.rgb, width, height, channel, colour) {
            Ok(m) => found[channel] = Some(m),
            Err(MarkerError::NotFound { .. }) => {}
            Err(e) => return Err(e),
        }
    }
    Ok(found)
}

/// The prompts for segmentation from detected markers: the centres of those seen. One marker
/// is enough (the other may be hidden, e.g. behind a screwdriver's handle); only when neither
/// is seen is it an error.
pub fn prompts_from(markers: &[Option<Marker>; 2]) -> Result<Vec<[f64; 2]>, MarkerError> {
    let prompts: Vec<[f64; 2]> = markers.iter().flatten().map(|m| m.center_px).collect();
    if prompts.is_empty() {
        return Err(MarkerError::NoneFound);
    }
    Ok(prompts)
}

/// [`detect_markers`] then [`prompts_from`].
pub fn find_prompts(frame: &Frame, width: u32, height: u32) -> Result<Vec<[f64; 2]>, MarkerError> {
    prompts_from(&detect_markers(frame, width, height)?)
}

/// A frame whose bright end (the 99th percentile of each pixel's strongest channel) is below
/// this is under-exposed: its colour is brought up before markers are looked for and the
/// segmenter sees it. A well-exposed frame (the simulated rig's sit at 190) is left alone.
pub const UNDER_EXPOSED_BELOW: usize = 150;

/// The bright end an under-exposed frame is brought up to: a well-exposed frame's.
pub const EXPOSED_LEVEL: f64 = 190.0;

/// The gain that brings an under-exposed frame's bright end up to [`EXPOSED_LEVEL`]: 1 for a
/// frame that is not under-exposed, at most 8 (a frame darker than that holds too few levels
/// to find a marker in).
pub fn exposure_gain(rgb: &[u8]) -> f64 {
    // Every fourth pixel: the percentile is the same to a level, at a quarter of the cost (it
    // runs on every frame scored).
    let mut histogram = [0usize; 256];
    for p in rgb.chunks_exact(3).step_by(4) {
        histogram[usize::from(p[0].max(p[1]).max(p[2]))] += 1;
    }
    let n: usize = histogram.iter().sum();
    let mut above = 0usize;
    let mut level = 255usize;
    for (v, count) in histogram.iter().enumerate().rev() {
        above += count;
        level = v;
        if above * 100 >= n {
            break;
        }
    }
    if level >= UNDER_EXPOSED_BELOW {
        return 1.0;
    }
    (EXPOSED_LEVEL / level.max(1) as f64).min(8.0)
}

/// Where a trial's scoring starts: the frame whose markers prompt the segmenter.
#[derive(Debug, Clone, PartialEq)]
pub struct PromptFrame {
    /// Its position in the trial's frames.
    pub position: usize,
    /// The markers found on it (its exposure normalised).
    pub markers: [Option<Marker>; 2],
    /// Their centres, the prompts.
    pub prompts: Vec<[f64; 2]>,
}

/// The first of `frames`' first `window` frames whose markers are found, each frame's
/// exposure normalised first ([`exposure_normalised`]); none found is
/// [`MarkerError::NoneInWindow`].
pub fn find_prompt_frame(
    frames: &[Frame],
    width: u32,
    height: u32,
    window: u32,
) -> Result<PromptFrame, MarkerError> {
    for (position, frame) in frames.iter().take(window as usize).enumerate() {
        let frame = exposure_normalised_view(frame);
        let markers = detect_markers(&frame, width, height)?;
        if let Ok(prompts) = prompts_from(&markers) {
            return Ok(PromptFrame {
                position,
                markers,
                prompts,
            });
        }
    }
    Err(MarkerError::NoneInWindow { window })
}

/// `frame` with its colour brought up by [`exposure_gain`] when it is under-exposed (a
/// camera's auto exposure still settling), for the detector, the segmenter and the markers'
/// colours alike; a well-exposed frame is returned as it is, bit for bit.
pub fn exposure_normalised(mut frame: Frame) -> Frame {
    let gain = exposure_gain(&frame.rgb);
    if gain > 1.0 {
        apply_gain(&mut frame.rgb, gain);
    }
    frame
}

/// [`exposure_normalised`] of a borrowed frame: borrowed back as it is when well exposed, a
/// brought-up copy only when under-exposed.
pub fn exposure_normalised_view(frame: &Frame) -> std::borrow::Cow<'_, Frame> {
    let gain = exposure_gain(&frame.rgb);
    if gain > 1.0 {
        let mut copy = frame.clone();
        apply_gain(&mut copy.rgb, gain);
        std::borrow::Cow::Owned(copy)
    } else {
        std::borrow::Cow::Borrowed(frame)
    }
}

fn apply_gain(rgb: &mut [u8], gain: f64) {
    for v in rgb {
        *v = (f64::from(*v) * gain).round().min(255.0) as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_marker_is_enough_to_prompt_and_none_is_an_error() {
        let m = Marker {
            center_px: [10.5, 20.5],
            radius_px: 8.0,
        };
        assert_eq!(prompts_from(&[None, Some(m)]).unwrap(), vec![[10.5, 20.5]]);
        assert_eq!(prompts_from(&[Some(m), Some(m)]).unwrap().len(), 2);
        assert!(matches!(
            prompts_from(&[None, None]),
            Err(MarkerError::NoneFound)
        ));
    }

    #[test]
    fn only_an_under_exposed_frame_is_brought_up_to_the_exposed_level() {
        // A frame whose brightest percent sits at 190: left alone, bit for bit.
        let mut rgb = vec![60u8; 3 * 1000];
        for p in rgb.chunks_exact_mut(3).take(20) {
            p.copy_from_slice(&[190, 30, 30]);
        }
        assert_eq!(exposure_gain(&rgb), 1.0);
        let frame = Frame {
            index: 0,
            time_ns: 0,
            rgb: rgb.clone(),
            depth_mm: vec![0; 1000],
        };
        assert_eq!(exposure_normalised(frame).rgb, rgb);
        // The same frame at a third of the light: brought back up.
        let dark: Vec<u8> = rgb
            .iter()
            .map(|v| (f64::from(*v) * 0.35).round() as u8)
            .collect();
        let gain = exposure_gain(&dark);
        assert!((gain - 190.0 / 67.0).abs() < 1e-9, "{gain}");
        let back = exposure_normalised(Frame {
            index: 0,
            time_ns: 0,
            rgb: dark,
            depth_mm: vec![0; 1000],
        });
        assert_eq!(&back.rgb[..3], &[190, 31, 31]);
        // Black stays black: at most 8x.
        assert_eq!(exposure_gain(&[0u8; 30]), 8.0);
    }

    #[test]
    fn yellow_is_neither_red_nor_green() {
        let px = [
            [230u8, 190, 40],
            [220, 20, 15],
            [15, 200, 30],
            [128, 128, 128],
        ];
        let rgb: Vec<u8> = px.iter().flatten().copied().collect();
        let (red, green) = (chroma(&rgb, 0), chroma(&rgb, 1));
        assert_eq!((red[0], green[0]), (40, 0), "yellow");
        assert_eq!(red[1], 255, "red");
        assert_eq!(green[2], 255, "green");
        assert_eq!((red[3], green[3]), (0, 0), "grey");
    }
}
