//! (c) Success against grasp offset: every scored trial's reward against its grasp offset g
//! (millimetres, the `grasp_offset_mm` column), and the success rate in 10 mm bins with 95 %
//! Wilson intervals, per campaign.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::campaign::Campaign;
use crate::error::NotebookError;
use crate::markdown::{figure, num, table};
use crate::plot::{self, DrawResult, Figure, SANS, colour};
use crate::report::Section;
use crate::stats::wilson_interval;

/// Width of a grasp-offset bin, millimetres; bins are centred on multiples of it.
pub const BIN_MM: f64 = 10.0;

/// One bin's counts.
#[derive(Debug, Clone, PartialEq)]
pub struct Bin {
    /// Bin centre, millimetres.
    pub centre_mm: f64,
    /// Scored trials in it.
    pub trials: usize,
    /// Of which labelled a success.
    pub successes: usize,
}

/// Scored trials of a campaign as `(g mm, reward, success)`.
pub fn points(c: &Campaign) -> Vec<(f64, f64, bool)> {
    c.generations
        .iter()
        .flat_map(|g| &g.trials)
        .filter_map(|t| Some((t.grasp_offset_mm?, t.reward?, t.success?)))
        .collect()
}

/// Success counts per bin (only bins holding trials), by increasing g.
pub fn bins(points: &[(f64, f64, bool)]) -> Vec<Bin> {
    let mut out: Vec<Bin> = Vec::new();
    for &(g, _, success) in points {
        let centre_mm = (g / BIN_MM).round() * BIN_MM + 0.0; // + 0.0: no "-0"
        let bin = match out.iter_mut().find(|b| b.centre_mm == centre_mm) {
            Some(b) => b,
            None => {
                out.push(Bin {
                    centre_mm,
                    trials: 0,
                    successes: 0,
                });
                let last = out.len() - 1;
                &mut out[last]
            }
        };
        bin.trials += 1;
        bin.successes += usize::from(success);
    }
    out.sort_by(|a, b| a.centre_mm.total_cmp(&b.centre_mm));
    out
}

struct Grasp<'a> {
    campaigns: &'a [Campaign],
    points: &'a [Vec<(f64, f64, bool)>],
    bins: &'a [Vec<Bin>],
}

impl Figure for Grasp<'_> {
    fn size(&self) -> (u32, u32) {
        (900, 860)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let (top, bottom) = root.split_vertically(440);
        let gs = self
            .points
            .iter()
            .flatten()
            .map(|p| p.0)
            .chain([-10.0, 10.0]);
        let (g0, g1) = plot::extent(gs).unwrap_or((-10.0, 10.0));
        let (g0, g1) = (g0 - 5.0, g1 + 5.0);
        let (r0, r1) =
            plot::extent(self.points.iter().flatten().map(|p| p.1)).unwrap_or((0.0, 1.0));
        let (r0, r1) = plot::padded(r0, r1, 0.08);
        let r1 = plot::headroom(r0, r1, self.campaigns.len(), 330);
        let mut chart = ChartBuilder::on(&top)
            .caption("Reward and success against grasp offset", (SANS, 24))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(75)
            .build_cartesian_2d(g0..g1, r0..r1)?;
        chart
            .configure_mesh()
            .max_light_lines(2)
            .x_desc("grasp offset g (mm, + towards the green marker)")
            .y_desc("reward (turns)")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .label_style((SANS, 15))
            .axis_desc_style((SANS, 18))
            .draw()?;
        for (ci, (c, pts)) in self.campaigns.iter().zip(self.points).enumerate() {
            let col = colour(ci);
            chart
                .draw_series(pts.iter().map(|&(g, r, s)| {
                    let style = if s { col.filled() } else { col.stroke_width(1) };
                    Circle::new((g, r), 4, style)
                }))?
                .label(format!(
                    "{} ({}), filled: success",
                    c.settings.name, c.settings.object
                ))
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, col.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.5))
            .label_font((SANS, 15))
            .draw()?;

        let mut chart = ChartBuilder::on(&bottom)
            .caption(
                format!("Success rate per {BIN_MM} mm bin, 95% Wilson interval"),
                (SANS, 20),
            )
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(75)
            .build_cartesian_2d(g0..g1, -0.02..1.02)?;
        chart
            .configure_mesh()
            .max_light_lines(2)
            .x_desc("grasp offset g, bin centre (mm)")
            .y_desc("success rate (fraction)")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .label_style((SANS, 15))
            .axis_desc_style((SANS, 18))
            .draw()?;
        let n = self.campaigns.len() as f64;
        for (ci, bins) in self.bins.iter().enumerate() {
            let col = colour(ci);
            let dx = (ci as f64 - (n - 1.0) / 2.0) * 1.2;
            chart.draw_series(bins.iter().map(|b| {
                let (lo, hi) = wilson_interval(b.successes, b.trials);
                let p = b.successes as f64 / b.trials.max(1) as f64;
                ErrorBar::new_vertical(b.centre_mm + dx, lo, p, hi, col.stroke_width(2), 10)
            }))?;
            chart.draw_series(bins.iter().map(|b| {
                let p = b.successes as f64 / b.trials.max(1) as f64;
                Circle::new((b.centre_mm + dx, p), 5, col.filled())
            }))?;
            // Successes / trials beside each point.
            chart.draw_series(bins.iter().map(|b| {
                let p = b.successes as f64 / b.trials.max(1) as f64;
                let label = format!("{}/{}", b.successes, b.trials);
                EmptyElement::at((b.centre_mm + dx, p))
                    + Text::new(label, (8, -6), (SANS, 13).into_font().color(&col))
            }))?;
        }
        Ok(())
    }
}

/// Draws the figure and returns the report's section.
pub fn run(campaigns: &[Campaign], out: &Path) -> Result<Section, NotebookError> {
    let points: Vec<_> = campaigns.iter().map(points).collect();
    let bins: Vec<_> = points.iter().map(|p| bins(p)).collect();
    let plot = plot::save(
        &Grasp {
            campaigns,
            points: &points,
            bins: &bins,
        },
        out,
        "grasp_offset",
    )?;
    let mut rows = Vec::new();
    for (c, bs) in campaigns.iter().zip(&bins) {
        for b in bs {
            let (lo, hi) = wilson_interval(b.successes, b.trials);
            rows.push(vec![
                c.settings.name.clone(),
                format!("{:.0}", b.centre_mm),
                b.trials.to_string(),
                b.successes.to_string(),
                num(Some(b.successes as f64 / b.trials.max(1) as f64)),
                format!("{lo:.2}..{hi:.2}"),
            ]);
        }
    }
    let mut body = format!(
        "Every scored trial's reward against its grasp offset g (filled: labelled a success), \
         and the success rate per {BIN_MM} mm bin (bins centred on multiples of {BIN_MM} mm). \
         Campaigns in the `sd` space keep g = 0.\n\n{}\n",
        figure("success against grasp offset", &plot)
    );
    body.push_str(&table(
        &[
            "campaign",
            "g bin centre (mm)",
            "trials",
            "successes",
            "rate",
            "95% Wilson",
        ],
        &rows,
    ));
    Ok(Section {
        title: "Success against grasp offset".into(),
        body,
        plots: vec![plot],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_are_centred_on_multiples_of_ten_millimetres() {
        let b = bins(&[
            (0.0, 0.1, true),
            (-2.0, 0.0, false),
            (14.9, 1.0, true),
            (-0.0, 0.0, false),
        ]);
        assert_eq!(b.len(), 2);
        assert_eq!((b[0].centre_mm, b[0].trials, b[0].successes), (0.0, 3, 1));
        assert_eq!((b[1].centre_mm, b[1].trials, b[1].successes), (10.0, 1, 1));
        assert_eq!(format!("{:.0}", b[0].centre_mm), "0");
    }
}
