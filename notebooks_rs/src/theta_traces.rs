//! (b) theta_z traces: the object's rotation about the camera z axis (unwrapped, turns) over
//! the trial (seconds) for one trial of the hand-crafted initial action and one of the
//! campaign's best action, with the frames where the object was not held marked.

use softspin_schemas::scores;
use std::f64::consts::TAU;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::NotebookError;
use crate::io::{Table, malformed};
use crate::markdown::{figure, num, table};
use crate::plot::{self, DrawResult, Figure, SANS, colour};
use crate::report::Section;

/// The tables of one campaign's traces (what `softspin report` records and scores).
#[derive(Debug, Clone, PartialEq)]
pub struct TracesInput {
    /// Campaign name.
    pub campaign: String,
    /// Object.
    pub object: String,
    /// Per-trial table of the traced trials (candidates `initial` and `best`).
    pub scores: PathBuf,
    /// Their per-frame table.
    pub frames: PathBuf,
}

/// One traced trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// Candidate id (`initial` or `best`).
    pub label: String,
    /// Trial id.
    pub trial_id: String,
    /// Action: servo deltas (deg), catch delay (s), grasp offset (mm).
    pub action: ([Option<f64>; 6], Option<f64>, Option<f64>),
    /// Counted rotation, turns.
    pub r_rot_turns: Option<f64>,
    /// Fraction of frames not held.
    pub p_fall: Option<f64>,
    /// Reward.
    pub reward: Option<f64>,
    /// Success label.
    pub success: Option<bool>,
    /// Per frame: time (s), held, theta_z unwrapped (turns) when estimated.
    pub frames: Vec<(f64, bool, Option<f64>)>,
}

/// Reads the two tables into traces, in the scores table's order.
pub fn load(input: &TracesInput) -> Result<Vec<Trace>, NotebookError> {
    let hint = "`softspin report` records and scores these trials";
    let s = Table::read(&input.scores, hint)?;
    let f = Table::read(&input.frames, hint)?;
    let ids = s.strs(scores::TRIAL_ID)?;
    let cands = s.strs(scores::CANDIDATE)?;
    let servo: Vec<Vec<Option<f64>>> = (0..6)
        .map(|k| s.f64s(&scores::servo_delta_deg(k)))
        .collect::<Result<_, _>>()?;
    let (d, g) = (
        s.f64s(scores::CATCH_DELAY_SECS)?,
        s.f64s(scores::GRASP_OFFSET_MM)?,
    );
    let (r_rot, p_fall) = (s.f64s(scores::R_ROT_TURNS)?, s.f64s(scores::P_FALL)?);
    let (reward, success) = (s.f64s(scores::REWARD)?, s.bools(scores::SUCCESS)?);
    let f_ids = f.strs(scores::TRIAL_ID)?;
    let time = f.f64s(scores::TIME_SECS)?;
    let held = f.bools(scores::HELD)?;
    let theta = f.f64s(scores::THETA_Z_UNWRAPPED_RAD)?;
    let mut out = Vec::new();
    for i in 0..s.height() {
        let trial_id = ids[i]
            .clone()
            .ok_or_else(|| malformed(&input.scores, format!("row {i} has no trial_id")))?;
        let mut frames = Vec::new();
        for j in 0..f.height() {
            if f_ids[j].as_deref() == Some(trial_id.as_str()) {
                let t = time[j]
                    .ok_or_else(|| malformed(&input.frames, format!("row {j} has no time_secs")))?;
                frames.push((t, held[j].unwrap_or(false), theta[j].map(|r| r / TAU)));
            }
        }
        out.push(Trace {
            label: cands[i].clone().unwrap_or_default(),
            trial_id,
            action: (std::array::from_fn(|k| servo[k][i]), d[i], g[i]),
            r_rot_turns: r_rot[i],
            p_fall: p_fall[i],
            reward: reward[i],
            success: success[i],
            frames,
        });
    }
    Ok(out)
}

/// The last estimated theta_z of a trace, turns.
pub fn final_turns(t: &Trace) -> Option<f64> {
    t.frames.iter().rev().find_map(|f| f.2)
}

struct Traces<'a> {
    input: &'a TracesInput,
    traces: &'a [Trace],
}

impl Figure for Traces<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let times = self
            .traces
            .iter()
            .flat_map(|t| t.frames.iter().map(|f| f.0));
        let (t0, t1) = plot::extent(times).unwrap_or((0.0, 1.0));
        let turns = self
            .traces
            .iter()
            .flat_map(|t| t.frames.iter().filter_map(|f| f.2))
            .chain([0.0, 1.0]);
        let (lo, hi) = plot::extent(turns).unwrap_or((0.0, 1.0));
        let (lo, hi) = plot::padded(lo, hi, 0.08);
        let hi = plot::headroom(lo, hi, self.traces.len() + 2, 440);
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "θz of the initial and the best action: {} ({})",
                    self.input.campaign, self.input.object
                ),
                (SANS, 22),
            )
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(75)
            .build_cartesian_2d(t0..t1.max(t0 + 1e-3), lo..hi)?;
        chart
            .configure_mesh()
            .max_light_lines(2)
            .x_desc("time since the trial started (s)")
            .y_desc("θz unwrapped (turns; 1 turn = 360°)")
            .label_style((SANS, 15))
            .axis_desc_style((SANS, 18))
            .draw()?;
        let grey = RGBColor(110, 110, 110);
        chart
            .draw_series(DashedLineSeries::new(
                [(t0, 0.9), (t1, 0.9)],
                8,
                6,
                grey.stroke_width(1),
            ))?
            .label("0.9 turn (the success label needs r_rot ≥ 0.9)")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(1))
            });
        for (i, t) in self.traces.iter().enumerate() {
            let col = if t.label == "initial" {
                colour(0)
            } else {
                colour(3)
            };
            // Lines break where no angle was estimated.
            let mut segments: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
            for &(time, _, th) in &t.frames {
                match th {
                    Some(v) => {
                        if let Some(s) = segments.last_mut() {
                            s.push((time, v));
                        }
                    }
                    None => segments.push(Vec::new()),
                }
            }
            for (k, seg) in segments.into_iter().filter(|s| !s.is_empty()).enumerate() {
                let drawn = chart.draw_series(LineSeries::new(seg, col.stroke_width(2)))?;
                if k == 0 {
                    drawn
                        .label(format!(
                            "{} action: r_rot {} turns, reward {}{}",
                            t.label,
                            num(t.r_rot_turns),
                            num(t.reward),
                            if t.success == Some(true) {
                                ", success"
                            } else {
                                ""
                            }
                        ))
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                        });
                }
            }
            let dropped = chart.draw_series(
                t.frames
                    .iter()
                    .filter(|f| !f.1)
                    .filter_map(|f| f.2.map(|v| Circle::new((f.0, v), 3, col.stroke_width(1)))),
            )?;
            if i == 0 {
                dropped
                    .label("frame where the object is not held")
                    .legend(|(x, y)| Circle::new((x + 10, y), 3, BLACK.stroke_width(1)));
            }
        }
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

/// Draws one figure per campaign and returns the report's section.
pub fn run(inputs: &[TracesInput], out: &Path) -> Result<Section, NotebookError> {
    let mut body = String::from(
        "One fresh trial of the hand-crafted initial action and one of the campaign's best \
         action (`chosen.json` when the campaign was confirmed, else `best.json`) on the simulated rig, scored like the campaign's trials. θz is \
         the object's axis angle about the camera z axis, unwrapped from the first frame.\n\n",
    );
    let mut plots = Vec::new();
    let mut rows = Vec::new();
    for input in inputs {
        let traces = load(input)?;
        let plot = plot::save(
            &Traces {
                input,
                traces: &traces,
            },
            out,
            &format!("theta_z_{}", input.campaign),
        )?;
        body.push_str(&figure(
            &format!("theta_z traces of {}", input.campaign),
            &plot,
        ));
        body.push('\n');
        plots.push(plot);
        for t in &traces {
            let (s, d, g) = &t.action;
            let s: Vec<String> = s
                .iter()
                .map(|v| v.map_or("-".into(), |v| format!("{v:.1}")))
                .collect();
            let fin = final_turns(t);
            rows.push(vec![
                input.campaign.clone(),
                t.label.clone(),
                t.trial_id.clone(),
                format!(
                    "s = [{}] deg, d = {} s, g = {} mm",
                    s.join(", "),
                    num(*d),
                    num(*g)
                ),
                t.frames.len().to_string(),
                num(fin),
                fin.map_or("-".into(), |v| format!("{:.1}", v * 360.0)),
                num(t.r_rot_turns),
                num(t.p_fall),
                num(t.reward),
                t.success.map_or("-".into(), |s| s.to_string()),
            ]);
        }
    }
    if inputs.is_empty() {
        body.push_str("No traces were recorded for this report (`--no-traces`).\n");
    } else {
        body.push_str(&table(
            &[
                "campaign",
                "action",
                "trial",
                "parameters",
                "frames",
                "final θz (turns)",
                "final θz (deg)",
                "r_rot (turns)",
                "p_fall",
                "reward",
                "success",
            ],
            &rows,
        ));
    }
    Ok(Section {
        title: "θz traces of the initial and the best action".into(),
        body,
        plots,
    })
}
