//! The closed loop above the recorder and the analysis: running a campaign on a rig (record,
//! score, step, confirm), evaluating an action, regenerating the paper's Table I, and the
//! fresh traces the report needs, and re-encoding trials' frames (`softspin convert`). The only library that links both the simulator and the
//! offline analysis.

pub mod campaign_loop;
pub mod convert;
pub mod evaluate;
pub mod report_inputs;
pub mod rig_recorder;
pub mod seen_trials;
pub mod table1;
