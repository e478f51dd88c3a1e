//! Figures to PNG and SVG with plotters. Text is drawn with the bundled DejaVu Sans (ab_glyph),
//! so no system font is needed; PNGs are encoded from an RGB buffer with the `png` crate.

use std::error::Error;
use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::NotebookError;
use crate::io::write_atomically;

/// The font every figure's text uses (registered as "sans-serif").
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// The family name figures ask for.
pub const SANS: &str = "sans-serif";

/// What drawing code returns.
pub type DrawResult = Result<(), Box<dyn Error + Send + Sync>>;

/// Colours of successive series (Tableau 10).
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// The colour of series `i`.
pub fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// A figure that can be drawn on any backend.
pub trait Figure {
    /// Width and height, pixels.
    fn size(&self) -> (u32, u32) {
        (900, 560)
    }
    /// Draws the figure on a white area.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static;
}

/// The files a figure was written to, relative to the report folder.
#[derive(Debug, Clone, PartialEq)]
pub struct Plot {
    /// PNG file name.
    pub png: String,
    /// SVG file name.
    pub svg: String,
}

fn register_font() -> Result<(), NotebookError> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| register_font_bytes(FONT));
    if ok { Ok(()) } else { Err(NotebookError::Font) }
}

fn register_font_bytes(bytes: &'static [u8]) -> bool {
    plotters::style::register_font(SANS, FontStyle::Normal, bytes).is_ok()
}

/// Draws `figure` into `out/STEM.png` and `out/STEM.svg`.
pub fn save(figure: &impl Figure, out: &Path, stem: &str) -> Result<Plot, NotebookError> {
    register_font()?;
    let png_path = out.join(format!("{stem}.png"));
    let svg_path = out.join(format!("{stem}.svg"));
    let (w, h) = figure.size();
    let plot_err = |path: &Path, e: &dyn std::fmt::Display| NotebookError::Plot {
        path: path.into(),
        message: e.to_string(),
    };

    let mut rgb = vec![255u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        let drawn: DrawResult = (|| {
            root.fill(&WHITE)?;
            figure.draw(&root)?;
            root.present()?;
            Ok(())
        })();
        drawn.map_err(|e| plot_err(&png_path, &e))?;
    }
    let png = encode_png(&rgb, w, h).map_err(|e| plot_err(&png_path, &e))?;

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        let drawn: DrawResult = (|| {
            root.fill(&WHITE)?;
            figure.draw(&root)?;
            root.present()?;
            Ok(())
        })();
        drawn.map_err(|e| plot_err(&svg_path, &e))?;
    }
    write_atomically(&png_path, &png)?;
    write_atomically(&svg_path, svg.as_bytes())?;
    Ok(Plot {
        png: format!("{stem}.png"),
        svg: format!("{stem}.svg"),
    })
}

/// An 8-bit RGB buffer as PNG bytes.
fn encode_png(rgb: &[u8], w: u32, h: u32) -> Result<Vec<u8>, png::EncodingError> {
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header()?;
        writer.write_image_data(rgb)?;
        writer.finish()?;
    }
    Ok(bytes)
}

/// `(lo, hi)` widened by `pad` of its span (or by 1 when it is a single value), for axes.
pub fn padded(lo: f64, hi: f64, pad: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    if span <= 1e-12 {
        (lo - 1.0, hi + 1.0)
    } else {
        (lo - pad * span, hi + pad * span)
    }
}

/// `hi` raised so that a legend of `entries` lines in the upper corner of a plot area
/// `plot_px` pixels high sits above data that spans `lo..hi`.
pub fn headroom(lo: f64, hi: f64, entries: usize, plot_px: u32) -> f64 {
    let f = ((entries as f64 * 22.0 + 20.0) / plot_px.max(1) as f64).min(0.6);
    lo + (hi - lo) / (1.0 - f)
}

/// The range of the values, `(lo, hi)`, or `None` when there are none.
pub fn extent(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Square;
    impl Figure for Square {
        fn size(&self) -> (u32, u32) {
            (200, 120)
        }
        fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
        where
            DB::ErrorType: 'static,
        {
            let mut chart = ChartBuilder::on(root)
                .caption("θz (turns)", (SANS, 16))
                .x_label_area_size(20)
                .y_label_area_size(30)
                .build_cartesian_2d(0f64..1f64, 0f64..1f64)?;
            chart.configure_mesh().label_style((SANS, 10)).draw()?;
            chart.draw_series(LineSeries::new([(0.0, 0.0), (1.0, 1.0)], BLACK))?;
            Ok(())
        }
    }

    #[test]
    fn a_figure_becomes_a_decodable_png_and_an_svg() {
        let dir = std::env::temp_dir().join(format!("softspin-nb-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let plot = save(&Square, &dir, "square").unwrap();
        let bytes = std::fs::read(dir.join(&plot.png)).unwrap();
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (200, 120));
        // Text and the line darken some pixels.
        assert!(buf.iter().any(|&b| b < 100));
        let svg = std::fs::read_to_string(dir.join(&plot.svg)).unwrap();
        assert!(svg.contains("<svg") && svg.contains("θz (turns)"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn padded_ranges_never_collapse() {
        assert_eq!(padded(2.0, 2.0, 0.1), (1.0, 3.0));
        assert_eq!(padded(0.0, 10.0, 0.1), (-1.0, 11.0));
        assert_eq!(extent([3.0, f64::NAN, -1.0]), Some((-1.0, 3.0)));
        // Two entries in 310 px take a fifth of the height: the data keeps the rest.
        assert!((headroom(0.0, 0.8, 2, 320) - 1.0).abs() < 1e-12);
    }
}
