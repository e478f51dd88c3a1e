//! The scoring pipeline's geometry and reward: a hand-computed example, accuracy against the
//! simulator's ground truth with the segmentation taken from the ground truth too (so the
//! point cloud, box, PCA, orientation and unwrapping are measured on their own), and the whole
//! pipeline with the shipped ONNX segmenter on the same mixed set.

use std::f64::consts::{PI, TAU};
use std::path::{Path, PathBuf};

use prost::Message;
use softspin_analysis::score::config::ScoreConfig;
use softspin_analysis::score::pipeline::score_frames;
use softspin_analysis::score::reward::{FrameState, reward, wrap};
use softspin_analysis::segment::{SegmentError, Segmenter};
use softspin_schemas::softspin::sim::{ObjectMask, ObjectState, TrialOutcome};
use softspin_trial::{Frame, Trial};

use crate::common::*;
use softspin_analysis::truth::scoring_accuracy::true_points_in_box;

#[test]
fn reward_matches_a_hand_computed_example_with_wrap_around_and_drops() {
    let deg = |d: f64| d.to_radians();
    // theta_z: 170, -170 (+20 across the wrap), -150 (+20), dropped frame with a wild
    // estimate, then -110 (+40 from the last estimate), and a frame with no estimate.
    let s = |held, th: Option<f64>| FrameState {
        held,
        theta_z_rad: th.map(deg),
    };
    let states = [
        s(true, Some(170.0)),
        s(true, Some(-170.0)),
        s(true, Some(-150.0)),
        s(false, Some(10.0)),
        s(true, Some(-110.0)),
        s(false, None),
    ];
    let t = reward(&states, 0.5, 0.9);
    // Counted: +20 (t=1), +20 (t=2); t=3 not held (its +160 is not counted); t=4 held:
    // wrap(-110 - 10) = -120; total 20 + 20 - 120 = -80 degrees.
    let r_rot = -80.0 / 360.0;
    let p_fall = 2.0 / 6.0;
    assert!((t.r_rot - r_rot).abs() < 1e-12, "r_rot {}", t.r_rot);
    assert!((t.p_fall - p_fall).abs() < 1e-12, "p_fall {}", t.p_fall);
    assert!((t.reward - (r_rot - 0.5 * p_fall)).abs() < 1e-12);
    assert!(!t.success);
    let unwrapped: Vec<Option<f64>> = t
        .theta_z_unwrapped_rad
        .iter()
        .map(|u| u.map(f64::to_degrees))
        .collect();
    let expect = [
        Some(0.0),
        Some(20.0),
        Some(40.0),
        Some(200.0),
        Some(80.0),
        None,
    ];
    for (u, e) in unwrapped.iter().zip(expect) {
        match (u, e) {
            (Some(a), Some(b)) => assert!((a - b).abs() < 1e-9, "{unwrapped:?}"),
            (None, None) => {}
            _ => panic!("{unwrapped:?}"),
        }
    }
    assert!((wrap(PI) - PI).abs() < 1e-15 && (wrap(-PI) - PI).abs() < 1e-15);
    // A full held turn in 10-degree steps is a success.
    let turn: Vec<FrameState> = (0..=37)
        .map(|i| s(true, Some(10.0 * f64::from(i))))
        .collect();
    let t = reward(&turn, 1.0, 0.9);
    assert!((t.r_rot - 370.0 / 360.0).abs() < 1e-9, "r_rot {}", t.r_rot);
    assert!(t.success && t.p_fall == 0.0);
}

/// Ground-truth masks from the trial's `/sim/object_mask` topic.
struct GroundTruthMasks {
    masks: Vec<Vec<bool>>,
    next: usize,
}

impl GroundTruthMasks {
    fn new(path: &Path) -> Self {
        let mut masks = Vec::new();
        for (topic, _, data) in messages(path) {
            if topic == "/sim/object_mask" {
                let m = ObjectMask::decode(&*data).unwrap();
                let n = (m.width * m.height) as usize;
                let mut v = Vec::with_capacity(n);
                for (k, run) in m.runs.iter().enumerate() {
                    v.extend(std::iter::repeat_n(k % 2 == 1, *run as usize));
                }
                masks.push(v);
            }
        }
        GroundTruthMasks { masks, next: 0 }
    }
}

impl Segmenter for GroundTruthMasks {
    fn prompt(&mut self, frame: &Frame, _points: &[[f64; 2]]) -> Result<Vec<bool>, SegmentError> {
        self.next = 0;
        self.propagate(frame)
    }
    fn propagate(&mut self, frame: &Frame) -> Result<Vec<bool>, SegmentError> {
        let m = self.masks.get(self.next).cloned();
        self.next += 1;
        m.ok_or(SegmentError {
            frame: frame.index,
            message: "no ground-truth mask".into(),
        })
    }
}

/// Successes, drops and partial spins of all five objects (rig seed 17).
fn mixed_set() -> Vec<(String, &'static str, [f64; 6], f64, f64)> {
    vec![
        (
            "s1".into(),
            "pen1",
            [-20.0, 0.0, 14.0, 0.0, 0.0, 0.0],
            0.4,
            0.0,
        ),
        (
            "s2".into(),
            "pen2",
            [-17.0, 0.0, 18.0, 0.0, 0.0, 0.0],
            0.5,
            24.0,
        ),
        (
            "s3".into(),
            "pen3",
            [-17.0, 0.0, 18.0, 0.0, 0.0, 0.0],
            0.5,
            -8.0,
        ),
        (
            "s4".into(),
            "brush",
            [-20.0, 0.0, 14.0, 0.0, 0.0, 0.0],
            0.5,
            28.0,
        ),
        (
            "d1".into(),
            "pen2",
            [-20.0, 0.0, 20.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
        ),
        (
            "d2".into(),
            "screwdriver",
            [-20.0, 0.0, 20.0, 0.0, 0.0, 0.0],
            0.1,
            -20.0,
        ),
        (
            "p1".into(),
            "pen1",
            [-12.0, 0.0, 12.0, 0.0, 0.0, 0.0],
            0.25,
            0.0,
        ),
        (
            "p2".into(),
            "screwdriver",
            [-14.0, 0.0, 20.0, 0.0, 0.0, 0.0],
            0.1,
            16.0,
        ),
    ]
}

#[test]
fn geometry_tracks_ground_truth_rotation_on_spins_drops_and_partial_spins() {
    geometry_tracks_ground_truth_rotation("ideal");
}

/// On a D435's frames, where depth sees the object 8 ms after the mask does: the seen model
/// counts only the mask's pixels the object still covers then, as the scoring does.
#[test]
fn geometry_tracks_ground_truth_rotation_on_d435_frames() {
    geometry_tracks_ground_truth_rotation("d435");
}

/// The mixed set recorded with `camera`, scored from its true masks: the held flags, the
/// rotation and the labels against the truth, and the seen model against the scoring.
fn geometry_tracks_ground_truth_rotation(camera: &str) {
    let dir = tempfile::tempdir().unwrap();
    let cands = mixed_set();
    let mut theta_errors_deg = Vec::new();
    let mut labels = (0, 0);
    let mut kinds = (0, 0, 0);
    // The camera's reward modelled from the ground truth (`softspin_sim::seen`, what the
    // ground-truth mirror optimises): its held frames and reward against the scoring's.
    let (mut seen_frames, mut seen_agree, mut seen_worst) = (0usize, 0usize, 0.0f64);
    for (id, object, s, d, g) in &cands {
        let plan = dir.path().join(format!("{id}.json"));
        write_plan(&plan, object, &[(id, *s, *d, *g)]);
        let out = dir.path().join("t");
        TestCommand::new("softspin-record")
            .args([
                "run", "--object", object, "--seed", "17", "--camera", camera,
            ])
            .arg("--plan")
            .arg(&plan)
            .arg("--out")
            .arg(&out)
            .assert_ok();
        let path = out.join(format!("{id}.mcap"));
        let trial = Trial::open(&path).unwrap();
        let frames = trial.frames().unwrap();
        assert_eq!(frames.len(), 120);
        let mut seg = GroundTruthMasks::new(&path);
        let score = score_frames(
            &frames,
            &trial.calibration,
            &[],
            &mut seg,
            &ScoreConfig::default(),
        )
        .unwrap();
        let mut truth = Vec::new();
        let mut outcome = None;
        for (topic, _, data) in messages(&path) {
            if topic == "/sim/object_state" {
                truth.push(ObjectState::decode(&*data).unwrap());
            } else if topic == "/sim/outcome" {
                outcome = Some(TrialOutcome::decode(&*data).unwrap());
            }
        }
        let outcome = outcome.unwrap();
        // r_rot sums the rotation over the frames the indicator counts (more than n points in
        // the fingertip box; checked against the truth below: every supported frame is held).
        // The truth to compare it with is the true rotation over those same frames. A pose
        // test stands in badly for the indicator once the object falls: a pen tipping off the
        // pad drops its centre out of the box while its raised end still fills it.
        // The indicator's truth comes from the true masks, back-projected independently of
        // the scoring's cloud code; with true masks the two must agree on every frame.
        let config = ScoreConfig::default();
        let gt = softspin_analysis::truth::sim_truth::read_truth(&path).unwrap();
        let held_truth: Vec<bool> = frames
            .iter()
            .map(|f| {
                gt.frames
                    .iter()
                    .find(|t| t.index == f.index)
                    .is_some_and(|t| {
                        true_points_in_box(f, &t.mask, &trial.calibration, &config.fingertip_box)
                            > config.n_points
                    })
            })
            .collect();
        for (row, &held) in score.rows.iter().zip(&held_truth) {
            assert_eq!(row.held, held, "{id} frame {}: held flag", row.frame);
        }
        let mut truth_r_rot = 0.0;
        for ((t_prev, t_now), &held) in truth
            .iter()
            .zip(truth.iter().skip(1))
            .zip(held_truth.iter().skip(1))
        {
            if held {
                truth_r_rot += (t_now.theta_z_unwrapped_rad - t_prev.theta_z_unwrapped_rad) / TAU;
            }
        }
        for (row, t) in score.rows.iter().zip(&truth) {
            if t.supported {
                assert!(
                    row.held,
                    "{id} frame {}: held in truth, {} points",
                    row.frame, row.points
                );
                let est = row.theta_z_unwrapped_rad.unwrap();
                theta_errors_deg.push((est - t.theta_z_unwrapped_rad).to_degrees().abs());
            }
        }
        let plan = softspin_schemas::plan::Plan::load(&plan).unwrap();
        let seed = softspin_recorder::record_plan::trial_seed(17, &plan, id);
        let spec = softspin_sim::objects::by_name(object).unwrap();
        let sim_camera = softspin_sim::view::SimCamera {
            model: softspin_sim::d435::CameraModel::from_flags(Some(camera), &[]).unwrap(),
            ..Default::default()
        };
        let (_, traced) =
            softspin_sim::evaluate_traced_with(&spec, &plan.candidates[0].action, seed, sim_camera)
                .unwrap();
        let seen = softspin_sim::seen::seen_reward(
            &spec,
            &traced,
            &trial.calibration,
            &Default::default(),
        );
        seen_frames += seen.held.len();
        seen_agree += seen
            .held
            .iter()
            .zip(&score.rows)
            .filter(|(m, row)| **m == row.held)
            .count();
        assert_eq!(seen.held.len(), score.rows.len(), "{id}: frames");
        seen_worst = seen_worst.max((seen.reward - score.terms.reward).abs());
        let turn_err = (score.terms.r_rot - truth_r_rot).abs();
        assert!(
            turn_err <= 0.05,
            "{id}: r_rot {} vs truth {truth_r_rot}",
            score.terms.r_rot
        );
        labels.0 += 1;
        if score.terms.success == outcome.success {
            labels.1 += 1;
        }
        if outcome.success {
            kinds.0 += 1;
        } else if outcome.dropped {
            kinds.1 += 1;
        } else {
            kinds.2 += 1;
        }
    }
    assert!(
        kinds.0 >= 2 && kinds.1 >= 1 && kinds.2 >= 1,
        "(success, drop, partial) = {kinds:?}"
    );
    assert_eq!(
        labels.0, labels.1,
        "success labels agree on {} of {}",
        labels.1, labels.0
    );
    assert!(
        seen_agree * 100 >= seen_frames * 99 && seen_worst <= 0.05,
        "the seen model's held flag agrees on {seen_agree} of {seen_frames} frames; \
         its reward is up to {seen_worst} from the scoring's"
    );
    theta_errors_deg.sort_by(f64::total_cmp);
    let median = theta_errors_deg[theta_errors_deg.len() / 2];
    let p95 = theta_errors_deg[theta_errors_deg.len() * 95 / 100];
    assert!(
        median <= 2.0 && p95 <= 5.0,
        "theta_z error median {median:.2} p95 {p95:.2} degrees"
    );
}

/// Records the mixed set into `dir/t` and returns the trial paths.
fn record_mixed_set(dir: &Path) -> Vec<PathBuf> {
    let mut paths = Vec::new();
    for (id, object, s, d, g) in &mixed_set() {
        let plan = dir.join(format!("{id}.json"));
        write_plan(&plan, object, &[(id, *s, *d, *g)]);
        let out = dir.join("t");
        record(object, &plan, &out, 17);
        paths.push(out.join(format!("{id}.mcap")));
    }
    paths
}

#[test]
fn whole_pipeline_with_the_shipped_model_matches_ground_truth() {
    use softspin_analysis::score::batch::{default_segmenters, score_all};
    use softspin_analysis::truth::scoring_accuracy::{compare, summarise};
    let dir = tempfile::tempdir().unwrap();
    let paths = record_mixed_set(dir.path());
    let config = ScoreConfig::default();
    let results = score_all(&paths, &config, None, &default_segmenters(2), 2, &|_| {}).unwrap();
    let acc: Vec<_> = paths
        .iter()
        .zip(&results)
        .map(|(p, r)| compare(p, r, &config).unwrap())
        .collect();
    let s = summarise(&acc);
    eprintln!("{s:?}");
    let (wins, drops, partial) = s.outcomes;
    assert!(wins >= 2 && drops >= 1 && partial >= 1, "{s:?}");
    assert!(s.theta_median_deg <= 2.0 && s.theta_p95_deg <= 5.0, "{s:?}");
    assert!(s.r_rot_max_error_turns <= 0.05, "{s:?}");
    assert_eq!(s.label_agreement, 1.0, "{s:?}");
}

#[test]
fn the_seen_reward_model_uses_the_scorings_default_box_points_and_lambda() {
    // The simulator repeats the analysis' defaults (it may not depend on it): a change on one
    // side must reach the other, or the ground-truth mirror optimises another reward.
    let c = ScoreConfig::default();
    let s = softspin_sim::seen::SeenScoring::default();
    assert_eq!(s.box_min_m, c.fingertip_box.min_m);
    assert_eq!(s.box_max_m, c.fingertip_box.max_m);
    assert_eq!(s.n_points, c.n_points);
    assert_eq!(s.lambda, c.lambda);
}
