//! The same seed and plan give the same trials and scores, bit for bit, as the committed
//! hashes say (taken from the binaries before the crate split, by running this test with
//! `SOFTSPIN_BIN_DIR` pointing at them). A change to the simulator, the recorder or the
//! scoring that moves any payload byte or any score bit fails here; if the change is meant,
//! the new hashes are printed to be committed with it.

use std::path::Path;

use polars::prelude::*;
use sha2::{Digest, Sha256};

use crate::common::*;

/// SHA-256 of every message's topic, log time and payload, in file order: the default
/// camera (the D435 model), then the ideal camera, whose trials are those recorded before the
/// D435 became the default, byte for byte.
const TRIAL_HASHES: [(&str, &str); 2] = [
    (
        "spin",
        "586b090ef9bcc6af9c82c9b915a25b21ceb4edb49bd62a2f456c423e3c56d9b0",
    ),
    (
        "drop3",
        "110a54ed176a989b57ac2702e30a7cc2afb07323b8ffbf3adaffbb70a6eb7659",
    ),
];
const IDEAL_TRIAL_HASHES: [(&str, &str); 2] = [
    (
        "spin",
        "5bd78209d4f6733d2d97abff109a70341e03ba2a0aac19bb9247ba2c5d9e2642",
    ),
    (
        "drop3",
        "f968e5e84d0bf59ea87dbe7454beac888aeae8c8a446f094f3df4dc8d6e72093",
    ),
];

/// SHA-256 of the scores' identity, reward terms (as IEEE bits), labels and frame counts, for
/// each camera's trials.
const SCORES_HASH: &str = "ac9f2cd3942652519fd814f06d49e892e09ef32f9b8301d54cb478e48d46b65f";
const IDEAL_SCORES_HASH: &str = "68ca338c99fdff823d14a56ceed4a5baf9fcddaa81b79e18c8385a06f29e1e1b";

fn trial_hash(path: &Path) -> String {
    let mut h = Sha256::new();
    for (topic, t, data) in messages(path) {
        h.update(topic.as_bytes());
        h.update([0]);
        h.update(t.to_le_bytes());
        h.update((data.len() as u64).to_le_bytes());
        h.update(&data);
    }
    hex(&h.finalize())
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn scores_hash(path: &Path) -> String {
    let df = ParquetReader::new(std::fs::File::open(path).unwrap())
        .finish()
        .unwrap();
    let s = |c: &str| df.column(c).unwrap().str().unwrap().clone();
    let f = |c: &str| df.column(c).unwrap().f64().unwrap().clone();
    let (ids, r_rot, p_fall, reward) = (s("trial_id"), f("r_rot_turns"), f("p_fall"), f("reward"));
    let success = df.column("success").unwrap().bool().unwrap().clone();
    let frames = df.column("frame_count").unwrap().u32().unwrap().clone();
    let mut h = Sha256::new();
    for i in 0..df.height() {
        let line = format!(
            "{} {:016x} {:016x} {:016x} {:?} {:?}\n",
            ids.get(i).unwrap_or(""),
            r_rot.get(i).unwrap_or(f64::NAN).to_bits(),
            p_fall.get(i).unwrap_or(f64::NAN).to_bits(),
            reward.get(i).unwrap_or(f64::NAN).to_bits(),
            success.get(i),
            frames.get(i),
        );
        h.update(line.as_bytes());
    }
    hex(&h.finalize())
}

#[test]
fn same_seed_and_plan_give_the_committed_trial_payloads_and_scores() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    let (s, d, g) = GOOD_PEN1;
    write_plan(
        &plan,
        "pen3",
        &[
            ("spin", s, d, g),
            ("drop3", [-12.0, 0.0, 12.0, 0.0, 0.0, 0.0], 0.25, 10.0),
        ],
    );
    let mut changed = Vec::new();
    for (camera, trial_hashes, scores_hash_wanted) in [
        (None, TRIAL_HASHES, SCORES_HASH),
        (Some("ideal"), IDEAL_TRIAL_HASHES, IDEAL_SCORES_HASH),
    ] {
        let trials = dir
            .path()
            .join(format!("trials-{}", camera.unwrap_or("default")));
        let mut c = TestCommand::new("softspin-record");
        c.args(["run", "--object", "pen3", "--seed", "7", "--plan"])
            .arg(&plan)
            .arg("--out")
            .arg(&trials);
        if let Some(camera) = camera {
            c.args(["--camera", camera]);
        }
        c.assert_ok();
        let mut got = Vec::new();
        for (id, _) in trial_hashes {
            got.push((id, trial_hash(&trials.join(format!("{id}.mcap")))));
        }
        let scores = trials.with_extension("parquet");
        let o = score(&[&trials], &scores, &["--no-cache"]);
        assert!(o.status.success(), "{}", stderr(&o));
        let got_scores = scores_hash(&scores);
        if !(got.iter().zip(trial_hashes).all(|((_, a), (_, b))| a == b)
            && got_scores == scores_hash_wanted)
        {
            changed.push(format!(
                "camera {}: trials {got:?}\nscores {got_scores:?}",
                camera.unwrap_or("default")
            ));
        }
    }
    assert!(
        changed.is_empty(),
        "payloads or scores changed; if that is meant, commit:\n{}",
        changed.join("\n")
    );
}
