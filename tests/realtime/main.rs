//! softspin's real-time tests: the real rig's code paths against emulated devices, with
//! deadlines measured in milliseconds (goals on the wire within 5 ms of the schedule, faults
//! stopped within 100 ms). They are a test binary of their own because cargo runs test binaries
//! one after another: the CPU-heavy batch tests of `integration` (scoring, campaigns, Table I)
//! never share the machine's cores with them, and within this binary they run one at a time.

// Test helpers panic on failure by design: a failed set-up step is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

// The workspace's test helpers (`TestCommand`, plans, messages), shared with `integration`.
#[allow(dead_code)]
#[path = "../integration/common.rs"]
mod common;
mod hand_rig_cli;
mod real_rig_cli;
