//! The contract between the learning loop and a real rig's recorder it starts as a child
//! process (`softspin-record run --rig RIG.toml`): the two names both sides must agree on.

/// The environment variable through which `softspin campaign`, `eval` and `table1` tell the
/// recorder they start which process to die with (their own pid).
pub const PARENT_PID_ENV: &str = "SOFTSPIN_PARENT_PID";

/// The lock a real rig's recorder holds in its trials folder while it runs; the loop waits on
/// it before starting another recorder there.
pub const RECORDER_LOCK: &str = ".recorder.lock";
