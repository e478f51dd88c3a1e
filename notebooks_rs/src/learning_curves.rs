//! (a) Learning curves: the reward of every candidate and the best reward so far, per
//! generation, one line per campaign (several objects in one plot).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::campaign::Campaign;
use crate::error::NotebookError;
use crate::markdown::{figure, num, table};
use crate::plot::{self, DrawResult, Figure, SANS, colour};
use crate::report::Section;
use crate::stats::mean;

/// One generation's numbers.
#[derive(Debug, Clone, PartialEq)]
pub struct GenerationStats {
    /// Generation index.
    pub generation: u32,
    /// Trials in its scores table.
    pub trials: usize,
    /// Trials that failed to score.
    pub failed: usize,
    /// Trials labelled successful.
    pub successes: usize,
    /// Best reward of the generation.
    pub best: Option<f64>,
    /// Mean reward of the scored trials.
    pub mean: Option<f64>,
    /// Best reward up to and including this generation.
    pub best_so_far: Option<f64>,
}

/// Per generation of a campaign: counts, best, mean and best so far.
pub fn generation_stats(c: &Campaign) -> Vec<GenerationStats> {
    let mut so_far: Option<f64> = None;
    c.generations
        .iter()
        .map(|g| {
            let rewards: Vec<f64> = g.trials.iter().filter_map(|t| t.reward).collect();
            let best = rewards.iter().copied().reduce(f64::max);
            so_far = match (so_far, best) {
                (Some(a), Some(b)) => Some(a.max(b)),
                (a, b) => a.or(b),
            };
            GenerationStats {
                generation: g.index,
                trials: g.trials.len(),
                failed: g.trials.iter().filter(|t| t.error.is_some()).count(),
                successes: g.trials.iter().filter(|t| t.success == Some(true)).count(),
                best,
                mean: mean(&rewards),
                best_so_far: so_far,
            }
        })
        .collect()
}

struct Curves<'a> {
    campaigns: &'a [Campaign],
    stats: &'a [Vec<GenerationStats>],
}

impl Figure for Curves<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let last = self
            .campaigns
            .iter()
            .flat_map(|c| c.generations.iter().map(|g| g.index))
            .max()
            .unwrap_or(0) as f64;
        let rewards = self
            .campaigns
            .iter()
            .flat_map(|c| c.generations.iter().flat_map(|g| &g.trials))
            .filter_map(|t| t.reward);
        let (lo, hi) = plot::extent(rewards).unwrap_or((0.0, 1.0));
        let (lo, hi) = plot::padded(lo, hi, 0.08);
        let hi = plot::headroom(lo, hi, self.campaigns.len() + 2, 440);
        let mut chart = ChartBuilder::on(root)
            .caption("Learning curves", (SANS, 24))
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(75)
            .build_cartesian_2d(-0.5..last + 0.5, lo..hi)?;
        chart
            .configure_mesh()
            .max_light_lines(2)
            .x_desc("generation")
            .y_desc("reward r_rot − λ·p_fall (turns)")
            .label_style((SANS, 15))
            .axis_desc_style((SANS, 18))
            .x_labels((last as usize + 2).min(20))
            .x_label_formatter(&|x| {
                if (x - x.round()).abs() < 1e-9 {
                    format!("{}", x.round())
                } else {
                    String::new()
                }
            })
            .disable_x_mesh()
            .draw()?;
        let n_campaigns = self.campaigns.len() as f64;
        for (ci, (c, stats)) in self.campaigns.iter().zip(self.stats).enumerate() {
            let col = colour(ci);
            let offset = (ci as f64 - (n_campaigns - 1.0) / 2.0) * 0.05;
            for g in &c.generations {
                let n = g.trials.len().max(1) as f64;
                for (k, t) in g.trials.iter().enumerate() {
                    let Some(r) = t.reward else { continue };
                    let x = g.index as f64 + offset + 0.3 * ((k as f64 + 0.5) / n - 0.5);
                    let style = if t.success == Some(true) {
                        col.filled()
                    } else {
                        col.stroke_width(1)
                    };
                    chart.draw_series(std::iter::once(Circle::new((x, r), 4, style)))?;
                }
            }
            let line: Vec<(f64, f64)> = stats
                .iter()
                .filter_map(|s| s.best_so_far.map(|b| (s.generation as f64 + offset, b)))
                .collect();
            chart
                .draw_series(LineSeries::new(line.clone(), col.stroke_width(2)))?
                .label(format!(
                    "{} ({}): best so far",
                    c.settings.name, c.settings.object
                ))
                .legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + PathElement::new(vec![(0, 0), (20, 0)], col.stroke_width(2))
                        + Rectangle::new([(7, -3), (13, 3)], col.filled())
                });
            // Squares on the line, so they are not read as candidates.
            chart.draw_series(line.iter().map(|&p| {
                EmptyElement::at(p) + Rectangle::new([(-3, -3), (3, 3)], col.filled())
            }))?;
        }
        // Legend entries for the markers.
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
            .label("candidate labelled a success")
            .legend(|(x, y)| Circle::new((x + 10, y), 4, BLACK.filled()));
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
            .label("candidate, no success")
            .legend(|(x, y)| Circle::new((x + 10, y), 4, BLACK.stroke_width(1)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.5))
            .label_font((SANS, 15))
            .draw()?;
        Ok(())
    }
}

/// Draws the learning curves and returns the report's section.
pub fn run(campaigns: &[Campaign], out: &Path) -> Result<Section, NotebookError> {
    let stats: Vec<Vec<GenerationStats>> = campaigns.iter().map(generation_stats).collect();
    let plot = plot::save(
        &Curves {
            campaigns,
            stats: &stats,
        },
        out,
        "learning_curves",
    )?;
    let mut rows = Vec::new();
    for (c, st) in campaigns.iter().zip(&stats) {
        for s in st {
            rows.push(vec![
                c.settings.name.clone(),
                c.settings.object.clone(),
                s.generation.to_string(),
                s.trials.to_string(),
                s.failed.to_string(),
                s.successes.to_string(),
                num(s.best),
                num(s.mean),
                num(s.best_so_far),
            ]);
        }
    }
    let mut body = format!(
        "Every candidate's reward (circles, filled when labelled a success) and the best reward \
         so far (line), per generation.\n\n{}\n",
        figure("learning curves", &plot)
    );
    body.push_str(&table(
        &[
            "campaign",
            "object",
            "generation",
            "trials",
            "failed",
            "successes",
            "best reward",
            "mean reward",
            "best so far",
        ],
        &rows,
    ));
    body.push('\n');
    for c in campaigns {
        match &c.best {
            Some(b) => body.push_str(&format!(
                "- {}: best.json holds reward {} from generation {}, candidate {}: s = {:?} deg, \
                 d = {} s, g = {} mm.\n",
                c.settings.name,
                num(Some(b.reward)),
                b.generation,
                b.candidate,
                b.action.servo_deltas_deg,
                b.action.catch_delay_secs,
                b.action.grasp_offset_mm
            )),
            None => body.push_str(&format!(
                "- {}: no best.json yet (no generation told to the optimiser).\n",
                c.settings.name
            )),
        }
    }
    Ok(Section {
        title: "Learning curves".into(),
        body,
        plots: vec![plot],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::{Generation, Settings, TrialScore};

    fn trial(reward: Option<f64>, success: bool) -> TrialScore {
        TrialScore {
            trial_id: "t".into(),
            candidate: "c".into(),
            grasp_offset_mm: Some(0.0),
            r_rot_turns: reward,
            p_fall: Some(0.0),
            reward,
            success: reward.map(|_| success),
            error: reward.is_none().then(|| "failed".to_string()),
        }
    }

    #[test]
    fn best_so_far_never_decreases_and_failures_are_counted() {
        let generation = |index, trials| Generation {
            index,
            scores_path: "s".into(),
            trials,
        };
        let c = Campaign {
            dir: "c".into(),
            settings: Settings {
                name: "c".into(),
                object: "pen1".into(),
                space: "sd".into(),
                popsize: 3,
            },
            best: None,
            generations: vec![
                generation(
                    0,
                    vec![
                        trial(Some(0.5), false),
                        trial(Some(1.0), true),
                        trial(None, false),
                    ],
                ),
                generation(1, vec![trial(Some(0.2), false), trial(Some(0.4), false)]),
            ],
        };
        let s = generation_stats(&c);
        assert_eq!((s[0].trials, s[0].failed, s[0].successes), (3, 1, 1));
        assert_eq!(s[0].best, Some(1.0));
        assert_eq!(s[0].mean, Some(0.75));
        assert_eq!(s[1].best, Some(0.4));
        assert_eq!(s[1].best_so_far, Some(1.0));
    }
}
