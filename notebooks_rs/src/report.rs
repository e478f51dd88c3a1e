//! The report: runs every notebook on its tables and writes `index.md`, which embeds the
//! plots with the numbers behind them.

use std::path::{Path, PathBuf};

use crate::campaign::{self, Campaign};
use crate::error::NotebookError;
use crate::io::write_atomically;
use crate::plot::Plot;
use crate::sensitivity::SensitivityInput;
use crate::theta_traces::TracesInput;

/// One notebook's part of the report.
#[derive(Debug, Clone, PartialEq)]
pub struct Section {
    /// Heading.
    pub title: String,
    /// Markdown under the heading (figures and tables).
    pub body: String,
    /// The figures it wrote.
    pub plots: Vec<Plot>,
}

/// What the notebooks read.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReportInputs {
    /// Campaign folders.
    pub campaigns: Vec<PathBuf>,
    /// Traces of the initial and best action, per campaign (empty: none recorded).
    pub traces: Vec<TracesInput>,
    /// The sensitivity table, when one was made.
    pub sensitivity: Option<SensitivityInput>,
    /// `table1.json`, when given.
    pub table1: Option<PathBuf>,
}

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// `OUT/index.md`.
    pub index: PathBuf,
    /// Every figure, relative to the report folder.
    pub plots: Vec<Plot>,
}

/// Runs every notebook and writes `out/index.md`.
pub fn write_report(inputs: &ReportInputs, out: &Path) -> Result<Report, NotebookError> {
    std::fs::create_dir_all(out).map_err(|source| NotebookError::Write {
        path: out.into(),
        source,
    })?;
    let campaigns: Vec<Campaign> = inputs
        .campaigns
        .iter()
        .map(|d| campaign::load(d))
        .collect::<Result<_, _>>()?;
    let mut sections = vec![
        crate::learning_curves::run(&campaigns, out)?,
        crate::theta_traces::run(&inputs.traces, out)?,
        crate::grasp_offset::run(&campaigns, out)?,
        crate::table1::run(inputs.table1.as_deref(), out)?,
    ];
    sections.push(match &inputs.sensitivity {
        Some(s) => crate::sensitivity::run(s, &campaigns, out)?,
        None => Section {
            title: "Sensitivity to λ and n".into(),
            body: "Not computed for this report.\n".into(),
            plots: Vec::new(),
        },
    });
    let mut md = String::from("# softspin report\n\nCampaigns:\n\n");
    for c in &campaigns {
        md.push_str(&format!(
            "- `{}`: {} ({} space, population {}), {} scored generation(s), {} trials\n",
            c.dir.display(),
            c.settings.object,
            c.settings.space,
            c.settings.popsize,
            c.generations.len(),
            c.generations.iter().map(|g| g.trials.len()).sum::<usize>()
        ));
    }
    md.push_str(
        "\nRewards are `r = r_rot - λ p_fall` with `r_rot` in turns (1 turn = 360°) and `p_fall` \
         the fraction of frames where the object is not held. Every figure is also an SVG.\n",
    );
    let mut plots = Vec::new();
    for s in sections {
        md.push_str(&format!("\n## {}\n\n{}", s.title, s.body));
        plots.extend(s.plots);
    }
    let index = out.join("index.md");
    write_atomically(&index, md.as_bytes())?;
    Ok(Report { index, plots })
}
