//! Entity paths and timelines of the recordings `softspin viz` writes (the Python check in
//! `tests/python/check_rrd.py` reads the same names).

/// Timeline of camera frames: the frame index, from 0.
pub const FRAME: &str = "frame";
/// Timeline of everything in a trial: time from the trial's start.
pub const TIME: &str = "time";
/// Timeline of a campaign: the generation.
pub const GENERATION: &str = "generation";

/// The hand frame (`world` of `schemas/README.md`), z up.
pub const WORLD: &str = "world";
/// The camera's optical frame, placed in `world` by `/tf`.
pub const CAMERA: &str = "world/camera";
/// The pinhole; its children are in pixels.
pub const IMAGE: &str = "world/camera/image";
/// Colour frames.
pub const RGB: &str = "world/camera/image/rgb";
/// Depth frames (millimetres).
pub const DEPTH: &str = "world/camera/image/depth";
/// The segmenter's mask (class 1).
pub const MASK: &str = "world/camera/image/mask";
/// The simulator's ground-truth mask (class 2).
pub const TRUTH_MASK: &str = "world/camera/image/truth_mask";
/// The red and green markers found on the first frame (the segmenter's prompts).
pub const MARKERS: &str = "world/camera/image/markers";
/// Red and green marker pixels inside the mask, per frame (they orient the axis).
pub const MARKERS_SEEN: &str = "world/camera/image/markers_seen";
/// The simulator's marker centres.
pub const TRUTH_MARKERS: &str = "world/camera/image/truth_markers";
/// Masked points with a valid depth, metres, camera frame.
pub const SEGMENTED: &str = "world/camera/points/segmented";
/// The segmented points inside the fingertip box (the ones that are scored).
pub const KEPT: &str = "world/camera/points/kept";
/// The fingertip box.
pub const FINGERTIP_BOX: &str = "world/camera/fingertip_box";
/// The PCA axis, oriented red to green, through the kept points' centroid.
pub const AXIS: &str = "world/camera/axis";
/// The simulator's object axis.
pub const TRUTH_AXIS: &str = "world/camera/truth_axis";
/// The arm's end-effector pose (`/arm/pose`).
pub const ARM: &str = "world/arm";

/// Wrapped theta_z of the estimated axis, radians.
pub const THETA_Z: &str = "plots/theta_z_rad/estimate";
/// Unwrapped theta_z of the estimated axis, radians.
pub const THETA_Z_UNWRAPPED: &str = "plots/theta_z_unwrapped_rad/estimate";
/// Unwrapped theta_z of the simulator, radians.
pub const THETA_Z_UNWRAPPED_TRUTH: &str = "plots/theta_z_unwrapped_rad/truth";
/// Points in the fingertip box.
pub const POINTS: &str = "plots/points/kept";
/// The `n_points` threshold above which the object counts as held.
pub const POINTS_THRESHOLD: &str = "plots/points/threshold";
/// Held (1) or not (0), by the analysis.
pub const HELD: &str = "plots/held/estimate";
/// Supported by the fingers (1) or not (0), by the simulator.
pub const HELD_TRUTH: &str = "plots/held/truth";
/// The reward of the frames so far (the last value is the trial's reward).
pub const REWARD: &str = "plots/reward/running";
/// `r_rot` of the frames so far, turns.
pub const R_ROT: &str = "plots/reward/r_rot_turns";
/// `p_fall` of the frames so far.
pub const P_FALL: &str = "plots/reward/p_fall";
/// Servo goal positions (`/hand/servo_command`), degrees; one child per servo.
pub const SERVO_COMMAND: &str = "plots/servo/command";
/// Servo positions read back (`/hand/servo_state`), degrees; one child per servo.
pub const SERVO_POSITION: &str = "plots/servo/position";
/// Procedure phases (`/trial/phase`).
pub const PHASE: &str = "trial/phase";
/// What the trial is and how it scored (Markdown).
pub const SUMMARY: &str = "trial/summary";

/// Reward of every candidate, per generation.
pub const CANDIDATE_REWARDS: &str = "campaign/reward/candidates";
/// Best reward of the generation.
pub const BEST_REWARD: &str = "campaign/reward/best";
/// Mean reward of the generation.
pub const MEAN_REWARD: &str = "campaign/reward/mean";
/// Trials labelled successful in the generation.
pub const SUCCESSES: &str = "campaign/successes";
/// CMA-ES step size the generation was sampled with.
pub const SIGMA: &str = "campaign/cmaes/sigma";
/// CMA-ES mean the generation was sampled with; one child per action parameter.
pub const MEAN: &str = "campaign/cmaes/mean";
/// The campaign's settings and best action (Markdown).
pub const CAMPAIGN_SUMMARY: &str = "campaign/summary";
/// Where a live view shows the loop's phase (recording trial 4/13 of generation 3, ...).
pub const LIVE_PHASE: &str = "campaign/phase";
/// The best reward so far, per generation (live view).
pub const BEST_SO_FAR: &str = "campaign/reward/best_so_far";
