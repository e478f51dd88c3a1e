//! (e) Sensitivity of success labels and rewards to λ (the fall penalty's weight) and n (the
//! points that make a frame "held") when an old dataset is re-scored: per (λ, n), the
//! successes, the labels that change, and how well the rewards keep the reference setting's
//! order within each generation (what CMA-ES sees: it only uses ranks).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::campaign::Campaign;
use crate::error::NotebookError;
use crate::io::{Table, malformed};
use crate::markdown::{figure, num, table};
use crate::plot::{self, DrawResult, Figure, SANS, colour};
use crate::report::Section;
use crate::stats::{argmax, mean, spearman};

/// One trial re-scored with one setting (a row of the sensitivity table).
#[derive(Debug, Clone, PartialEq)]
pub struct Rescored {
    /// Campaign name.
    pub campaign: String,
    /// Generation.
    pub generation: u32,
    /// Trial id.
    pub trial_id: String,
    /// λ.
    pub lambda: f64,
    /// n, points.
    pub n_points: u32,
    /// Reward with this setting.
    pub reward: f64,
    /// Success label with this setting.
    pub success: bool,
    /// This is the setting the campaign was scored with.
    pub reference: bool,
}

/// Reads the sensitivity table (`softspin report` writes it).
pub fn load(path: &Path) -> Result<Vec<Rescored>, NotebookError> {
    let t = Table::read(path, "`softspin report` re-scores the campaigns into it")?;
    let campaign = t.strs("campaign")?;
    let generation = t.f64s("generation")?;
    let trial = t.strs("trial_id")?;
    let lambda = t.f64s("lambda")?;
    let n = t.f64s("n_points")?;
    let reward = t.f64s("reward")?;
    let success = t.bools("success")?;
    let reference = t.bools("reference")?;
    (0..t.height())
        .map(|i| {
            let bad = |c: &str| malformed(path, format!("row {i} has no {c}"));
            Ok(Rescored {
                campaign: campaign[i].clone().ok_or_else(|| bad("campaign"))?,
                generation: generation[i].ok_or_else(|| bad("generation"))? as u32,
                trial_id: trial[i].clone().ok_or_else(|| bad("trial_id"))?,
                lambda: lambda[i].ok_or_else(|| bad("lambda"))?,
                n_points: n[i].ok_or_else(|| bad("n_points"))? as u32,
                reward: reward[i].ok_or_else(|| bad("reward"))?,
                success: success[i].ok_or_else(|| bad("success"))?,
                reference: reference[i].ok_or_else(|| bad("reference"))?,
            })
        })
        .collect()
}

/// One setting's summary.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// λ.
    pub lambda: f64,
    /// n, points.
    pub n_points: u32,
    /// Trials.
    pub trials: usize,
    /// Labelled successes.
    pub successes: usize,
    /// Successes per campaign.
    pub successes_by_campaign: BTreeMap<String, usize>,
    /// Trials whose label differs from the reference setting's.
    pub label_changes: usize,
    /// Mean reward.
    pub mean_reward: f64,
    /// Mean over generations of Spearman's ρ between these rewards and the reference's
    /// (generations where it is defined).
    pub mean_rank_correlation: Option<f64>,
    /// Generations whose best candidate is the reference's best.
    pub best_kept: usize,
    /// Generations with at least two trials.
    pub generations: usize,
    /// This is the reference setting.
    pub reference: bool,
}

/// Summaries per (λ, n), ordered by λ then n.
pub fn cells(rows: &[Rescored]) -> Vec<Cell> {
    type Key = (String, u32); // (campaign, generation)
    let reference: BTreeMap<&str, &Rescored> = rows
        .iter()
        .filter(|r| r.reference)
        .map(|r| (r.trial_id.as_str(), r))
        .collect();
    let mut settings: Vec<(f64, u32)> = rows.iter().map(|r| (r.lambda, r.n_points)).collect();
    settings.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    settings.dedup();
    settings
        .into_iter()
        .map(|(lambda, n_points)| {
            let these: Vec<&Rescored> = rows
                .iter()
                .filter(|r| r.lambda == lambda && r.n_points == n_points)
                .collect();
            let mut by_gen: BTreeMap<Key, Vec<(f64, f64)>> = BTreeMap::new();
            let mut successes_by_campaign = BTreeMap::new();
            let mut label_changes = 0;
            for r in &these {
                *successes_by_campaign.entry(r.campaign.clone()).or_insert(0) +=
                    usize::from(r.success);
                if let Some(base) = reference.get(r.trial_id.as_str()) {
                    label_changes += usize::from(base.success != r.success);
                    by_gen
                        .entry((r.campaign.clone(), r.generation))
                        .or_default()
                        .push((r.reward, base.reward));
                }
            }
            let gens: Vec<&Vec<(f64, f64)>> = by_gen.values().filter(|v| v.len() >= 2).collect();
            let rhos: Vec<f64> = gens
                .iter()
                .filter_map(|v| {
                    let (a, b): (Vec<f64>, Vec<f64>) = v.iter().copied().unzip();
                    spearman(&a, &b)
                })
                .collect();
            let best_kept = gens
                .iter()
                .filter(|v| {
                    let (a, b): (Vec<f64>, Vec<f64>) = v.iter().copied().unzip();
                    argmax(&a) == argmax(&b)
                })
                .count();
            let rewards: Vec<f64> = these.iter().map(|r| r.reward).collect();
            Cell {
                lambda,
                n_points,
                trials: these.len(),
                successes: these.iter().filter(|r| r.success).count(),
                successes_by_campaign,
                label_changes,
                mean_reward: mean(&rewards).unwrap_or(f64::NAN),
                mean_rank_correlation: mean(&rhos),
                best_kept,
                generations: gens.len(),
                reference: these.iter().all(|r| r.reference) && !these.is_empty(),
            }
        })
        .collect()
}

struct Sensitivity<'a> {
    cells: &'a [Cell],
    campaigns: Vec<String>,
}

impl Figure for Sensitivity<'_> {
    fn size(&self) -> (u32, u32) {
        (1200, 540)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let (left, right) = root.split_horizontally(600);
        // The grid's n values, evenly spaced (they are roughly doubling).
        let mut ns: Vec<u32> = self.cells.iter().map(|c| c.n_points).collect();
        ns.sort_unstable();
        ns.dedup();
        let x_of = |n: u32| ns.iter().position(|&v| v == n).unwrap_or(0) as f64;
        let x_max = ns.len().max(1) as f64 - 0.6;
        let n_label = |x: &f64| {
            let i = x.round();
            match ns.get(i as usize) {
                Some(n) if (x - i).abs() < 1e-6 && i >= 0.0 => n.to_string(),
                _ => String::new(),
            }
        };
        let mut lambdas: Vec<f64> = self.cells.iter().map(|c| c.lambda).collect();
        lambdas.dedup();
        // Labels do not depend on λ: take the first λ's cells.
        let first_lambda = lambdas.first().copied().unwrap_or(0.0);
        let label_cells: Vec<&Cell> = self
            .cells
            .iter()
            .filter(|c| c.lambda == first_lambda)
            .collect();
        let trials = label_cells.iter().map(|c| c.trials).max().unwrap_or(0);
        let max_succ = label_cells
            .iter()
            .flat_map(|c| c.successes_by_campaign.values().copied())
            .max()
            .unwrap_or(0)
            .max(2) as f64;
        let top = plot::headroom(-0.5, max_succ + 0.5, self.campaigns.len(), 420);
        let mut chart = ChartBuilder::on(&left)
            .caption("Success labels against n", (SANS, 22))
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(65)
            .build_cartesian_2d(-0.4..x_max, -0.5..top)?;
        chart
            .configure_mesh()
            .max_light_lines(2)
            .x_desc("n: a frame is held above n points in the box (points)")
            .y_desc(format!("trials labelled a success (count, of {trials})"))
            .label_style((SANS, 14))
            .axis_desc_style((SANS, 16))
            .x_labels(ns.len() * 2 + 1)
            .x_label_formatter(&n_label)
            .y_label_formatter(&|v: &f64| {
                if (v - v.round()).abs() < 1e-6 {
                    format!("{:.0}", v.round() + 0.0)
                } else {
                    String::new()
                }
            })
            .disable_x_mesh()
            .draw()?;
        let n_camp = self.campaigns.len() as f64;
        for (ci, name) in self.campaigns.iter().enumerate() {
            let col = colour(ci);
            let dx = (ci as f64 - (n_camp - 1.0) / 2.0) * 0.04;
            let pts: Vec<(f64, f64)> = label_cells
                .iter()
                .map(|c| {
                    let k = c.successes_by_campaign.get(name).copied().unwrap_or(0);
                    (x_of(c.n_points) + dx, k as f64)
                })
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))?
                .label(name.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                });
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, col.filled())))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.5))
            .label_font((SANS, 14))
            .draw()?;

        let mut chart = ChartBuilder::on(&right)
            .caption("Reward order against the reference", (SANS, 22))
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(65)
            .build_cartesian_2d(-0.4..x_max, -1.05..1.05)?;
        chart
            .configure_mesh()
            .max_light_lines(2)
            .x_desc("n (points)")
            .y_desc("Spearman ρ with the reference, per generation (mean)")
            .y_label_formatter(&|v: &f64| format!("{:.1}", if v.abs() < 1e-9 { 0.0 } else { *v }))
            .label_style((SANS, 14))
            .axis_desc_style((SANS, 16))
            .x_labels(ns.len() * 2 + 1)
            .x_label_formatter(&n_label)
            .disable_x_mesh()
            .draw()?;
        let n_lambda = lambdas.len() as f64;
        for (li, &lambda) in lambdas.iter().enumerate() {
            let col = colour(li + 2);
            let dx = (li as f64 - (n_lambda - 1.0) / 2.0) * 0.04;
            let pts: Vec<(f64, f64)> = self
                .cells
                .iter()
                .filter(|c| c.lambda == lambda)
                .filter_map(|c| Some((x_of(c.n_points) + dx, c.mean_rank_correlation?)))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))?
                .label(format!("λ = {lambda}"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                });
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, col.filled())))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.5))
            .label_font((SANS, 14))
            .draw()?;
        Ok(())
    }
}

/// Where the sensitivity table is and the campaigns it re-scored.
#[derive(Debug, Clone, PartialEq)]
pub struct SensitivityInput {
    /// The table.
    pub table: PathBuf,
    /// How the per-frame state was obtained (for the report's text).
    pub source: String,
}

/// Draws the figure and returns the report's section.
pub fn run(
    input: &SensitivityInput,
    campaigns: &[Campaign],
    out: &Path,
) -> Result<Section, NotebookError> {
    let rows = load(&input.table)?;
    let cells = cells(&rows);
    let reference = cells.iter().find(|c| c.reference);
    let names: Vec<String> = campaigns.iter().map(|c| c.settings.name.clone()).collect();
    let plot = plot::save(
        &Sensitivity {
            cells: &cells,
            campaigns: names,
        },
        out,
        "sensitivity",
    )?;
    // Does the reference setting reproduce the campaigns' own scores?
    let recorded: BTreeMap<&str, (f64, bool)> = campaigns
        .iter()
        .flat_map(|c| c.generations.iter().flat_map(|g| &g.trials))
        .filter_map(|t| Some((t.trial_id.as_str(), (t.reward?, t.success?))))
        .collect();
    let ref_rows: Vec<&Rescored> = rows.iter().filter(|r| r.reference).collect();
    let reproduced = ref_rows
        .iter()
        .filter(|r| {
            recorded
                .get(r.trial_id.as_str())
                .is_some_and(|&(rw, s)| (rw - r.reward).abs() < 1e-9 && s == r.success)
        })
        .count();
    let mut body = format!(
        "Every scored trial of the campaigns re-scored over a grid of λ and n ({}). The \
         reference setting (λ = {}, n = {}) reproduces the campaigns' own scores.parquet for \
         {reproduced} of {} trials (reward within 1e-9 and the same label). λ only moves the \
         rewards, never the labels; n moves both.\n\n{}\n",
        input.source,
        reference.map_or("-".into(), |c| c.lambda.to_string()),
        reference.map_or("-".into(), |c| c.n_points.to_string()),
        ref_rows.len(),
        figure("sensitivity to lambda and n", &plot)
    );
    let table_rows: Vec<Vec<String>> = cells
        .iter()
        .map(|c| {
            vec![
                format!("{}{}", c.lambda, if c.reference { " (ref)" } else { "" }),
                c.n_points.to_string(),
                c.trials.to_string(),
                c.successes.to_string(),
                c.label_changes.to_string(),
                num(Some(c.mean_reward)),
                num(c.mean_rank_correlation),
                format!("{} / {}", c.best_kept, c.generations),
            ]
        })
        .collect();
    body.push_str(&table(
        &[
            "λ",
            "n (points)",
            "trials",
            "successes",
            "labels changed",
            "mean reward (turns)",
            "mean Spearman ρ",
            "generation's best kept",
        ],
        &table_rows,
    ));
    Ok(Section {
        title: "Sensitivity to λ and n".into(),
        body,
        plots: vec![plot],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(trial: &str, lambda: f64, n: u32, reward: f64, success: bool) -> Rescored {
        Rescored {
            campaign: "c".into(),
            generation: 0,
            trial_id: trial.into(),
            lambda,
            n_points: n,
            reward,
            success,
            reference: lambda == 1.0 && n == 500,
        }
    }

    #[test]
    fn cells_count_changes_against_the_reference() {
        let rows = vec![
            row("a", 1.0, 500, 0.9, true),
            row("b", 1.0, 500, 0.1, false),
            row("c", 1.0, 500, 0.5, false),
            row("a", 2.0, 1000, 0.2, false),
            row("b", 2.0, 1000, 0.4, false),
            row("c", 2.0, 1000, 0.3, false),
        ];
        let cells = cells(&rows);
        assert_eq!(cells.len(), 2);
        let r = &cells[0];
        assert!(r.reference);
        assert_eq!((r.successes, r.label_changes, r.best_kept), (1, 0, 1));
        assert_eq!(r.mean_rank_correlation, Some(1.0));
        let o = &cells[1];
        assert!(!o.reference);
        assert_eq!((o.successes, o.label_changes, o.best_kept), (0, 1, 0));
        // Ranks (3,1,2) against (1,3,2): rho = -1.
        assert!((o.mean_rank_correlation.unwrap_or(0.0) + 1.0).abs() < 1e-12);
    }
}
