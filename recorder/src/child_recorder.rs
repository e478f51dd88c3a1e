//! The contract between the learning loop and a real rig's recorder it starts as a child
//! process (`softspin-record run --rig RIG.toml`): the names both sides must agree on.

/// The environment variable through which `softspin campaign`, `eval` and `table1` tell the
/// recorder they start which process to die with (their own pid).
pub const PARENT_PID_ENV: &str = "SOFTSPIN_PARENT_PID";

/// The lock a real rig's recorder holds in its trials folder while it runs; the loop waits on
/// it before starting another recorder there.
pub const RECORDER_LOCK: &str = ".recorder.lock";

/// The journal, in a trials folder, of the faults a recorder could not write into its own
/// trial because it was killed by a signal no process can catch (SIGKILL, the OOM killer): the
/// loop that started it writes them. One JSON object per line: `trial`, `file` (the `.partial`
/// as it was then; the next run sets it aside as `NAME.mcap.attempt-N.partial`), `fault`,
/// `unix_time_s`.
pub const FAULT_JOURNAL: &str = "faults.jsonl";
