//! Message schemas of a softspin trial.
//!
//! Every message is protobuf, written to MCAP with the `protobuf` message encoding and a schema
//! record holding [`DESCRIPTOR_SET`], so Foxglove, the Python `mcap` package and any protobuf
//! runtime decode a trial with no project code. The topic table lives in `schemas/README.md`
//! and in [`topics`].
//!
//! It is also the home of what the recorder and the offline tools must agree on bit for bit
//! and that neither owns: the action and plan formats, the camera model, the mask codec, the
//! seeded random generator, atomic writes and the Wilson interval. It depends on nothing heavy.

/// Foxglove's well-known schemas (images, calibration, poses, transforms).
#[allow(missing_docs, clippy::all)] // generated code: no docs of its own
pub mod foxglove {
    include!(concat!(env!("OUT_DIR"), "/foxglove.rs"));
}

/// softspin's own messages: servo commands and states, phases, trial metadata.
#[allow(missing_docs, clippy::all)] // generated code: no docs of its own
pub mod softspin {
    include!(concat!(env!("OUT_DIR"), "/softspin.rs"));
    /// Ground truth written by the simulated rig.
    pub mod sim {
        include!(concat!(env!("OUT_DIR"), "/softspin.sim.rs"));
    }
}

pub mod action;
pub mod atomic_file;
pub mod camera;
pub mod error_chain;
pub mod held_lock;
pub mod mask_runs;
pub mod plan;
pub mod rng;
pub mod scores;
pub mod stats;
pub mod topics;

/// Binary `google.protobuf.FileDescriptorSet` of every schema above and its imports, the
/// `data` of each MCAP schema record.
pub const DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/descriptor_set.bin"));

/// Converts nanoseconds since the epoch (or since the trial start) to a protobuf timestamp.
pub fn timestamp_from_ns(time_ns: u64) -> prost_types::Timestamp {
    prost_types::Timestamp {
        seconds: (time_ns / 1_000_000_000) as i64,
        nanos: (time_ns % 1_000_000_000) as i32,
    }
}

/// Converts a protobuf timestamp back to nanoseconds (negative times clamp to zero).
pub fn ns_from_timestamp(ts: &prost_types::Timestamp) -> u64 {
    (ts.seconds.max(0) as u64) * 1_000_000_000 + ts.nanos.max(0) as u64
}
