//! Topic names and the fully qualified schema name each one carries.

/// A topic of a trial file and its protobuf message type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topic {
    /// MCAP channel topic.
    pub name: &'static str,
    /// Fully qualified protobuf message name (the MCAP schema name).
    pub schema: &'static str,
}

/// Colour frames, `rgb8`, 640x480, frame `camera_color_optical_frame`.
pub const COLOR: Topic = Topic {
    name: "/camera/color/image_raw",
    schema: "foxglove.RawImage",
};
/// Depth frames aligned to colour, `16UC1`, millimetres, 0 = invalid.
pub const DEPTH: Topic = Topic {
    name: "/camera/depth/image_raw",
    schema: "foxglove.RawImage",
};
/// Pinhole calibration of the (aligned) colour and depth images.
pub const CALIBRATION: Topic = Topic {
    name: "/camera/calibration",
    schema: "foxglove.CameraCalibration",
};
/// Static and arm transforms (`world` -> `camera_color_optical_frame`, `world` -> `hand`).
pub const TF: Topic = Topic {
    name: "/tf",
    schema: "foxglove.FrameTransform",
};
/// The arm's end-effector (hand base) pose in `world`, metres.
pub const ARM_POSE: Topic = Topic {
    name: "/arm/pose",
    schema: "foxglove.PoseInFrame",
};
/// Servo goal positions sent to the hand, degrees.
pub const SERVO_COMMAND: Topic = Topic {
    name: "/hand/servo_command",
    schema: "softspin.ServoCommand",
};
/// Servo positions and currents read back from the hand.
pub const SERVO_STATE: Topic = Topic {
    name: "/hand/servo_state",
    schema: "softspin.ServoState",
};
/// Procedure phase changes.
pub const PHASE: Topic = Topic {
    name: "/trial/phase",
    schema: "softspin.PhaseEvent",
};
/// Trial metadata (object, campaign, action, seed...); the last message is the complete one.
pub const METADATA: Topic = Topic {
    name: "/trial/metadata",
    schema: "softspin.TrialMetadata",
};
/// Simulator ground truth: the object's pose each frame.
pub const SIM_OBJECT_STATE: Topic = Topic {
    name: "/sim/object_state",
    schema: "softspin.sim.ObjectState",
};
/// Simulator ground truth: the object's pixel mask each frame.
pub const SIM_OBJECT_MASK: Topic = Topic {
    name: "/sim/object_mask",
    schema: "softspin.sim.ObjectMask",
};
/// Simulator ground truth: how the trial ended.
pub const SIM_OUTCOME: Topic = Topic {
    name: "/sim/outcome",
    schema: "softspin.sim.TrialOutcome",
};

/// Every topic a recorder may write, in a fixed order.
pub const ALL: [Topic; 12] = [
    COLOR,
    DEPTH,
    CALIBRATION,
    TF,
    ARM_POSE,
    SERVO_COMMAND,
    SERVO_STATE,
    PHASE,
    METADATA,
    SIM_OBJECT_STATE,
    SIM_OBJECT_MASK,
    SIM_OUTCOME,
];

/// The schema of colour and depth frames in a compressed trial (`softspin-record run --images
/// png|jpeg`): the same topics as [`COLOR`] and [`DEPTH`], `format` `png` (depth: 16-bit
/// greyscale, millimetres, lossless; colour: 8-bit RGB) or `jpeg` (colour only).
pub const COMPRESSED_IMAGE_SCHEMA: &str = "foxglove.CompressedImage";
