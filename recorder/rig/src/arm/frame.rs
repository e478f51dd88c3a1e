//! The xArm controller's TCP framing, shared by the client and the emulator.
//!
//! Facts from `xarm-python-sdk` 1.18.4 (`xarm/core/wrapper/uxbus_cmd_tcp.py`,
//! `xarm/core/config/x_config.py`, `xarm/x3/base.py`):
//!
//! - Request: `trans_id u16 BE | protocol u16 BE | length u16 BE (= 1 + params) | register u8 |
//!   params`. The SDK uses protocol 2 and switches to 3 after connecting to firmware >= 1.8.6;
//!   a reply carries the request's protocol back.
//! - Reply: `trans_id | protocol | length (= 2 + params) | register | state byte | params`.
//!   State byte: `0x40` the controller has an error, `0x20` a warning, `0x10` not ready to
//!   move, `0x08` invalid command.
//! - Floats are f32 little-endian (lengths in mm, angles in radians); u16 values big-endian.
//! - Heartbeat: `00 00 00 01 00 02 00 00`, no reply.
//! - Real report (port 30003): `length u32 BE (the whole frame, 87) | state (low nibble) and
//!   mode (high nibble) u8 | cmdnum u16 BE | 7 joint angles f32 (rad) | TCP pose 6 f32 (mm,
//!   rad) | 7 joint torques f32`; newer firmware appends force-sensor fields (the length says).

/// Controller registers used here (`XCONF.UxbusReg`).
pub mod reg {
    /// `GET_VERSION`: 40 bytes of ASCII.
    pub const GET_VERSION: u8 = 1;
    /// `MOTION_EN`: `[axis (8 = all), enable]`.
    pub const MOTION_EN: u8 = 11;
    /// `SET_STATE`: `[state]` (0 ready, 3 pause, 4 stop).
    pub const SET_STATE: u8 = 12;
    /// `GET_STATE`: `[state]`.
    pub const GET_STATE: u8 = 13;
    /// `GET_CMDNUM`: u16, the motion commands queued.
    pub const GET_CMDNUM: u8 = 14;
    /// `GET_ERROR`: `[error code, warning code]`.
    pub const GET_ERROR: u8 = 15;
    /// `CLEAN_ERR`: no params.
    pub const CLEAN_ERR: u8 = 16;
    /// `CLEAN_WAR`: no params.
    pub const CLEAN_WAR: u8 = 17;
    /// `SET_MODE`: `[mode]` (0 position).
    pub const SET_MODE: u8 = 19;
    /// `MOVE_LINE`: pose (6 f32), speed (mm/s), acceleration (mm/s^2), time (f32); newer
    /// firmware appends a radius and bytes.
    pub const MOVE_LINE: u8 = 21;
    /// `GET_TCP_POSE`: 6 f32.
    pub const GET_TCP_POSE: u8 = 41;
    /// `GET_JOINT_POS`: 7 f32.
    pub const GET_JOINT_POS: u8 = 42;
}

/// The protocol identifier of the SDK's private Modbus-TCP-like protocol.
pub const PROTOCOL_PRIVATE: u16 = 2;
/// The heartbeat the SDK sends every second (`socket_port.py`); the controller does not reply.
pub const HEARTBEAT: [u8; 8] = [0, 0, 0, 1, 0, 2, 0, 0];
/// State byte bit: the controller has an error.
pub const STATE_BIT_ERROR: u8 = 0x40;
/// State byte bit: the controller has a warning.
pub const STATE_BIT_WARNING: u8 = 0x20;
/// State byte bit: not ready to move.
pub const STATE_BIT_NOT_READY: u8 = 0x10;
/// State byte bit: invalid command.
pub const STATE_BIT_INVALID: u8 = 0x08;
/// Size of a real report frame without the force-sensor fields.
pub const REAL_REPORT_LEN: usize = 87;

/// A request frame: header and params.
pub fn encode_request(trans_id: u16, protocol: u16, register: u8, params: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(7 + params.len());
    out.extend_from_slice(&trans_id.to_be_bytes());
    out.extend_from_slice(&protocol.to_be_bytes());
    let length = u16::try_from(1 + params.len()).unwrap_or(u16::MAX);
    out.extend_from_slice(&length.to_be_bytes());
    out.push(register);
    out.extend_from_slice(params);
    out
}

/// A reply frame: header, state byte and params.
pub fn encode_reply(
    trans_id: u16,
    protocol: u16,
    register: u8,
    state: u8,
    params: &[u8],
) -> Vec<u8> {
    let mut out = Vec::with_capacity(8 + params.len());
    out.extend_from_slice(&trans_id.to_be_bytes());
    out.extend_from_slice(&protocol.to_be_bytes());
    let length = u16::try_from(2 + params.len()).unwrap_or(u16::MAX);
    out.extend_from_slice(&length.to_be_bytes());
    out.push(register);
    out.push(state);
    out.extend_from_slice(params);
    out
}

/// The six-byte header every frame on the command port starts with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// Transaction id (0 for heartbeats).
    pub trans_id: u16,
    /// Protocol identifier.
    pub protocol: u16,
    /// Bytes after the header.
    pub length: u16,
}

impl Header {
    /// Parses the first six bytes.
    pub fn parse(bytes: [u8; 6]) -> Self {
        Self {
            trans_id: u16::from_be_bytes([bytes[0], bytes[1]]),
            protocol: u16::from_be_bytes([bytes[2], bytes[3]]),
            length: u16::from_be_bytes([bytes[4], bytes[5]]),
        }
    }
}

/// f32 little-endian bytes of each value.
pub fn f32s_to_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// The f32 little-endian values in `bytes` (a trailing partial value is ignored).
pub fn bytes_to_f32s(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// One frame of the real report stream (port 30003), in the wire's units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealReport {
    /// Controller state (1 moving, 2 sleeping, 3 paused, 4 stopped, 0 ready).
    pub state: u8,
    /// Controller mode (0 position).
    pub mode: u8,
    /// Motion commands queued.
    pub cmdnum: u16,
    /// Joint angles, radians.
    pub joints_rad: [f32; 7],
    /// TCP pose: x, y, z in mm, roll, pitch, yaw in radians.
    pub pose_mm_rad: [f32; 6],
    /// Estimated joint torques.
    pub torques: [f32; 7],
}

impl RealReport {
    /// The 87-byte frame.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(REAL_REPORT_LEN);
        out.extend_from_slice(&(REAL_REPORT_LEN as u32).to_be_bytes());
        out.push((self.state & 0x0F) | (self.mode << 4));
        out.extend_from_slice(&self.cmdnum.to_be_bytes());
        out.extend_from_slice(&f32s_to_bytes(&self.joints_rad));
        out.extend_from_slice(&f32s_to_bytes(&self.pose_mm_rad));
        out.extend_from_slice(&f32s_to_bytes(&self.torques));
        out
    }

    /// Parses a whole frame (length prefix included); `None` if shorter than 87 bytes.
    pub fn parse(frame: &[u8]) -> Option<Self> {
        if frame.len() < REAL_REPORT_LEN {
            return None;
        }
        let floats = bytes_to_f32s(&frame[7..REAL_REPORT_LEN]);
        let mut joints_rad = [0.0; 7];
        let mut pose_mm_rad = [0.0; 6];
        let mut torques = [0.0; 7];
        joints_rad.copy_from_slice(&floats[0..7]);
        pose_mm_rad.copy_from_slice(&floats[7..13]);
        torques.copy_from_slice(&floats[13..20]);
        Some(Self {
            state: frame[4] & 0x0F,
            mode: frame[4] >> 4,
            cmdnum: u16::from_be_bytes([frame[5], frame[6]]),
            joints_rad,
            pose_mm_rad,
            torques,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_and_report_layouts() {
        assert_eq!(
            encode_request(7, 2, reg::SET_STATE, &[4]),
            vec![0, 7, 0, 2, 0, 2, 12, 4]
        );
        let r = RealReport {
            state: 2,
            mode: 0,
            cmdnum: 3,
            joints_rad: [0.1; 7],
            pose_mm_rad: [300.0, 0.0, 200.0, 3.0, 0.0, 0.0],
            torques: [0.0; 7],
        };
        let bytes = r.encode();
        assert_eq!(bytes.len(), 87);
        assert_eq!(RealReport::parse(&bytes), Some(r));
    }
}
