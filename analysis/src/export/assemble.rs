//! Finished episodes into one LeRobot v3.0 dataset: the episodes checked to share one frame
//! rate, size and feature names; their videos joined into files of at most 200 MB, their
//! frames into data files of at most 100 MB; the episodes table with each trial's action,
//! reward and label (from `scores.parquet`) and its statistics; `stats.json` over all
//! frames; `tasks.parquet`; and `info.json`, written last.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use polars::prelude::*;

use super::ExportSettings;
use super::encode::{self, EncodeError};
use super::episode::{COLOUR_VIDEO, DEPTH_VIDEO, EpisodeRecord, Identity};
use super::layout::{self, FeatureLayout, FileSlot, LayoutError, Totals};
use super::stats::{self, ChannelHistograms, FeatureStats};
use crate::score::tables::{TableError, TrialRow, read_trial_rows};

/// Why the episodes could not be put together.
#[derive(Debug, thiserror::Error)]
pub enum AssembleError {
    /// Two episodes that cannot share a dataset.
    #[error("{path} and {first} cannot be in one dataset: {what}")]
    Mismatch {
        /// The episode that differs.
        path: PathBuf,
        /// The first episode.
        first: PathBuf,
        /// What differs.
        what: String,
    },
    /// A scores table could not be read.
    #[error(transparent)]
    Scores(#[from] TableError),
    /// Joining videos failed.
    #[error(transparent)]
    Encode(#[from] EncodeError),
    /// A table could not be written.
    #[error(transparent)]
    Layout(#[from] LayoutError),
    /// A file could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// What went into the dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Assembled {
    /// Episodes.
    pub episodes: usize,
    /// Frames.
    pub frames: usize,
}

/// Where an episode's video is: its file, and its start and end in it (seconds).
type VideoPlace = (FileSlot, f64, f64);

/// One episode's row of extras: identity, action and scores.
#[derive(Debug, Clone, Default, PartialEq)]
struct Extras {
    identity: Identity,
    reward: Option<f64>,
    r_rot_turns: Option<f64>,
    p_fall: Option<f64>,
    success: Option<bool>,
}

/// The task text of an object (what LeRobot's task-conditioned policies read).
pub fn task_of(object: &str) -> String {
    if object.is_empty() {
        "spin the object one full turn".into()
    } else {
        format!("spin {object} one full turn")
    }
}

/// Scores tables by path, each read once; rows by canonical trial path and by file stem.
#[derive(Default)]
struct Scores {
    read: BTreeMap<PathBuf, ()>,
    by_path: BTreeMap<PathBuf, TrialRow>,
    by_stem: BTreeMap<String, Vec<TrialRow>>,
}

impl Scores {
    fn add_table(&mut self, table: &Path) -> Result<(), AssembleError> {
        if self.read.insert(table.to_path_buf(), ()).is_some() {
            return Ok(());
        }
        for row in read_trial_rows(table)? {
            if row.error.is_some() {
                continue;
            }
            let p = PathBuf::from(&row.path);
            if let Ok(c) = p.canonicalize() {
                self.by_path.insert(c, row.clone());
            }
            if let Some(stem) = p.file_stem() {
                self.by_stem
                    .entry(stem.to_string_lossy().into_owned())
                    .or_default()
                    .push(row);
            }
        }
        Ok(())
    }

    /// The scored row of `trial`: by path, else by file stem when only one row has it.
    fn of(&self, trial: &Path) -> Option<&TrialRow> {
        if let Some(r) = trial.canonicalize().ok().and_then(|c| self.by_path.get(&c)) {
            return Some(r);
        }
        let stem = trial.file_stem()?.to_string_lossy().into_owned();
        match self.by_stem.get(&stem).map(Vec::as_slice) {
            Some([one]) => Some(one),
            _ => None,
        }
    }
}

fn extras_of(record: &EpisodeRecord, settings: &ExportSettings, scores: &Scores) -> Extras {
    let mut id = record.identity.clone();
    let mut row = TrialRow {
        path: record.source.display().to_string(),
        trial_id: id.trial_id.clone(),
        object: id.object.clone(),
        campaign: id.campaign.clone(),
        generation: id.generation,
        candidate: id.candidate.clone(),
        servo_deltas_deg: id.servo_deltas_deg,
        catch_delay_secs: id.catch_delay_secs,
        grasp_offset_mm: id.grasp_offset_mm,
        ..Default::default()
    };
    if let Some(a) = &settings.actions {
        a.apply(&mut row);
    }
    let scored = scores.of(&record.source);
    let fill = |have: &mut String, from: Option<&String>| {
        if have.is_empty()
            && let Some(v) = from
        {
            v.clone_into(have);
        }
    };
    if let Some(s) = scored {
        fill(&mut row.trial_id, Some(&s.trial_id));
        fill(&mut row.object, Some(&s.object));
        fill(&mut row.campaign, Some(&s.campaign));
        fill(&mut row.candidate, Some(&s.candidate));
        row.generation = row.generation.or(s.generation);
        row.servo_deltas_deg = row.servo_deltas_deg.or(s.servo_deltas_deg);
        row.catch_delay_secs = row.catch_delay_secs.or(s.catch_delay_secs);
        row.grasp_offset_mm = row.grasp_offset_mm.or(s.grasp_offset_mm);
    }
    id.trial_id = row.trial_id;
    id.object = row.object;
    id.campaign = row.campaign;
    id.generation = row.generation;
    id.candidate = row.candidate;
    id.servo_deltas_deg = row.servo_deltas_deg;
    id.catch_delay_secs = row.catch_delay_secs;
    id.grasp_offset_mm = row.grasp_offset_mm;
    Extras {
        identity: id,
        reward: scored.and_then(|s| s.reward),
        r_rot_turns: scored.and_then(|s| s.r_rot_turns),
        p_fall: scored.and_then(|s| s.p_fall),
        success: scored.and_then(|s| s.success),
    }
}

/// The scores tables beside a trial: `DIR/scores.parquet` for `DIR/T.mcap` and
/// `DIR/trials/T.mcap` (a campaign's generation folders).
fn tables_beside(trial: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut dir = trial.parent();
    for _ in 0..2 {
        let Some(d) = dir else { break };
        let t = d.join("scores.parquet");
        if t.is_file() {
            out.push(t);
        }
        dir = d.parent();
    }
    out
}

fn robot_type_of(id: &Identity, settings: &ExportSettings) -> String {
    if let Some(r) = &settings.robot_type {
        return r.clone();
    }
    if id.rig.is_empty() {
        "unknown".into()
    } else {
        format!("softspin_{}", id.rig)
    }
}

/// Puts `episodes` (their staging folders and records, in episode order) together in `root`.
pub fn assemble(
    episodes: &[(PathBuf, EpisodeRecord)],
    root: &Path,
    settings: &ExportSettings,
) -> Result<Assembled, AssembleError> {
    let Some((_, first)) = episodes.first() else {
        return Ok(Assembled {
            episodes: 0,
            frames: 0,
        });
    };
    let robot_type = robot_type_of(&first.identity, settings);
    for (_, e) in episodes {
        let mismatch = |what: String| AssembleError::Mismatch {
            path: e.source.clone(),
            first: first.source.clone(),
            what,
        };
        if e.fps != first.fps {
            return Err(mismatch(format!(
                "{} against {} frames a second",
                e.fps, first.fps
            )));
        }
        if (e.width, e.height) != (first.width, first.height) {
            return Err(mismatch(format!(
                "{}x{} against {}x{} frames",
                e.width, e.height, first.width, first.height
            )));
        }
        if e.state_names != first.state_names || e.action_names != first.action_names {
            return Err(mismatch(format!(
                "state {:?} and action {:?} against {:?} and {:?} (a trial without the arm \
                 pose, or a bag's other joints)",
                e.state_names, e.action_names, first.state_names, first.action_names
            )));
        }
        let r = robot_type_of(&e.identity, settings);
        if r != robot_type {
            return Err(mismatch(format!(
                "robot type {r} against {robot_type} (--robot-type names one for all)"
            )));
        }
    }
    let layout = FeatureLayout {
        fps: first.fps,
        width: first.width,
        height: first.height,
        state_names: first.state_names.clone(),
        action_names: first.action_names.clone(),
        colour: settings.episode.colour,
        depth: settings.episode.depth,
    };
    let mut scores = Scores::default();
    for t in &settings.scores {
        scores.add_table(t)?;
    }
    for (_, e) in episodes {
        for t in tables_beside(&e.source) {
            scores.add_table(&t)?;
        }
    }
    let extras: Vec<Extras> = episodes
        .iter()
        .map(|(_, e)| extras_of(e, settings, &scores))
        .collect();
    // Tasks in order of first appearance.
    let mut tasks: Vec<String> = Vec::new();
    let task_index: Vec<usize> = extras
        .iter()
        .map(|x| {
            let t = task_of(&x.identity.object);
            match tasks.iter().position(|k| *k == t) {
                Some(i) => i,
                None => {
                    tasks.push(t);
                    tasks.len() - 1
                }
            }
        })
        .collect();
    let fps = f64::from(layout.fps);

    // Frame ranges.
    let mut from = Vec::with_capacity(episodes.len());
    let mut total = 0_usize;
    for (_, e) in episodes {
        from.push(total);
        total += e.length();
    }

    // Data files: episodes appended until the next would pass the size limit.
    let row_bytes = 4 * (layout.state_names.len() + layout.action_names.len()) + 40;
    let limit = (layout::DATA_FILES_SIZE_IN_MB * 1_000_000) as usize;
    let mut data_slot = Vec::with_capacity(episodes.len());
    let (mut slot, mut in_file) = (FileSlot::default(), 0_usize);
    for (_, e) in episodes {
        let bytes = e.length() * row_bytes;
        if in_file > 0 && in_file + bytes >= limit {
            slot = slot.next();
            in_file = 0;
        }
        in_file += bytes;
        data_slot.push(slot);
    }
    let mut start = 0;
    while start < episodes.len() {
        let s = data_slot[start];
        let end = (start..episodes.len())
            .find(|&k| data_slot[k] != s)
            .unwrap_or(episodes.len());
        write_data(
            root,
            s,
            &episodes[start..end],
            start,
            &from[start..end],
            &task_index[start..end],
            fps,
        )?;
        start = end;
    }

    // Videos: per key, episodes appended to a file until it would pass the size limit.
    let mut video_meta: Vec<(&str, Vec<VideoPlace>)> = Vec::new();
    for key in layout.video_keys() {
        let name = if key == layout::COLOUR_KEY {
            COLOUR_VIDEO
        } else {
            DEPTH_VIDEO
        };
        let vlimit = layout::VIDEO_FILES_SIZE_IN_MB * 1_000_000;
        let mut groups: Vec<(FileSlot, Vec<PathBuf>)> = Vec::new();
        let mut per_episode = Vec::with_capacity(episodes.len());
        let (mut slot, mut bytes, mut frames_in_file) = (FileSlot::default(), 0_u64, 0_usize);
        for (dir, e) in episodes {
            let path = dir.join(name);
            let size = std::fs::metadata(&path)
                .map_err(|source| AssembleError::Io {
                    path: path.clone(),
                    source,
                })?
                .len();
            if bytes > 0 && bytes + size >= vlimit {
                slot = slot.next();
                bytes = 0;
                frames_in_file = 0;
            }
            if groups.last().is_none_or(|(s, _)| *s != slot) {
                groups.push((slot, Vec::new()));
            }
            if let Some((_, g)) = groups.last_mut() {
                g.push(path);
            }
            let from_s = frames_in_file as f64 / fps;
            frames_in_file += e.length();
            bytes += size;
            per_episode.push((slot, from_s, frames_in_file as f64 / fps));
        }
        for (slot, inputs) in &groups {
            let out = layout::video_file(root, key, *slot);
            if let Some(d) = out.parent() {
                std::fs::create_dir_all(d).map_err(|source| AssembleError::Io {
                    path: d.into(),
                    source,
                })?;
            }
            encode::concatenate(inputs, &out, layout.fps)?;
        }
        video_meta.push((key, per_episode));
    }

    // Statistics per episode and over the dataset.
    let numeric = |rows: &[Vec<f32>]| -> Vec<Vec<f64>> {
        rows.iter()
            .map(|r| r.iter().map(|&x| f64::from(x)).collect())
            .collect()
    };
    let scalar_rows =
        |values: Vec<f64>| -> Vec<Vec<f64>> { values.into_iter().map(|v| vec![v]).collect() };
    let mut per_episode_stats: Vec<Vec<(String, FeatureStats, bool)>> = Vec::new();
    let mut all: BTreeMap<&str, Vec<Vec<f64>>> = BTreeMap::new();
    let mut colour_all = ChannelHistograms::new(3, 256);
    let mut depth_all = ChannelHistograms::new(1, 1 << 16);
    for (k, (_, e)) in episodes.iter().enumerate() {
        let n = e.length();
        let columns: Vec<(&str, Vec<Vec<f64>>)> = vec![
            (layout::STATE_KEY, numeric(&e.state)),
            (layout::ACTION_KEY, numeric(&e.action)),
            (
                "timestamp",
                scalar_rows((0..n).map(|i| f64::from((i as f64 / fps) as f32)).collect()),
            ),
            (
                "frame_index",
                scalar_rows((0..n).map(|i| i as f64).collect()),
            ),
            ("episode_index", scalar_rows(vec![k as f64; n])),
            (
                "index",
                scalar_rows((from[k]..from[k] + n).map(|i| i as f64).collect()),
            ),
            ("task_index", scalar_rows(vec![task_index[k] as f64; n])),
        ];
        let mut s = Vec::new();
        for (name, rows) in columns {
            s.push((name.to_string(), stats::of_rows(&rows), false));
            all.entry(name).or_default().extend(rows);
        }
        let colour = ChannelHistograms::from_sparse(&e.colour_histogram, 256, n as u64);
        s.push((layout::COLOUR_KEY.into(), colour.stats(255.0), true));
        colour_all.merge(&colour);
        if let Some(d) = &e.depth_histogram {
            let depth = ChannelHistograms::from_sparse(d, 1 << 16, n as u64);
            s.push((layout::DEPTH_KEY.into(), depth.stats(1.0), true));
            depth_all.merge(&depth);
        }
        per_episode_stats.push(s);
    }
    let mut dataset_stats = serde_json::Map::new();
    for (name, rows) in &all {
        dataset_stats.insert((*name).into(), stats::of_rows(rows).to_json(false));
    }
    dataset_stats.insert(
        layout::COLOUR_KEY.into(),
        colour_all.stats(255.0).to_json(true),
    );
    if layout.depth.is_some() {
        dataset_stats.insert(layout::DEPTH_KEY.into(), depth_all.stats(1.0).to_json(true));
    }

    write_episodes(
        root,
        episodes,
        &extras,
        &tasks,
        &task_index,
        &from,
        &data_slot,
        &video_meta,
        &per_episode_stats,
    )?;
    layout::write_tasks(root, &tasks)?;
    write_json(
        &root.join("meta/stats.json"),
        &serde_json::Value::Object(dataset_stats),
    )?;
    let info = layout::info_json(
        &layout,
        Totals {
            episodes: episodes.len(),
            frames: total,
            tasks: tasks.len(),
        },
        &robot_type,
    );
    write_json(&root.join("meta/info.json"), &info)?;
    Ok(Assembled {
        episodes: episodes.len(),
        frames: total,
    })
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), AssembleError> {
    let io = |source| AssembleError::Io {
        path: path.into(),
        source,
    };
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).map_err(io)?;
    }
    let text = serde_json::to_string_pretty(value).map_err(|e| io(std::io::Error::other(e)))?;
    softspin_schemas::atomic_file::write_atomically(path, text.as_bytes()).map_err(io)
}

/// One data file: every frame of `episodes` (the first is episode `first_episode`).
fn write_data(
    root: &Path,
    slot: FileSlot,
    episodes: &[(PathBuf, EpisodeRecord)],
    first_episode: usize,
    from: &[usize],
    task_index: &[usize],
    fps: f64,
) -> Result<(), AssembleError> {
    let path = layout::data_file(root, slot);
    let mut state = Vec::new();
    let mut action = Vec::new();
    let (mut timestamp, mut frame_index, mut episode_index, mut index, mut task) =
        (vec![], vec![], vec![], vec![], vec![]);
    for (k, (_, e)) in episodes.iter().enumerate() {
        for i in 0..e.length() {
            state.push(e.state[i].clone());
            action.push(e.action[i].clone());
            timestamp.push((i as f64 / fps) as f32);
            frame_index.push(i as i64);
            episode_index.push((first_episode + k) as i64);
            index.push((from[k] + i) as i64);
            task.push(task_index[k] as i64);
        }
    }
    let height = timestamp.len();
    let mut df = DataFrame::new(
        height,
        vec![
            layout::f32_lists(layout::STATE_KEY, &state),
            layout::f32_lists(layout::ACTION_KEY, &action),
            Column::new("timestamp".into(), timestamp),
            Column::new("frame_index".into(), frame_index),
            Column::new("episode_index".into(), episode_index),
            Column::new("index".into(), index),
            Column::new("task_index".into(), task),
        ],
    )
    .map_err(|e| LayoutError::Table {
        path: path.clone(),
        source: e.into(),
    })?;
    layout::write_parquet(&mut df, &path, &[])?;
    Ok(())
}

/// `meta/episodes/chunk-000/file-000.parquet`.
#[allow(clippy::too_many_arguments)]
fn write_episodes(
    root: &Path,
    episodes: &[(PathBuf, EpisodeRecord)],
    extras: &[Extras],
    tasks: &[String],
    task_index: &[usize],
    from: &[usize],
    data_slot: &[FileSlot],
    video_meta: &[(&str, Vec<VideoPlace>)],
    stats: &[Vec<(String, FeatureStats, bool)>],
) -> Result<(), AssembleError> {
    let path = layout::episodes_file(root);
    let n = episodes.len();
    let ints = |name: &str, v: Vec<i64>| Column::new(name.into(), v);
    let mut cols = vec![
        ints("episode_index", (0..n as i64).collect()),
        Column::new(
            "tasks".into(),
            task_index
                .iter()
                .map(|&t| Series::new(PlSmallStr::EMPTY, &[tasks[t].as_str()]))
                .collect::<Vec<Series>>(),
        ),
        ints(
            "length",
            episodes.iter().map(|(_, e)| e.length() as i64).collect(),
        ),
        ints(
            "data/chunk_index",
            data_slot.iter().map(|s| i64::from(s.chunk)).collect(),
        ),
        ints(
            "data/file_index",
            data_slot.iter().map(|s| i64::from(s.file)).collect(),
        ),
        ints(
            "dataset_from_index",
            from.iter().map(|&f| f as i64).collect(),
        ),
        ints(
            "dataset_to_index",
            from.iter()
                .zip(episodes)
                .map(|(&f, (_, e))| (f + e.length()) as i64)
                .collect(),
        ),
    ];
    for (key, per) in video_meta {
        cols.push(ints(
            &format!("videos/{key}/chunk_index"),
            per.iter().map(|p| i64::from(p.0.chunk)).collect(),
        ));
        cols.push(ints(
            &format!("videos/{key}/file_index"),
            per.iter().map(|p| i64::from(p.0.file)).collect(),
        ));
        cols.push(Column::new(
            format!("videos/{key}/from_timestamp").into(),
            per.iter().map(|p| p.1).collect::<Vec<f64>>(),
        ));
        cols.push(Column::new(
            format!("videos/{key}/to_timestamp").into(),
            per.iter().map(|p| p.2).collect::<Vec<f64>>(),
        ));
    }
    cols.push(ints("meta/episodes/chunk_index", vec![0; n]));
    cols.push(ints("meta/episodes/file_index", vec![0; n]));
    // The trial each episode came from, its identity, action and scores.
    let text = |name: &str, f: &dyn Fn(&Extras) -> String| {
        Column::new(name.into(), extras.iter().map(f).collect::<Vec<String>>())
    };
    let opt = |name: &str, f: &dyn Fn(&Extras) -> Option<f64>| {
        Column::new(
            name.into(),
            extras.iter().map(f).collect::<Vec<Option<f64>>>(),
        )
    };
    cols.push(Column::new(
        "source_file".into(),
        episodes
            .iter()
            .map(|(_, e)| e.source.display().to_string())
            .collect::<Vec<_>>(),
    ));
    cols.push(text("trial_id", &|x| x.identity.trial_id.clone()));
    cols.push(text("object", &|x| x.identity.object.clone()));
    cols.push(text("campaign", &|x| x.identity.campaign.clone()));
    cols.push(Column::new(
        "generation".into(),
        extras
            .iter()
            .map(|x| x.identity.generation.map(i64::from))
            .collect::<Vec<Option<i64>>>(),
    ));
    cols.push(text("candidate", &|x| x.identity.candidate.clone()));
    for k in 0..6 {
        cols.push(opt(&format!("s{k}_deg"), &|x| {
            x.identity.servo_deltas_deg.map(|s| s[k])
        }));
    }
    cols.push(opt("catch_delay_secs", &|x| x.identity.catch_delay_secs));
    cols.push(opt("grasp_offset_mm", &|x| x.identity.grasp_offset_mm));
    cols.push(opt("reward", &|x| x.reward));
    cols.push(opt("r_rot_turns", &|x| x.r_rot_turns));
    cols.push(opt("p_fall", &|x| x.p_fall));
    cols.push(Column::new(
        "success".into(),
        extras
            .iter()
            .map(|x| x.success)
            .collect::<Vec<Option<bool>>>(),
    ));
    // Flattened statistics: stats/FEATURE/STAT.
    if let Some(first) = stats.first() {
        for (fi, (feature, _, image)) in first.iter().enumerate() {
            let pick = |f: &dyn Fn(&FeatureStats) -> Vec<f64>| -> Vec<Vec<f64>> {
                stats.iter().map(|s| f(&s[fi].1)).collect()
            };
            let column = |stat: &str, rows: Vec<Vec<f64>>| {
                let name = format!("stats/{feature}/{stat}");
                if *image {
                    layout::channel_lists(&name, &rows)
                } else {
                    layout::f64_lists(&name, &rows)
                }
            };
            cols.push(column("min", pick(&|s| s.min.clone())));
            cols.push(column("max", pick(&|s| s.max.clone())));
            cols.push(column("mean", pick(&|s| s.mean.clone())));
            cols.push(column("std", pick(&|s| s.std.clone())));
            cols.push(Column::new(
                format!("stats/{feature}/count").into(),
                stats
                    .iter()
                    .map(|s| Series::new(PlSmallStr::EMPTY, &[s[fi].1.count as i64]))
                    .collect::<Vec<Series>>(),
            ));
            for (qi, (_, key)) in stats::QUANTILES.iter().enumerate() {
                cols.push(column(key, pick(&|s| s.quantiles[qi].clone())));
            }
        }
    }
    let mut df = DataFrame::new(n, cols).map_err(|e| LayoutError::Table {
        path: path.clone(),
        source: e.into(),
    })?;
    layout::write_parquet(&mut df, &path, &[])?;
    Ok(())
}
