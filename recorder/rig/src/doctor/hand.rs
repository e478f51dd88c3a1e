//! `softspin-record doctor` for the hand: reads what the rig file names without moving
//! anything (only pings and reads go on the wire) and says what is wrong, servo by servo.

use std::path::PathBuf;

use dynamixel2::{InvalidMessage, ReadError, TransferError};

use crate::hand::control_table::{self as ct, HardwareErrors, OperatingMode};
use crate::rig_file::{HandConfig, ServoConfig};

/// What the doctor found on one servo. Fields are `None` where the servo did not answer.
#[derive(Debug, Clone, PartialEq)]
pub struct ServoHealth {
    /// The servo as the rig file describes it.
    pub servo: ServoConfig,
    /// Model number, when ping answered.
    pub model_number: Option<u16>,
    /// Model name, when it is an accepted X-series model.
    pub model_name: Option<&'static str>,
    /// Firmware version.
    pub firmware: Option<u8>,
    /// Operating mode.
    pub operating_mode: Option<OperatingMode>,
    /// Torque enable.
    pub torque_on: Option<bool>,
    /// Present position, degrees from neutral (direction applied).
    pub position_deg: Option<f64>,
    /// Present temperature, degrees Celsius.
    pub temperature_c: Option<u8>,
    /// The servo's own temperature limit (31), degrees Celsius.
    pub temperature_limit_c: Option<u8>,
    /// Present input voltage, volts.
    pub input_voltage_v: Option<f64>,
    /// The servo's own voltage limits (34 min, 32 max), volts.
    pub voltage_limits_v: Option<(f64, f64)>,
    /// Hardware error status.
    pub hardware_errors: Option<HardwareErrors>,
    /// Whether any reply carried the alert bit.
    pub alert: bool,
    /// Communication problems seen (no reply, bad CRC, status errors), first per register.
    pub comm_problems: Vec<String>,
}

/// The doctor's findings for the whole hand.
#[derive(Debug, Clone, PartialEq)]
pub struct HandReport {
    /// The port checked.
    pub port: PathBuf,
    /// Baud rate used.
    pub baud: u32,
    /// Why the port could not be opened, if it could not.
    pub port_error: Option<String>,
    /// One entry per servo, in the action's order (empty when the port did not open).
    pub servos: Vec<ServoHealth>,
}

fn describe(e: &TransferError) -> String {
    match e {
        TransferError::ReadError(ReadError::Io(io))
            if io.kind() == std::io::ErrorKind::TimedOut =>
        {
            "no reply".into()
        }
        TransferError::ReadError(ReadError::InvalidMessage(InvalidMessage::InvalidChecksum(_))) => {
            "reply with a bad CRC".into()
        }
        TransferError::ReadError(ReadError::MotorError(m)) => format!(
            "status error {} ({}){}",
            m.error_number(),
            ct::status_error_name(m.error_number()),
            if m.alert() { " with the alert bit" } else { "" }
        ),
        other => other.to_string(),
    }
}

/// Checks every servo of `config` without moving anything.
pub fn check(config: &HandConfig) -> HandReport {
    let mut report = HandReport {
        port: config.port.clone(),
        baud: config.baud,
        port_error: None,
        servos: Vec::new(),
    };
    let mut bus = match dynamixel2::Bus::open(&config.port, config.baud) {
        Ok(bus) => bus,
        Err(e) => {
            report.port_error = Some(e.to_string());
            return report;
        }
    };
    for servo in &config.servos {
        report.servos.push(check_servo(&mut bus, servo));
    }
    report
}

fn check_servo(bus: &mut dynamixel2::Bus<Vec<u8>, Vec<u8>>, servo: &ServoConfig) -> ServoHealth {
    let mut h = ServoHealth {
        servo: *servo,
        model_number: None,
        model_name: None,
        firmware: None,
        operating_mode: None,
        torque_on: None,
        position_deg: None,
        temperature_c: None,
        temperature_limit_c: None,
        input_voltage_v: None,
        voltage_limits_v: None,
        hardware_errors: None,
        alert: false,
        comm_problems: Vec::new(),
    };
    let id = servo.id;
    match bus.ping(id) {
        Ok(r) => {
            h.alert |= r.alert;
            h.model_number = Some(r.data.model);
            h.model_name = ct::x_model(r.data.model).map(|m| m.name);
            h.firmware = Some(r.data.firmware);
        }
        Err(e) => {
            h.comm_problems.push(format!("ping: {}", describe(&e)));
            return h;
        }
    }
    let note = |what: &str, e: TransferError, h: &mut ServoHealth| {
        if let TransferError::ReadError(ReadError::MotorError(m)) = &e {
            h.alert |= m.alert();
        }
        h.comm_problems.push(format!("{what}: {}", describe(&e)));
    };
    macro_rules! read {
        ($method:ident, $reg:expr) => {
            match bus.$method(id, $reg.address) {
                Ok(r) => {
                    h.alert |= r.alert;
                    Some(r.data)
                }
                Err(e) => {
                    note($reg.name, e, &mut h);
                    None
                }
            }
        };
    }
    h.hardware_errors = read!(read_u8, ct::HARDWARE_ERROR_STATUS).map(HardwareErrors);
    h.operating_mode = read!(read_u8, ct::OPERATING_MODE).map(OperatingMode::from_raw);
    h.torque_on = read!(read_u8, ct::TORQUE_ENABLE).map(|t| t != 0);
    h.position_deg = read!(read_u32, ct::PRESENT_POSITION)
        .map(|ticks| servo.scale().deg_from_ticks(ticks as i32));
    h.temperature_c = read!(read_u8, ct::PRESENT_TEMPERATURE);
    h.temperature_limit_c = read!(read_u8, ct::TEMPERATURE_LIMIT);
    h.input_voltage_v = read!(read_u16, ct::PRESENT_INPUT_VOLTAGE).map(|v| f64::from(v) / 10.0);
    let max_v = read!(read_u16, ct::MAX_VOLTAGE_LIMIT);
    let min_v = read!(read_u16, ct::MIN_VOLTAGE_LIMIT);
    if let (Some(lo), Some(hi)) = (min_v, max_v) {
        h.voltage_limits_v = Some((f64::from(lo) / 10.0, f64::from(hi) / 10.0));
    }
    h
}

fn opt<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map_or_else(|| "?".into(), |v| v.to_string())
}

impl ServoHealth {
    /// The problems of this servo, each naming it.
    pub fn problems(&self) -> Vec<String> {
        let id = self.servo.id;
        let mut out: Vec<String> = self
            .comm_problems
            .iter()
            .map(|p| format!("servo {id}: {p}"))
            .collect();
        if let Some(model) = self.model_number
            && self.model_name.is_none()
        {
            out.push(format!(
                "servo {id}: model number {model} is not an accepted X-series servo"
            ));
        }
        if let Some(errors) = self.hardware_errors.filter(|e| !e.is_clear()) {
            out.push(format!("servo {id}: hardware error: {errors}"));
        } else if self.alert {
            out.push(format!("servo {id}: alert bit set in its status"));
        }
        if let Some(mode) = self.operating_mode.filter(|m| !m.is_position_controlled()) {
            out.push(format!(
                "servo {id}: operating mode {mode}; the hand needs 3, 4 or 5"
            ));
        }
        if let Some(p) = self.position_deg
            && (p < self.servo.min_deg - ct::DEG_PER_TICK
                || p > self.servo.max_deg + ct::DEG_PER_TICK)
        {
            out.push(format!(
                "servo {id}: position {p:.1} deg is outside its limits [{}, {}] deg",
                self.servo.min_deg, self.servo.max_deg
            ));
        }
        if let (Some(t), Some(limit)) = (self.temperature_c, self.temperature_limit_c)
            && t >= limit
        {
            out.push(format!(
                "servo {id}: temperature {t} C at or above its limit {limit} C"
            ));
        }
        if let (Some(v), Some((lo, hi))) = (self.input_voltage_v, self.voltage_limits_v)
            && (v < lo || v > hi)
        {
            out.push(format!(
                "servo {id}: input voltage {v:.1} V outside its limits [{lo:.1}, {hi:.1}] V"
            ));
        }
        out
    }

    /// One line for this servo.
    pub fn line(&self) -> String {
        let id = self.servo.id;
        if self.model_number.is_none() {
            return format!("servo {id}: no answer to ping");
        }
        let model = match (self.model_name, self.model_number) {
            (Some(name), Some(n)) => format!("{name} ({n})"),
            (None, Some(n)) => format!("unknown model {n}"),
            _ => "?".into(),
        };
        let torque = match self.torque_on {
            Some(true) => "on",
            Some(false) => "off",
            None => "?",
        };
        format!(
            "servo {id}: ping ok, {model}, firmware {}, mode {}, torque {torque}, position {} deg, {} C, {} V, hardware errors {}",
            opt(self.firmware),
            opt(self.operating_mode),
            self.position_deg
                .map_or_else(|| "?".into(), |p| format!("{p:+.1}")),
            opt(self.temperature_c),
            self.input_voltage_v
                .map_or_else(|| "?".into(), |v| format!("{v:.1}")),
            opt(self.hardware_errors),
        )
    }
}

impl HandReport {
    /// One line per servo (or one line saying the port did not open).
    pub fn lines(&self) -> Vec<String> {
        match &self.port_error {
            Some(e) => vec![format!(
                "hand bus {} at {} baud: cannot open: {e}",
                self.port.display(),
                self.baud
            )],
            None => self.servos.iter().map(ServoHealth::line).collect(),
        }
    }

    /// Every problem, each naming its servo (or the port); empty when healthy.
    pub fn problems(&self) -> Vec<String> {
        match &self.port_error {
            Some(e) => vec![format!(
                "hand bus {}: cannot open: {e}",
                self.port.display()
            )],
            None => self.servos.iter().flat_map(ServoHealth::problems).collect(),
        }
    }

    /// Whether nothing is wrong.
    pub fn healthy(&self) -> bool {
        self.problems().is_empty()
    }
}
