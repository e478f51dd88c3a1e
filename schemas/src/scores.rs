//! The column names of the scoring tables (`scores.parquet`, `frames.parquet`), the one place
//! every writer and reader takes them from: the scoring, the campaign, confirmation, Table I,
//! the Rerun views and the notebooks. Units are in the names. Python reads the same tables with
//! `polars.read_parquet`.

/// `campaign/candidate`, or the file stem when the metadata is missing.
pub const TRIAL_ID: &str = "trial_id";
/// The trial file.
pub const PATH: &str = "path";
/// Object name.
pub const OBJECT: &str = "object";
/// Campaign name.
pub const CAMPAIGN: &str = "campaign";
/// Generation index.
pub const GENERATION: &str = "generation";
/// Candidate id.
pub const CANDIDATE: &str = "candidate";
/// Servo delta `k` (0..5) of the action, degrees.
pub fn servo_delta_deg(k: usize) -> String {
    format!("s{k}_deg")
}
/// Catch delay, seconds.
pub const CATCH_DELAY_SECS: &str = "catch_delay_secs";
/// Grasp offset, millimetres.
pub const GRASP_OFFSET_MM: &str = "grasp_offset_mm";
/// `r_rot`, turns.
pub const R_ROT_TURNS: &str = "r_rot_turns";
/// `p_fall`, the fraction of frames not held.
pub const P_FALL: &str = "p_fall";
/// `r = r_rot - lambda p_fall`.
pub const REWARD: &str = "reward";
/// The success label.
pub const SUCCESS: &str = "success";
/// Frames scored.
pub const FRAME_COUNT: &str = "frame_count";
/// The frame the segmenter was prompted on, where scoring starts: the first whose markers were
/// found within the prompt window (`[markers] prompt_window_frames`), 0 for a trial whose first
/// frame shows them; null for a failed trial. Tables written before this column existed read
/// as 0.
pub const PROMPT_FRAME: &str = "prompt_frame";
/// Where and how the trial file is damaged, for a trial scored anyway (`softspin score
/// --allow-damaged`: the frames up to the first damaged record); null for an intact file.
/// Tables written before this column existed read as all null.
pub const DAMAGED: &str = "damaged";
/// Why scoring failed (null when it did not). The last column.
pub const ERROR: &str = "error";

/// Per-frame table: frame index.
pub const FRAME: &str = "frame";
/// Per-frame table: capture time, seconds from the trial start.
pub const TIME_SECS: &str = "time_secs";
/// Per-frame table: points in the fingertip box.
pub const POINTS: &str = "points";
/// Per-frame table: more than `n` points in the box.
pub const HELD: &str = "held";
/// Per-frame table: axis angle in the camera's yz plane, radians.
pub const THETA_X_RAD: &str = "theta_x_rad";
/// Per-frame table: axis angle in the camera's zx plane, radians.
pub const THETA_Y_RAD: &str = "theta_y_rad";
/// Per-frame table: axis angle in the camera's xy plane, radians.
pub const THETA_Z_RAD: &str = "theta_z_rad";
/// Per-frame table: theta_z unwrapped over the trial, radians.
pub const THETA_Z_UNWRAPPED_RAD: &str = "theta_z_unwrapped_rad";

/// The operator's answer to "success? [y/n]" after an evaluation trial on a real rig
/// (`softspin eval --confirm-by-operator`), the paper's human label beside the analysis's;
/// only in an evaluation's `scores.parquet`, after the other columns, null where unanswered.
pub const OPERATOR_SUCCESS: &str = "operator_success";
