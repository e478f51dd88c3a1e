//! The DYNAMIXEL X-series control table as this crate uses it: addresses and sizes, the model
//! numbers accepted at start-up, operating modes, hardware-error bits, and the conversion
//! between position ticks and degrees from the neutral tick.
//!
//! Every X-series servo (XL330, XC330, XL430, XC430, XM430, XH430, ...) shares these addresses
//! in Protocol 2.0 (ROBOTIS e-manual, "Control Table" of each model page).

use std::fmt;

/// One register of the control table: its address and its size in bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Register {
    /// Address of the register's first byte.
    pub address: u16,
    /// Size in bytes (1, 2 or 4, little-endian).
    pub size_bytes: u16,
    /// Human name, for messages.
    pub name: &'static str,
}

const fn reg(address: u16, size_bytes: u16, name: &'static str) -> Register {
    Register {
        address,
        size_bytes,
        name,
    }
}

/// Model number (read-only; also what ping answers).
pub const MODEL_NUMBER: Register = reg(0, 2, "model number");
/// Firmware version (read-only).
pub const FIRMWARE_VERSION: Register = reg(6, 1, "firmware version");
/// Servo id (EEPROM).
pub const ID: Register = reg(7, 1, "id");
/// Baud rate code (EEPROM).
pub const BAUD_RATE: Register = reg(8, 1, "baud rate");
/// Return delay time, 2 microseconds per unit (EEPROM; 250 = 500 us from the factory).
pub const RETURN_DELAY_TIME: Register = reg(9, 1, "return delay time");
/// Drive mode (EEPROM; bit 0 reverse direction, bit 2 time-based profile).
pub const DRIVE_MODE: Register = reg(10, 1, "drive mode");
/// Operating mode (EEPROM): see [`OperatingMode`].
pub const OPERATING_MODE: Register = reg(11, 1, "operating mode");
/// Temperature limit (EEPROM), degrees Celsius.
pub const TEMPERATURE_LIMIT: Register = reg(31, 1, "temperature limit");
/// Max voltage limit (EEPROM), 0.1 V per unit.
pub const MAX_VOLTAGE_LIMIT: Register = reg(32, 2, "max voltage limit");
/// Min voltage limit (EEPROM), 0.1 V per unit.
pub const MIN_VOLTAGE_LIMIT: Register = reg(34, 2, "min voltage limit");
/// Max position limit, ticks (EEPROM; used in position mode 3 only).
pub const MAX_POSITION_LIMIT: Register = reg(48, 4, "max position limit");
/// Min position limit, ticks (EEPROM; used in position mode 3 only).
pub const MIN_POSITION_LIMIT: Register = reg(52, 4, "min position limit");
/// Torque enable (RAM): 1 on, 0 off. EEPROM (addresses below 64) is writable only when 0.
pub const TORQUE_ENABLE: Register = reg(64, 1, "torque enable");
/// LED (RAM).
pub const LED: Register = reg(65, 1, "led");
/// Status return level (RAM): 0 ping only, 1 ping and read, 2 all instructions.
pub const STATUS_RETURN_LEVEL: Register = reg(68, 1, "status return level");
/// Hardware error status (read-only): see [`HardwareErrors`].
pub const HARDWARE_ERROR_STATUS: Register = reg(70, 1, "hardware error status");
/// Goal current (RAM).
pub const GOAL_CURRENT: Register = reg(102, 2, "goal current");
/// Goal velocity (RAM).
pub const GOAL_VELOCITY: Register = reg(104, 4, "goal velocity");
/// Profile acceleration (RAM), 214.577 rev/min^2 per unit in a velocity-based profile.
pub const PROFILE_ACCELERATION: Register = reg(108, 4, "profile acceleration");
/// Profile velocity (RAM), 0.229 rev/min per unit in a velocity-based profile.
pub const PROFILE_VELOCITY: Register = reg(112, 4, "profile velocity");
/// Goal position, ticks (RAM, signed).
pub const GOAL_POSITION: Register = reg(116, 4, "goal position");
/// Moving flag (read-only).
pub const MOVING: Register = reg(122, 1, "moving");
/// Present current (read-only, signed); on XL430/XC430 this address is present load instead.
pub const PRESENT_CURRENT: Register = reg(126, 2, "present current");
/// Present velocity (read-only, signed), 0.229 rev/min per unit.
pub const PRESENT_VELOCITY: Register = reg(128, 4, "present velocity");
/// Present position, ticks (read-only, signed).
pub const PRESENT_POSITION: Register = reg(132, 4, "present position");
/// Present input voltage (read-only), 0.1 V per unit.
pub const PRESENT_INPUT_VOLTAGE: Register = reg(144, 2, "present input voltage");
/// Present temperature (read-only), degrees Celsius.
pub const PRESENT_TEMPERATURE: Register = reg(146, 1, "present temperature");

/// First address of the RAM area; everything below is EEPROM.
pub const RAM_START: u16 = 64;

/// The span one state read covers: present current (126, 2 bytes), present velocity (128, 4)
/// and present position (132, 4), read in one Sync Read of 10 bytes.
pub const STATE_SPAN: Register = reg(126, 10, "present current..present position");

/// Position ticks per full turn on every X-series servo.
pub const TICKS_PER_TURN: f64 = 4096.0;

/// Degrees per position tick (360 / 4096).
pub const DEG_PER_TICK: f64 = 360.0 / TICKS_PER_TURN;

/// Whether an address lies in the EEPROM area (writable only with torque off).
pub fn is_eeprom(address: u16) -> bool {
    address < RAM_START
}

/// What the present-current register measures on a model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CurrentSense {
    /// Present current in milliamperes per unit.
    MilliampsPerUnit(f64),
    /// The register holds present load (0.1 % per unit): no current is measured.
    LoadOnly,
}

/// An X-series model this driver accepts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct XModel {
    /// Model number, as ping answers it.
    pub number: u16,
    /// Model name.
    pub name: &'static str,
    /// Meaning of address 126.
    pub current: CurrentSense,
}

const fn model(number: u16, name: &'static str, current: CurrentSense) -> XModel {
    XModel {
        number,
        name,
        current,
    }
}

/// The X-series models accepted at start-up. The first four are the ones the rig notes name;
/// the others are X-series servos with the same Protocol 2.0 control table (model numbers
/// and current units from the ROBOTIS e-manual model pages; not tried on hardware here).
pub const X_SERIES_MODELS: [XModel; 15] = [
    model(1200, "XL330-M288", CurrentSense::MilliampsPerUnit(1.0)),
    model(1220, "XC330-T288", CurrentSense::MilliampsPerUnit(1.0)),
    model(1060, "XL430-W250", CurrentSense::LoadOnly),
    model(1020, "XM430-W350", CurrentSense::MilliampsPerUnit(2.69)),
    model(1190, "XL330-M077", CurrentSense::MilliampsPerUnit(1.0)),
    model(1210, "XC330-T181", CurrentSense::MilliampsPerUnit(1.0)),
    model(1230, "XC330-M181", CurrentSense::MilliampsPerUnit(1.0)),
    model(1240, "XC330-M288", CurrentSense::MilliampsPerUnit(1.0)),
    model(1090, "2XL430-W250", CurrentSense::LoadOnly),
    model(1160, "2XC430-W250", CurrentSense::LoadOnly),
    model(1070, "XC430-W150", CurrentSense::LoadOnly),
    model(1080, "XC430-W240", CurrentSense::LoadOnly),
    model(1030, "XM430-W210", CurrentSense::MilliampsPerUnit(2.69)),
    model(1000, "XH430-W350", CurrentSense::MilliampsPerUnit(2.69)),
    model(1010, "XH430-W210", CurrentSense::MilliampsPerUnit(2.69)),
];

/// The accepted X-series model with this number, if any.
pub fn x_model(number: u16) -> Option<XModel> {
    X_SERIES_MODELS.iter().copied().find(|m| m.number == number)
}

/// Operating mode (address 11).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OperatingMode {
    /// 0: current control.
    Current,
    /// 1: velocity control.
    Velocity,
    /// 3: position control (the position limits 48/52 apply).
    Position,
    /// 4: extended (multi-turn) position control.
    ExtendedPosition,
    /// 5: current-based position control.
    CurrentBasedPosition,
    /// 16: PWM (voltage) control.
    Pwm,
    /// Any other value.
    Unknown(u8),
}

impl OperatingMode {
    /// Decodes the register value.
    pub fn from_raw(raw: u8) -> Self {
        match raw {
            0 => Self::Current,
            1 => Self::Velocity,
            3 => Self::Position,
            4 => Self::ExtendedPosition,
            5 => Self::CurrentBasedPosition,
            16 => Self::Pwm,
            other => Self::Unknown(other),
        }
    }

    /// Whether goal positions drive the servo (modes 3, 4, 5): the only modes the hand runs in.
    pub fn is_position_controlled(self) -> bool {
        matches!(
            self,
            Self::Position | Self::ExtendedPosition | Self::CurrentBasedPosition
        )
    }
}

impl fmt::Display for OperatingMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Current => write!(f, "current (0)"),
            Self::Velocity => write!(f, "velocity (1)"),
            Self::Position => write!(f, "position (3)"),
            Self::ExtendedPosition => write!(f, "extended position (4)"),
            Self::CurrentBasedPosition => write!(f, "current-based position (5)"),
            Self::Pwm => write!(f, "PWM (16)"),
            Self::Unknown(raw) => write!(f, "unknown ({raw})"),
        }
    }
}

/// Hardware error status bits (address 70). A servo with any bit set turns its torque off and
/// refuses torque on until it is rebooted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HardwareErrors(pub u8);

impl HardwareErrors {
    /// Bit 0: input voltage out of the configured range.
    pub const INPUT_VOLTAGE: u8 = 1 << 0;
    /// Bit 2: internal temperature above the limit.
    pub const OVERHEATING: u8 = 1 << 2;
    /// Bit 3: motor encoder malfunction.
    pub const MOTOR_ENCODER: u8 = 1 << 3;
    /// Bit 4: electrical shock on the circuit, or insufficient power.
    pub const ELECTRICAL_SHOCK: u8 = 1 << 4;
    /// Bit 5: persistent load above the maximum output.
    pub const OVERLOAD: u8 = 1 << 5;

    const NAMES: [(u8, &'static str); 5] = [
        (Self::INPUT_VOLTAGE, "input voltage error"),
        (Self::OVERHEATING, "overheating"),
        (Self::MOTOR_ENCODER, "motor encoder error"),
        (Self::ELECTRICAL_SHOCK, "electrical shock"),
        (Self::OVERLOAD, "overload"),
    ];

    /// Whether no bit is set.
    pub fn is_clear(self) -> bool {
        self.0 == 0
    }

    /// Names of the set bits (unknown bits as `bit N`).
    pub fn names(self) -> Vec<String> {
        (0..8u8)
            .filter(|bit| self.0 & (1 << bit) != 0)
            .map(|bit| {
                Self::NAMES
                    .iter()
                    .find(|(mask, _)| *mask == 1 << bit)
                    .map(|(_, name)| (*name).to_string())
                    .unwrap_or_else(|| format!("bit {bit}"))
            })
            .collect()
    }
}

impl fmt::Display for HardwareErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_clear() {
            write!(f, "none")
        } else {
            write!(f, "{} (0x{:02X})", self.names().join(", "), self.0)
        }
    }
}

/// The error number of a status packet (low 7 bits of its error byte), named.
pub fn status_error_name(error_number: u8) -> &'static str {
    match error_number {
        0 => "no error",
        1 => "result fail",
        2 => "instruction error",
        3 => "CRC error (reported by the servo)",
        4 => "data range error",
        5 => "data length error",
        6 => "data limit error",
        7 => "access error",
        _ => "unknown error",
    }
}

/// A servo's neutral tick and direction: converts angles from neutral to ticks and back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickScale {
    /// The tick the servo sits at for 0 degrees.
    pub neutral_tick: i32,
    /// +1 or -1: which way a positive angle turns the servo.
    pub direction: i32,
}

impl TickScale {
    /// The goal tick for an angle from neutral, rounded to the nearest tick.
    pub fn ticks_from_deg(self, angle_deg: f64) -> i32 {
        let delta = (angle_deg / DEG_PER_TICK).round() as i32;
        self.neutral_tick + self.direction * delta
    }

    /// The angle from neutral of a tick reading, degrees.
    pub fn deg_from_ticks(self, ticks: i32) -> f64 {
        f64::from(self.direction * (ticks - self.neutral_tick)) * DEG_PER_TICK
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_and_degrees_use_4096_per_turn_with_neutral_and_sign() {
        let plus = TickScale {
            neutral_tick: 2048,
            direction: 1,
        };
        let minus = TickScale {
            neutral_tick: 2000,
            direction: -1,
        };
        assert_eq!(plus.ticks_from_deg(0.0), 2048);
        assert_eq!(plus.ticks_from_deg(90.0), 3072);
        assert_eq!(plus.ticks_from_deg(-20.0), 2048 - 228);
        assert_eq!(minus.ticks_from_deg(90.0), 2000 - 1024);
        assert!((minus.deg_from_ticks(976) - 90.0).abs() < 1e-12);
        assert!((plus.deg_from_ticks(2048 + 4096) - 360.0).abs() < 1e-12);
    }

    #[test]
    fn hardware_error_bits_are_named() {
        let e = HardwareErrors(HardwareErrors::OVERLOAD | HardwareErrors::OVERHEATING);
        assert_eq!(e.names(), vec!["overheating", "overload"]);
        assert_eq!(e.to_string(), "overheating, overload (0x24)");
        assert_eq!(HardwareErrors(0x02).names(), vec!["bit 1"]);
        assert!(HardwareErrors(0).is_clear());
    }

    #[test]
    fn models_and_modes() {
        for n in [1200, 1220, 1060, 1020] {
            assert!(x_model(n).is_some(), "{n}");
        }
        assert!(x_model(12).is_none()); // AX-12A
        assert!(x_model(350).is_none()); // MX-28 (protocol 1 numbers)
        assert!(OperatingMode::from_raw(3).is_position_controlled());
        assert!(OperatingMode::from_raw(5).is_position_controlled());
        assert!(!OperatingMode::from_raw(1).is_position_controlled());
        assert!(is_eeprom(OPERATING_MODE.address));
        assert!(!is_eeprom(TORQUE_ENABLE.address));
    }
}
