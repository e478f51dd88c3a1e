//! `softspin report`: on a small real campaign every notebook writes decodable PNGs (and
//! SVGs) and index.md carries the numbers of the tables; a missing or malformed table is
//! refused with an error naming it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use polars::prelude::*;
use softspin_analysis::score::tables::{TrialRow, frames_frame, trials_frame, write_table};

use crate::common::*;

/// `index.md`'s sections by heading.
fn sections(md: &str) -> BTreeMap<String, String> {
    md.split("\n## ")
        .skip(1)
        .filter_map(|s| s.split_once('\n'))
        .map(|(h, b)| (h.trim().to_string(), b.to_string()))
        .collect()
}

/// The body rows of the Markdown tables in a section, as cells.
fn table_rows(section: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let mut in_table = false;
    for line in section.lines() {
        if !line.starts_with('|') {
            in_table = false;
            continue;
        }
        let cells: Vec<String> = line
            .trim_matches('|')
            .split('|')
            .map(|c| c.trim().to_string())
            .collect();
        if cells.iter().all(|c| c.chars().all(|ch| ch == '-')) {
            in_table = true; // the separator: body rows follow
        } else if in_table {
            out.push(cells);
        }
    }
    out
}

fn read_parquet(path: &Path) -> DataFrame {
    ParquetReader::new(std::fs::File::open(path).unwrap())
        .finish()
        .unwrap()
}

fn f64s(df: &DataFrame, name: &str) -> Vec<Option<f64>> {
    df.column(name).unwrap().f64().unwrap().iter().collect()
}

/// Decodes a PNG and returns (width, height, distinct dark pixels).
fn decode_png(path: &Path) -> (u32, u32, usize) {
    let bytes = std::fs::read(path).unwrap();
    assert!(!bytes.is_empty(), "{} is empty", path.display());
    let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
        .read_info()
        .unwrap_or_else(|e| panic!("{} does not decode: {e}", path.display()));
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let dark = buf[..info.buffer_size()]
        .chunks(3)
        .filter(|p| p.iter().all(|&c| c < 80))
        .count();
    (info.width, info.height, dark)
}

fn campaign(out: &Path, object: &str, space: &str, generations: &str, popsize: &str) {
    let o = run(
        "softspin",
        &[
            "campaign",
            "--rig",
            "sim",
            "--object",
            object,
            "--space",
            space,
            "--generations",
            generations,
            "--popsize",
            popsize,
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "campaign: {}", stderr(&o));
}

fn num(cell: &str) -> f64 {
    cell.parse()
        .unwrap_or_else(|_| panic!("{cell:?} is not a number"))
}

#[test]
fn report_of_small_campaigns_writes_decodable_plots_and_the_tables_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("sdpen1");
    let b = dir.path().join("fullpen2");
    campaign(&a, "pen1", "sd", "2", "4");
    campaign(&b, "pen2", "full", "1", "4");
    // A Table I result as `softspin table1` writes it (the real run takes half an hour).
    let t1 = dir.path().join("table1");
    std::fs::create_dir_all(&t1).unwrap();
    let eval = |k, t| softspin_lab::evaluate::Evaluation {
        trials: 10,
        label_successes: k,
        truth_successes: t,
        truth_trials: 10,
        operator_successes: 0,
        operator_trials: 0,
        failed: 0,
    };
    let t1_rows = vec![
        softspin_lab::table1::Row {
            parameterisation: "Initialization",
            parameters: "none",
            object: "pen1".into(),
            ours: eval(0, 0),
            paper: Some(0),
        },
        softspin_lab::table1::Row {
            parameterisation: "Full optimization (proposed)",
            parameters: "(s,d,g)",
            object: "pen1".into(),
            ours: eval(9, 10),
            paper: Some(10),
        },
    ];
    let result =
        softspin_lab::report_inputs::table1_result(&t1_rows, &[("pen1".into(), Some(20))], 10, 13);
    softspin_lab::report_inputs::write_table1_json(&t1, &result).unwrap();

    let out = dir.path().join("report");
    let o = run(
        "softspin",
        &[
            "report",
            a.to_str().unwrap(),
            b.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--table1",
            t1.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "report: {}", stderr(&o));
    let md = std::fs::read_to_string(out.join("index.md")).unwrap();
    let secs = sections(&md);

    // Every embedded plot exists as a decodable, non-blank PNG, with its SVG.
    let pngs: Vec<String> = md
        .lines()
        .filter_map(|l| l.strip_prefix("![")?.split_once("](")?.1.strip_suffix(')'))
        .map(str::to_string)
        .collect();
    for want in [
        "learning_curves.png",
        "theta_z_sdpen1.png",
        "theta_z_fullpen2.png",
        "grasp_offset.png",
        "table1.png",
        "sensitivity.png",
    ] {
        assert!(pngs.iter().any(|p| p == want), "{want} not in index.md");
    }
    for p in &pngs {
        let (w, h, dark) = decode_png(&out.join(p));
        assert!(
            w >= 600 && h >= 300 && dark > 1000,
            "{p}: {w}x{h}, {dark} dark pixels"
        );
        let svg = std::fs::read_to_string(out.join(p.replace(".png", ".svg"))).unwrap();
        assert!(svg.starts_with("<svg") && svg.len() > 1000, "{p}'s SVG");
    }
    // Outputs are written atomically: no temporary file is left.
    for e in std::fs::read_dir(&out).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.contains(".tmp-"), "left over: {name}");
    }

    // (a) Learning curves: per generation, the counts, best and mean of scores.parquet.
    let rows = table_rows(&secs["Learning curves"]);
    let mut seen = 0;
    for (camp, gens) in [(&a, 2), (&b, 1)] {
        let name = camp.file_name().unwrap().to_string_lossy().into_owned();
        let mut so_far = f64::NEG_INFINITY;
        for g in 0..gens {
            let df = read_parquet(&camp.join(format!("gen{g:03}/scores.parquet")));
            let rewards: Vec<f64> = f64s(&df, "reward").into_iter().flatten().collect();
            let successes = df
                .column("success")
                .unwrap()
                .bool()
                .unwrap()
                .iter()
                .filter(|s| *s == Some(true))
                .count();
            let best = rewards.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let mean = rewards.iter().sum::<f64>() / rewards.len() as f64;
            so_far = so_far.max(best);
            let row = rows
                .iter()
                .find(|r| r[0] == name && r[2] == g.to_string())
                .unwrap_or_else(|| panic!("no row for {name} generation {g}: {rows:?}"));
            assert_eq!(num(&row[3]) as usize, df.height(), "{name} g{g} trials");
            assert_eq!(num(&row[5]) as usize, successes, "{name} g{g} successes");
            assert!(
                (num(&row[6]) - best).abs() < 6e-5,
                "{name} g{g} best {row:?}"
            );
            assert!(
                (num(&row[7]) - mean).abs() < 6e-5,
                "{name} g{g} mean {row:?}"
            );
            assert!((num(&row[8]) - so_far).abs() < 6e-5, "{name} g{g} so far");
            seen += 1;
        }
    }
    assert_eq!(rows.len(), seen, "one row per scored generation");
    // best.json's reward is the best told reward.
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("best.json")).unwrap()).unwrap();
    let line = format!(
        "sdpen1: best.json holds reward {:.4} from generation {}",
        best["reward"].as_f64().unwrap(),
        best["generation"]
    );
    assert!(secs["Learning curves"].contains(&line), "{line}");

    // (b) Traces: both actions of each campaign, numbers from the traces' own tables.
    let rows = table_rows(&secs["θz traces of the initial and the best action"]);
    for name in ["sdpen1", "fullpen2"] {
        let inputs = out.join("inputs").join(name);
        let scores = read_parquet(&inputs.join("traces_scores.parquet"));
        let frames = read_parquet(&inputs.join("traces_frames.parquet"));
        let cands: Vec<String> = scores
            .column("candidate")
            .unwrap()
            .str()
            .unwrap()
            .iter()
            .map(|s| s.unwrap().to_string())
            .collect();
        assert_eq!(cands, ["initial", "best"]);
        for (i, c) in cands.iter().enumerate() {
            let row = rows
                .iter()
                .find(|r| r[0] == name && &r[1] == c)
                .unwrap_or_else(|| panic!("no trace row {name} {c}"));
            let reward = f64s(&scores, "reward")[i].unwrap();
            assert!((num(&row[9]) - reward).abs() < 6e-5, "{name} {c} reward");
            let id = scores
                .column("trial_id")
                .unwrap()
                .str()
                .unwrap()
                .get(i)
                .unwrap();
            let ids = frames.column("trial_id").unwrap().str().unwrap();
            let theta = f64s(&frames, "theta_z_unwrapped_rad");
            let n = ids.iter().filter(|t| *t == Some(id)).count();
            assert_eq!(num(&row[4]) as usize, n, "{name} {c} frames");
            let last = (0..frames.height())
                .filter(|&j| ids.get(j) == Some(id))
                .filter_map(|j| theta[j])
                .next_back()
                .unwrap();
            let turns = last / std::f64::consts::TAU;
            assert!(
                (num(&row[5]) - turns).abs() < 6e-5,
                "{name} {c} final theta"
            );
        }
        // Only the tables are kept, not the 85 MB trials.
        assert!(!inputs.join("trials").exists());
    }

    // (c) Grasp offset: bins hold every scored trial once; successes add up.
    let rows = table_rows(&secs["Success against grasp offset"]);
    for (camp, gens) in [(&a, 2), (&b, 1)] {
        let name = camp.file_name().unwrap().to_string_lossy().into_owned();
        let (mut trials, mut wins) = (0, 0);
        for g in 0..gens {
            let df = read_parquet(&camp.join(format!("gen{g:03}/scores.parquet")));
            trials += f64s(&df, "reward").iter().flatten().count();
            wins += df
                .column("success")
                .unwrap()
                .bool()
                .unwrap()
                .iter()
                .filter(|s| *s == Some(true))
                .count();
        }
        let mine: Vec<&Vec<String>> = rows.iter().filter(|r| r[0] == name).collect();
        assert_eq!(
            mine.iter().map(|r| num(&r[2]) as usize).sum::<usize>(),
            trials
        );
        assert_eq!(
            mine.iter().map(|r| num(&r[3]) as usize).sum::<usize>(),
            wins
        );
        if name == "sdpen1" {
            // The (s,d) space keeps g = 0: one bin.
            assert_eq!(mine.len(), 1);
            assert_eq!(mine[0][1], "0");
        }
    }

    // (d) Table I: the rows of table1.json with their Wilson intervals.
    let rows = table_rows(&secs["Table I"]);
    assert_eq!(
        rows[0][..5],
        ["Initialization", "none", "pen1", "0 / 10", "0.00..0.28"]
    );
    assert_eq!(rows[1][3..6], ["9 / 10", "0.60..0.98", "10 / 10"]);
    assert_eq!(rows[1][7], "10 / 10");
    assert!(
        rows.iter()
            .any(|r| r == &["pen1", "trial 20 (generation 2)"])
    );

    // (e) Sensitivity: the reference setting reproduces every trial's scores.parquet
    // reward and label, and the grid has every (lambda, n).
    let sens = &secs["Sensitivity to λ and n"];
    let scored = 4 + 4 + 4;
    let claim =
        format!("reproduces the campaigns' own scores.parquet for {scored} of {scored} trials");
    assert!(sens.contains(&claim), "{sens}");
    let rows = table_rows(sens);
    assert_eq!(rows.len(), 25);
    assert!(rows.iter().all(|r| num(&r[2]) as usize == scored));
    let reference = rows
        .iter()
        .find(|r| r[0] == "1 (ref)" && r[1] == "500")
        .unwrap();
    assert_eq!(num(&reference[4]), 0.0, "labels changed at the reference");
    let df = read_parquet(&out.join("inputs/sensitivity.parquet"));
    assert_eq!(df.height(), scored * 25);

    // Without a generation's frames.parquet, its trials are re-scored (segmentation from the
    // campaign's cache) and give the same numbers.
    std::fs::remove_file(a.join("gen001/frames.parquet")).unwrap();
    let o = run(
        "softspin",
        &[
            "report",
            a.to_str().unwrap(),
            b.to_str().unwrap(),
            "--no-traces",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "report: {}", stderr(&o));
    let md = std::fs::read_to_string(out.join("index.md")).unwrap();
    assert!(md.contains("cache) for 1"), "{md}");
    assert!(md.contains(&claim), "{md}");
    assert!(md.contains("No traces were recorded"), "{md}");
}

/// A hand-made campaign folder: settings, and generation 0's tables as `softspin score`
/// writes them (two trials, one held for a full turn).
fn fake_campaign(dir: &Path) -> PathBuf {
    let c = dir.join("fake");
    std::fs::create_dir_all(c.join("gen000")).unwrap();
    std::fs::write(
        c.join("campaign.json"),
        r#"{"name": "fake", "object": "pen1", "space": "sd", "popsize": 2, "sigma0": 0.15, "seed": 1}"#,
    )
    .unwrap();
    let row = |cand: &str, reward: f64, success: bool| TrialRow {
        trial_id: format!("fake/{cand}"),
        object: "pen1".into(),
        campaign: "fake".into(),
        generation: Some(0),
        candidate: cand.into(),
        servo_deltas_deg: Some([0.0; 6]),
        catch_delay_secs: Some(0.25),
        grasp_offset_mm: Some(0.0),
        r_rot_turns: Some(reward),
        p_fall: Some(0.0),
        reward: Some(reward),
        success: Some(success),
        frame_count: 41,
        ..Default::default()
    };
    let rows = vec![row("g000c000", 1.0, true), row("g000c001", 0.0, false)];
    write_table(
        &mut trials_frame(&rows).unwrap(),
        &c.join("gen000/scores.parquet"),
    )
    .unwrap();
    let frames = |turn: f64| -> Vec<softspin_analysis::score::pipeline::FrameRow> {
        let mut last = 0.0;
        (0..=40)
            .map(|i| {
                let u = turn * i as f64 * std::f64::consts::TAU / 40.0;
                last = u;
                softspin_analysis::score::pipeline::FrameRow {
                    frame: i,
                    time_secs: i as f64 * 0.1,
                    points: 3000,
                    held: true,
                    theta_rad: Some((0.0, 0.0, softspin_analysis::score::reward::wrap(u))),
                    theta_z_unwrapped_rad: Some(last),
                }
            })
            .collect()
    };
    let per = vec![
        ("fake/g000c000".to_string(), frames(1.0)),
        ("fake/g000c001".to_string(), frames(0.0)),
    ];
    write_table(
        &mut frames_frame(&per).unwrap(),
        &c.join("gen000/frames.parquet"),
    )
    .unwrap();
    c
}

fn report(args: &[&Path], extra: &[&str], out: &Path) -> std::process::Output {
    let mut v: Vec<String> = vec!["report".into()];
    v.extend(args.iter().map(|p| p.display().to_string()));
    v.extend(["--no-traces", "--out"].map(String::from));
    v.push(out.display().to_string());
    v.extend(extra.iter().map(|s| s.to_string()));
    let refs: Vec<&str> = v.iter().map(String::as_str).collect();
    run("softspin", &refs)
}

#[test]
fn a_missing_or_malformed_table_is_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let c = fake_campaign(dir.path());
    let out = dir.path().join("rep");

    // The hand-made campaign reports (this also checks the fast path end to end).
    let o = report(&[&c], &[], &out);
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(out.join("index.md")).unwrap();
    assert!(
        md.contains("| fake | pen1 | 0 | 2 | 0 | 1 | 1.0000 | 0.5000 | 1.0000 |"),
        "{md}"
    );
    assert!(md.contains("for 2 of 2 trials"), "{md}");
    assert!(md.contains("No Table I result given"), "{md}");

    // Not a campaign folder.
    let nowhere = dir.path().join("nowhere");
    let o = report(&[&nowhere], &[], &out);
    assert_eq!(o.status.code(), Some(1));
    let want = nowhere.join("campaign.json").display().to_string();
    assert!(stderr(&o).contains(&want), "{}", stderr(&o));

    // --table1 on a folder without table1.json, then with a malformed one.
    let t1 = dir.path().join("t1");
    std::fs::create_dir_all(&t1).unwrap();
    let t1s = t1.to_str().unwrap();
    let o = report(&[&c], &["--table1", t1s], &out);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    let json = t1.join("table1.json").display().to_string();
    assert!(
        e.contains(&format!("missing {json}")) && e.contains("softspin table1"),
        "{e}"
    );
    std::fs::write(t1.join("table1.json"), r#"{"rows": 3}"#).unwrap();
    let o = report(&[&c], &["--table1", t1s], &out);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains(&format!("malformed {json}")),
        "{}",
        stderr(&o)
    );

    // A scores table that is not Parquet.
    let scores = c.join("gen000/scores.parquet");
    let good = std::fs::read(&scores).unwrap();
    std::fs::write(&scores, b"not a table").unwrap();
    let o = report(&[&c], &[], &out);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains(&scores.display().to_string()) && e.contains("not a Parquet table"),
        "{e}"
    );

    // A scores table without its reward column.
    let mut df = read_parquet_bytes(&good);
    let _ = df.drop_in_place("reward").unwrap();
    write_table(&mut df, &scores).unwrap();
    let o = report(&[&c], &[], &out);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains(&format!(
            "malformed {}: no column \"reward\"",
            scores.display()
        )),
        "{e}"
    );

    // A frames table without its points column (what the sensitivity grid needs).
    std::fs::write(&scores, &good).unwrap();
    let frames = c.join("gen000/frames.parquet");
    let mut df = read_parquet(&frames);
    let _ = df.drop_in_place("points").unwrap();
    write_table(&mut df, &frames).unwrap();
    let o = report(&[&c], &[], &out);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains(&frames.display().to_string()) && e.contains("points"),
        "{e}"
    );

    // No frames table and no trials to re-score.
    std::fs::remove_file(&frames).unwrap();
    let o = report(&[&c], &[], &out);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains(&frames.display().to_string()) && e.contains("cannot be re-scored"),
        "{e}"
    );
}

fn read_parquet_bytes(bytes: &[u8]) -> DataFrame {
    ParquetReader::new(std::io::Cursor::new(bytes.to_vec()))
        .finish()
        .unwrap()
}
