//! What can go wrong with the hand: start-up refusals, refused targets, and the faults the
//! watchdog stops a trial for. Every message names the servo id (or the port) and the fault.

use std::path::PathBuf;

use softspin_recorder::rig::RigError;

use crate::hand::control_table::{HardwareErrors, OperatingMode, status_error_name};

/// A fault that stops a trial: the driver has turned torque off on every servo it could reach.
#[derive(Debug, Clone, PartialEq)]
pub enum HandFault {
    /// A servo did not answer this many state reads in a row.
    Silent {
        /// Bus id.
        id: u8,
        /// Consecutive reads missed.
        reads: u32,
    },
    /// A servo's replies had a wrong CRC this many times in a row.
    CrcStreak {
        /// Bus id.
        id: u8,
        /// Consecutive bad replies.
        replies: u32,
    },
    /// A servo's status carried an error number this many times in a row.
    ErrorReplies {
        /// Bus id.
        id: u8,
        /// The error number (low 7 bits of the status error byte).
        error_number: u8,
        /// Consecutive error replies.
        replies: u32,
    },
    /// A servo raised its alert bit: a hardware error (address 70, read back when possible).
    HardwareAlert {
        /// Bus id.
        id: u8,
        /// The decoded hardware error status, when it could be read.
        errors: Option<HardwareErrors>,
    },
    /// The serial port failed (the adapter was unplugged, the emulator vanished).
    BusLost {
        /// The port.
        port: PathBuf,
        /// What the operating system said.
        message: String,
    },
}

impl HandFault {
    /// The servo the fault names, if it names one.
    pub fn servo_id(&self) -> Option<u8> {
        match self {
            HandFault::Silent { id, .. }
            | HandFault::CrcStreak { id, .. }
            | HandFault::ErrorReplies { id, .. }
            | HandFault::HardwareAlert { id, .. } => Some(*id),
            HandFault::BusLost { .. } => None,
        }
    }
}

impl std::fmt::Display for HandFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            HandFault::Silent { id, reads: 1 } => {
                write!(f, "servo {id}: no reply to a state read (silent)")
            }
            HandFault::Silent { id, reads } => {
                write!(f, "servo {id}: silent for {reads} reads in a row")
            }
            HandFault::CrcStreak { id, replies } => {
                write!(f, "servo {id}: {replies} replies in a row with a bad CRC")
            }
            HandFault::ErrorReplies {
                id,
                error_number,
                replies,
            } => write!(
                f,
                "servo {id}: {replies} replies in a row with status error {error_number} ({})",
                status_error_name(*error_number)
            ),
            HandFault::HardwareAlert { id, errors } => match errors {
                Some(e) => write!(f, "servo {id}: hardware error alert: {e}"),
                None => write!(
                    f,
                    "servo {id}: hardware error alert (hardware error status unreadable)"
                ),
            },
            HandFault::BusLost { port, message } => {
                write!(f, "bus {} lost: {message}", port.display())
            }
        }
    }
}

/// An error from the hand driver or its start-up checks.
#[derive(Debug, thiserror::Error)]
pub enum HandError {
    /// The serial port could not be opened.
    #[error("cannot open the hand's bus {} at {baud} baud: {source}", port.display())]
    Open {
        /// The port.
        port: PathBuf,
        /// Baud rate asked.
        baud: u32,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A servo did not answer an instruction, or answered with an error.
    #[error("servo {id}: {during}: {source}")]
    Transfer {
        /// Bus id.
        id: u8,
        /// What the driver was doing (`ping`, `reading operating mode`, ...).
        during: String,
        /// Underlying error.
        #[source]
        source: dynamixel2::TransferError,
    },
    /// An instruction could not be written to the port.
    #[error("bus {}: {during}: {source}", port.display())]
    Write {
        /// The port.
        port: PathBuf,
        /// What the driver was doing.
        during: String,
        /// Underlying error.
        #[source]
        source: dynamixel2::WriteError,
    },
    /// A servo's model number is not an X-series servo this driver knows.
    #[error("servo {id}: model number {model} is not an X-series servo this driver accepts")]
    NotXSeries {
        /// Bus id.
        id: u8,
        /// Model number it answered.
        model: u16,
    },
    /// A servo reports a hardware error at start-up.
    #[error(
        "servo {id}: hardware error status set: {errors} (reboot the servo after fixing the cause)"
    )]
    HardwareError {
        /// Bus id.
        id: u8,
        /// Decoded bits.
        errors: HardwareErrors,
    },
    /// A servo is not in a position-controlled operating mode (3, 4 or 5).
    #[error(
        "servo {id}: operating mode {mode}; the hand needs position (3), extended position (4) or current-based position (5)"
    )]
    OperatingMode {
        /// Bus id.
        id: u8,
        /// The mode it is in.
        mode: OperatingMode,
    },
    /// A profile was asked for in rev/min but the servo uses a time-based profile.
    #[error(
        "servo {id}: the rig file sets a profile in rev/min but drive mode {drive_mode} selects a time-based profile (bit 2)"
    )]
    TimeBasedProfile {
        /// Bus id.
        id: u8,
        /// Drive mode register.
        drive_mode: u8,
    },
    /// A servo rests outside its limits at start-up: torque on would hold it there and the
    /// first goal would jump.
    #[error(
        "servo {id}: present position {position_deg:.1} deg from neutral is outside its limits [{min_deg}, {max_deg}] deg; move it within them with torque off"
    )]
    PositionOutsideLimits {
        /// Bus id.
        id: u8,
        /// Present position, degrees from neutral.
        position_deg: f64,
        /// Lower limit, degrees.
        min_deg: f64,
        /// Upper limit, degrees.
        max_deg: f64,
    },
    /// A target beyond a servo's limits (or not a number): nothing was sent.
    #[error(
        "servo {id} (action index {index}): target {target_deg} deg is outside its limits [{min_deg}, {max_deg}] deg; nothing was sent"
    )]
    TargetOutOfLimits {
        /// Index in the action's order.
        index: usize,
        /// Bus id.
        id: u8,
        /// The refused target, degrees from neutral.
        target_deg: f64,
        /// Lower limit, degrees.
        min_deg: f64,
        /// Upper limit, degrees.
        max_deg: f64,
    },
    /// The watchdog stopped the hand (torque is off); every later call returns this too.
    #[error("{0}; torque turned off on every servo")]
    Fault(HandFault),
}

impl HandError {
    /// The watchdog fault, when this is one.
    pub fn fault(&self) -> Option<&HandFault> {
        match self {
            HandError::Fault(f) => Some(f),
            _ => None,
        }
    }
}

impl From<HandError> for RigError {
    fn from(e: HandError) -> RigError {
        let mut message = e.to_string();
        let mut source = std::error::Error::source(&e);
        while let Some(s) = source {
            let text = s.to_string();
            if !message.contains(&text) {
                message.push_str(": ");
                message.push_str(&text);
            }
            source = s.source();
        }
        RigError::Device {
            device: "hand",
            message,
            source: Some(Box::new(e)),
        }
    }
}
