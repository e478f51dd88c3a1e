//! (d) The paper's Table I reproduced: successes of each action parameterisation and object
//! as a horizontal bar chart with 95 % Wilson intervals beside the paper's counts, and the
//! Markdown table. Reads the `table1.json` that `softspin table1` writes beside `table1.md`.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::NotebookError;
use crate::io::{malformed, read_json};
use crate::markdown::{figure, table};
use crate::plot::{self, DrawResult, Figure, SANS, colour};
use crate::report::Section;
use crate::stats::wilson_interval;

/// One row of Table I.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Table1Row {
    /// Action parameterisation (e.g. "Full optimization (proposed)").
    pub parameterisation: String,
    /// Parameters searched (e.g. "(s,d,g)").
    pub parameters: String,
    /// Object.
    pub object: String,
    /// Evaluation trials.
    pub trials: usize,
    /// Successes by softspin's label.
    pub label_successes: usize,
    /// Successes by the simulator's ground truth.
    pub truth_successes: usize,
    /// Trials that failed to score.
    pub failed: usize,
    /// The paper's successes (out of `paper_trials`), where it reports one.
    pub paper_successes: Option<usize>,
    /// The paper's trials per row.
    pub paper_trials: usize,
}

/// The first labelled success of one object's full optimisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FirstSuccess {
    /// Object.
    pub object: String,
    /// Trial number, 1-based in sampling order, when there was one.
    pub trial: Option<usize>,
}

/// `table1.json`: what `softspin table1` regenerated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Table1Result {
    /// Generations per campaign.
    pub generations: u64,
    /// Population per generation.
    pub popsize: usize,
    /// The rows, in the paper's order.
    pub rows: Vec<Table1Row>,
    /// Per object of the full optimisation.
    pub first_successes: Vec<FirstSuccess>,
}

/// The file name `softspin table1` writes the result to.
pub const FILE_NAME: &str = "table1.json";

/// Reads `table1.json` and checks its counts.
pub fn load(path: &Path) -> Result<Table1Result, NotebookError> {
    let t: Table1Result = read_json(
        path,
        "`softspin table1 --out DIR` writes DIR/table1.json (run it again on an older DIR: it \
         reuses every trial and only writes the table)",
    )?;
    for r in &t.rows {
        if r.label_successes > r.trials || r.truth_successes > r.trials || r.failed > r.trials {
            return Err(malformed(
                path,
                format!(
                    "row {} / {}: more successes or failures than its {} trials",
                    r.parameterisation, r.object, r.trials
                ),
            ));
        }
    }
    Ok(t)
}

fn short(p: &str) -> &str {
    match p {
        "Initialization" => "initial",
        "No grasp optimization" => "(s,d)",
        "Optimal action from Pen 1" => "pen 1's optimum",
        "Full optimization (proposed)" => "full (s,d,g)",
        other => other,
    }
}

/// Empty rows above the table's rows, where the legend goes.
const LEGEND_ROWS: i32 = 4;

struct Bars<'a>(&'a Table1Result);

impl Figure for Bars<'_> {
    fn size(&self) -> (u32, u32) {
        (
            900,
            140 + 36 * (self.0.rows.len() as u32 + LEGEND_ROWS as u32),
        )
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let rows = &self.0.rows;
        let n = rows.len() as i32;
        // Row i is drawn at segment n-1-i, so the table reads top to bottom.
        let labels: Vec<String> = rows
            .iter()
            .rev()
            .map(|r| format!("{} · {}", short(&r.parameterisation), r.object))
            .collect();
        let mut chart = ChartBuilder::on(root)
            .caption("Table I on the simulated rig", (SANS, 24))
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(250)
            // Segments 0..=n-1 hold the rows, the ones above the legend.
            .build_cartesian_2d(0.0..1.0, (0..n - 1 + LEGEND_ROWS).into_segmented())?;
        chart
            .configure_mesh()
            .max_light_lines(2)
            .x_desc("success rate (fraction of evaluation trials)")
            .label_style((SANS, 15))
            .axis_desc_style((SANS, 18))
            .y_labels(rows.len() + LEGEND_ROWS as usize)
            .y_label_formatter(&|v| match v {
                SegmentValue::CenterOf(i) => labels.get(*i as usize).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .disable_y_mesh()
            .draw()?;
        let ours = colour(0);
        let paper = colour(1);
        let truth = BLACK;
        chart
            .draw_series(rows.iter().enumerate().map(|(i, r)| {
                let y = n - 1 - i as i32;
                let p = r.label_successes as f64 / r.trials.max(1) as f64;
                let mut bar = Rectangle::new(
                    [
                        (0.0, SegmentValue::Exact(y)),
                        (p, SegmentValue::Exact(y + 1)),
                    ],
                    ours.mix(0.7).filled(),
                );
                bar.set_margin(6, 6, 0, 0);
                bar
            }))?
            .label("ours, softspin's label")
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 6), (x + 20, y + 6)], ours.mix(0.7).filled())
            });
        chart
            .draw_series(rows.iter().enumerate().map(|(i, r)| {
                let y = SegmentValue::CenterOf(n - 1 - i as i32);
                let (lo, hi) = wilson_interval(r.label_successes, r.trials);
                let p = r.label_successes as f64 / r.trials.max(1) as f64;
                ErrorBar::new_horizontal(y, lo, p, hi, BLACK.stroke_width(2), 10)
            }))?
            .label("95% Wilson interval")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        chart
            .draw_series(rows.iter().enumerate().map(|(i, r)| {
                let y = SegmentValue::CenterOf(n - 1 - i as i32);
                let p = r.truth_successes as f64 / r.trials.max(1) as f64;
                Cross::new((p, y), 5, truth.stroke_width(2))
            }))?
            .label("ours, ground truth")
            .legend(move |(x, y)| Cross::new((x + 10, y), 5, truth.stroke_width(2)));
        chart
            .draw_series(rows.iter().enumerate().filter_map(|(i, r)| {
                let y = SegmentValue::CenterOf(n - 1 - i as i32);
                let p = r.paper_successes? as f64 / r.paper_trials.max(1) as f64;
                Some(TriangleMarker::new((p, y), 7, paper.filled()))
            }))?
            .label("paper (real hand)")
            .legend(move |(x, y)| TriangleMarker::new((x + 10, y), 7, paper.filled()));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.5))
            .label_font((SANS, 15))
            .draw()?;
        Ok(())
    }
}

/// Draws the chart and returns the report's section; `None` when no result was given.
pub fn run(path: Option<&Path>, out: &Path) -> Result<Section, NotebookError> {
    let title = "Table I".to_string();
    let Some(path) = path else {
        return Ok(Section {
            title,
            body: "No Table I result given: `softspin table1 --out DIR` regenerates it, and \
                   `softspin report ... --table1 DIR` draws it here.\n"
                .into(),
            plots: Vec::new(),
        });
    };
    let t = load(path)?;
    let plot = plot::save(&Bars(&t), out, "table1")?;
    let rows: Vec<Vec<String>> = t
        .rows
        .iter()
        .map(|r| {
            let (lo, hi) = wilson_interval(r.label_successes, r.trials);
            let (tlo, thi) = wilson_interval(r.truth_successes, r.trials);
            vec![
                r.parameterisation.clone(),
                r.parameters.clone(),
                r.object.clone(),
                format!("{} / {}", r.label_successes, r.trials),
                format!("{lo:.2}..{hi:.2}"),
                format!("{} / {}", r.truth_successes, r.trials),
                format!("{tlo:.2}..{thi:.2}"),
                r.paper_successes
                    .map_or("-".into(), |p| format!("{p} / {}", r.paper_trials)),
            ]
        })
        .collect();
    let mut body = format!(
        "From {}: CMA-ES, population {}, {} generations per campaign; each action evaluated \
         on fresh trials. \"label\" is softspin's success label from the camera, \"truth\" \
         the simulator's.\n\n{}\n",
        path.display(),
        t.popsize,
        t.generations,
        figure("Table I", &plot)
    );
    body.push_str(&table(
        &[
            "action parameterisation",
            "parameters",
            "object",
            "ours (label)",
            "95% Wilson",
            "ours (truth)",
            "95% Wilson (truth)",
            "paper",
        ],
        &rows,
    ));
    body.push_str(
        "\nFirst labelled success in the full optimisation (trials and generations counted from 1, as the paper does):\n\n",
    );
    let firsts: Vec<Vec<String>> = t
        .first_successes
        .iter()
        .map(|f| {
            vec![
                f.object.clone(),
                f.trial.map_or("none".into(), |k| {
                    format!(
                        "trial {k} (generation {})",
                        softspin_schemas::plan::paper_generation(k, t.popsize)
                    )
                }),
            ]
        })
        .collect();
    body.push_str(&table(&["object", "first success"], &firsts));
    Ok(Section {
        title,
        body,
        plots: vec![plot],
    })
}
