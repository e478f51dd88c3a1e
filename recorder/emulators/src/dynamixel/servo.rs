//! One emulated X-series servo: its control table, its motion towards the goal, and how it
//! answers each instruction.

use std::time::Instant;

use softspin_rig::hand::control_table as ct;

/// Size of the emulated control table, bytes (addresses 0..=227 of the X-series table; the
/// indirect-data area above is not emulated).
pub const TABLE_BYTES: usize = 228;

/// A fault injected into one servo.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// The servo answers nothing (a cut cable, a wrong id).
    Silent,
    /// Every status packet carries this error number (low 7 bits; e.g. 1 = result fail). Reads
    /// still carry their data, so clients that index into the reply do not break.
    ErrorByte(u8),
    /// The servo's replies have a wrong CRC (noise on the bus).
    CorruptCrc,
}

/// What an emulated servo looks like when the bus starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoSpec {
    /// Bus id.
    pub id: u8,
    /// Model number (ping and address 0).
    pub model_number: u16,
    /// Firmware version (ping and address 6).
    pub firmware: u8,
    /// Operating mode (address 11).
    pub operating_mode: u8,
    /// Present position at start, ticks.
    pub position_ticks: i32,
    /// Present temperature, degrees Celsius.
    pub temperature_c: u8,
    /// Present input voltage, volts.
    pub input_voltage_v: f64,
    /// Return delay time register (2 microseconds per unit; 250 from the factory).
    pub return_delay_raw: u8,
    /// Present current while holding a goal away from rest, milliamperes per tick of error.
    pub current_ma_per_tick: f64,
    /// Present current units of the model, mA per unit (1 on XL330/XC330, 2.69 on XM430).
    pub current_unit_ma: f64,
}

impl ServoSpec {
    /// An XL330-M288 (model 1200, firmware 46) at the neutral tick 2048, in position mode, at
    /// 30 degrees C and 5.0 V, factory return delay (500 us).
    pub fn xl330(id: u8) -> Self {
        ServoSpec {
            id,
            model_number: 1200,
            firmware: 46,
            operating_mode: 3,
            position_ticks: 2048,
            temperature_c: 30,
            input_voltage_v: 5.0,
            return_delay_raw: 250,
            current_ma_per_tick: 0.5,
            current_unit_ma: 1.0,
        }
    }
}

/// What a servo did with an instruction addressed to it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reply {
    /// Error byte (alert bit included).
    pub error: u8,
    /// Parameters of the status packet.
    pub params: Vec<u8>,
}

/// One emulated servo.
#[derive(Debug, Clone)]
pub struct EmulatedServo {
    table: [u8; TABLE_BYTES],
    /// Present position, ticks, as a real number (the table holds it rounded).
    position: f64,
    last_update: Instant,
    speed_ticks_per_s: f64,
    current_ma_per_tick: f64,
    current_unit_ma: f64,
    /// The injected fault, if any.
    pub fault: Option<Fault>,
}

impl EmulatedServo {
    /// A servo as `spec` describes it, moving towards its goal at `speed_ticks_per_s`.
    pub fn new(spec: &ServoSpec, speed_ticks_per_s: f64, now: Instant) -> Self {
        let mut servo = EmulatedServo {
            table: [0; TABLE_BYTES],
            position: f64::from(spec.position_ticks),
            last_update: now,
            speed_ticks_per_s,
            current_ma_per_tick: spec.current_ma_per_tick,
            current_unit_ma: spec.current_unit_ma,
            fault: None,
        };
        servo.put(ct::MODEL_NUMBER, i64::from(spec.model_number));
        servo.put(ct::FIRMWARE_VERSION, i64::from(spec.firmware));
        servo.put(ct::ID, i64::from(spec.id));
        servo.put(ct::BAUD_RATE, 1); // 57600
        servo.put(ct::RETURN_DELAY_TIME, i64::from(spec.return_delay_raw));
        servo.put(ct::OPERATING_MODE, i64::from(spec.operating_mode));
        // XL330 factory limits: 70 C, 3.5..7.0 V.
        servo.put(ct::TEMPERATURE_LIMIT, 70);
        servo.put(ct::MAX_VOLTAGE_LIMIT, 70);
        servo.put(ct::MIN_VOLTAGE_LIMIT, 35);
        servo.put(ct::MAX_POSITION_LIMIT, 4095);
        servo.put(ct::MIN_POSITION_LIMIT, 0);
        servo.put(ct::STATUS_RETURN_LEVEL, 2);
        servo.put(ct::GOAL_POSITION, i64::from(spec.position_ticks));
        servo.put(ct::PRESENT_POSITION, i64::from(spec.position_ticks));
        servo.put(
            ct::PRESENT_INPUT_VOLTAGE,
            (spec.input_voltage_v * 10.0).round() as i64,
        );
        servo.put(ct::PRESENT_TEMPERATURE, i64::from(spec.temperature_c));
        servo
    }

    /// Writes a register's value (little-endian) without any access check: for test set-up.
    pub fn put(&mut self, register: ct::Register, value: i64) {
        let bytes = value.to_le_bytes();
        let a = usize::from(register.address);
        let n = usize::from(register.size_bytes);
        self.table[a..a + n].copy_from_slice(&bytes[..n]);
        if register == ct::PRESENT_POSITION {
            self.position = value as f64;
        }
    }

    /// A register's value, sign-extended when it is a signed register of 2 or 4 bytes.
    pub fn get(&self, register: ct::Register) -> i64 {
        let a = usize::from(register.address);
        match register.size_bytes {
            1 => i64::from(self.table[a]),
            2 => i64::from(i16::from_le_bytes([self.table[a], self.table[a + 1]])),
            _ => i64::from(i32::from_le_bytes([
                self.table[a],
                self.table[a + 1],
                self.table[a + 2],
                self.table[a + 3],
            ])),
        }
    }

    /// Raw bytes of the table (after bringing the motion up to `now`).
    pub fn bytes(&mut self, address: u16, length: u16, now: Instant) -> Option<Vec<u8>> {
        self.advance(now);
        let a = usize::from(address);
        let end = a + usize::from(length);
        (end <= TABLE_BYTES).then(|| self.table[a..end].to_vec())
    }

    /// Whether torque is on.
    pub fn torque_on(&self) -> bool {
        self.table[usize::from(ct::TORQUE_ENABLE.address)] != 0
    }

    /// The hardware error status.
    pub fn hardware_errors(&self) -> ct::HardwareErrors {
        ct::HardwareErrors(self.table[usize::from(ct::HARDWARE_ERROR_STATUS.address)])
    }

    /// Sets hardware error bits: torque goes off and every status carries the alert bit, as
    /// on the real servo, until a reboot.
    pub fn raise_hardware_error(&mut self, bits: u8, now: Instant) {
        self.advance(now);
        self.table[usize::from(ct::HARDWARE_ERROR_STATUS.address)] |= bits;
        self.table[usize::from(ct::TORQUE_ENABLE.address)] = 0;
    }

    /// Present position, ticks, brought up to `now`.
    pub fn position_ticks(&mut self, now: Instant) -> i32 {
        self.advance(now);
        self.get(ct::PRESENT_POSITION) as i32
    }

    /// Status return level: 0 answers ping only, 1 ping and read, 2 everything.
    pub fn answers(&self, instruction: u8) -> bool {
        let level = self.table[usize::from(ct::STATUS_RETURN_LEVEL.address)];
        match instruction {
            0x01 => true,
            0x02 | 0x82 | 0x92 => level >= 1,
            _ => level >= 2,
        }
    }

    /// Return delay before this servo's status, microseconds.
    pub fn return_delay_us(&self) -> u64 {
        2 * u64::from(self.table[usize::from(ct::RETURN_DELAY_TIME.address)])
    }

    fn status_error(&self, error_number: u8) -> u8 {
        let injected = match self.fault {
            Some(Fault::ErrorByte(e)) if error_number == 0 => e & 0x7F,
            _ => error_number,
        };
        let alert = if self.hardware_errors().is_clear() {
            0
        } else {
            0x80
        };
        injected | alert
    }

    /// Moves the present position towards the goal at the configured speed (torque on only),
    /// and updates velocity, moving and current to match.
    fn advance(&mut self, now: Instant) {
        let dt = now
            .saturating_duration_since(self.last_update)
            .as_secs_f64();
        self.last_update = now;
        let goal = self.get(ct::GOAL_POSITION) as f64;
        let (velocity, error) = if self.torque_on() {
            let before = self.position;
            let step = self.speed_ticks_per_s * dt;
            let gap = goal - self.position;
            self.position = if gap.abs() <= step {
                goal
            } else {
                self.position + step * gap.signum()
            };
            let v = if dt > 0.0 {
                (self.position - before) / dt
            } else {
                0.0
            };
            (v, goal - self.position)
        } else {
            (0.0, 0.0)
        };
        let a = usize::from(ct::PRESENT_POSITION.address);
        self.table[a..a + 4].copy_from_slice(&(self.position.round() as i32).to_le_bytes());
        // 0.229 rev/min per unit; ticks/s * 60 / 4096 = rev/min.
        let velocity_raw = (velocity * 60.0 / ct::TICKS_PER_TURN / 0.229).round() as i32;
        let a = usize::from(ct::PRESENT_VELOCITY.address);
        self.table[a..a + 4].copy_from_slice(&velocity_raw.to_le_bytes());
        self.table[usize::from(ct::MOVING.address)] = u8::from(velocity != 0.0);
        let current_ma = (error * self.current_ma_per_tick).clamp(-1000.0, 1000.0);
        let current_raw = (current_ma / self.current_unit_ma).round() as i16;
        let a = usize::from(ct::PRESENT_CURRENT.address);
        self.table[a..a + 2].copy_from_slice(&current_raw.to_le_bytes());
    }

    /// Answers a ping: model number and firmware.
    pub fn ping(&self) -> Reply {
        let mut params = self.table[0..2].to_vec();
        params.push(self.table[usize::from(ct::FIRMWARE_VERSION.address)]);
        Reply {
            error: self.status_error(0),
            params,
        }
    }

    /// Answers a read of `length` bytes from `address`.
    pub fn read(&mut self, address: u16, length: u16, now: Instant) -> Reply {
        match self.bytes(address, length, now) {
            Some(params) => Reply {
                error: self.status_error(0),
                params,
            },
            None => Reply {
                error: self.status_error(7),
                params: Vec::new(),
            },
        }
    }

    /// Applies a write of `data` at `address`, with the access rules of the real servo:
    /// read-only areas and, while torque is on, the EEPROM area are refused with the access
    /// error (7); torque on is refused while a hardware error is set; in position mode (3) a
    /// goal outside the position limits is refused with the data limit error (6).
    pub fn write(&mut self, address: u16, data: &[u8], now: Instant) -> Reply {
        self.advance(now);
        let a = usize::from(address);
        let end = a + data.len();
        let writable =
            |x: usize| (7..=63).contains(&x) || (64..=68).contains(&x) || (76..=119).contains(&x);
        if data.is_empty() || end > TABLE_BYTES || !(a..end).all(writable) {
            return self.error_reply(7);
        }
        if ct::is_eeprom(address) && self.torque_on() {
            return self.error_reply(7);
        }
        let torque_addr = usize::from(ct::TORQUE_ENABLE.address);
        let mut staged = self.table;
        staged[a..end].copy_from_slice(data);
        if (a..end).contains(&torque_addr)
            && staged[torque_addr] != 0
            && !self.hardware_errors().is_clear()
        {
            // The servo keeps torque off until it is rebooted.
            staged[torque_addr] = 0;
        }
        let goal_addr = usize::from(ct::GOAL_POSITION.address);
        if a < goal_addr + 4 && end > goal_addr && self.get(ct::OPERATING_MODE) == 3 {
            let goal = i64::from(i32::from_le_bytes([
                staged[goal_addr],
                staged[goal_addr + 1],
                staged[goal_addr + 2],
                staged[goal_addr + 3],
            ]));
            let lo = self.get(ct::MIN_POSITION_LIMIT);
            let hi = self.get(ct::MAX_POSITION_LIMIT);
            if goal < lo || goal > hi {
                return self.error_reply(6);
            }
        }
        self.table = staged;
        Reply {
            error: self.status_error(0),
            params: Vec::new(),
        }
    }

    fn error_reply(&self, error_number: u8) -> Reply {
        Reply {
            error: self.status_error(error_number),
            params: Vec::new(),
        }
    }

    /// Reboots: hardware errors cleared, torque off, goal set to the present position.
    pub fn reboot(&mut self, now: Instant) {
        self.advance(now);
        self.table[usize::from(ct::HARDWARE_ERROR_STATUS.address)] = 0;
        self.table[usize::from(ct::TORQUE_ENABLE.address)] = 0;
        let present = self.get(ct::PRESENT_POSITION);
        self.put(ct::GOAL_POSITION, present);
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;

    #[test]
    fn moves_towards_the_goal_at_the_configured_speed_with_torque_on() {
        let t0 = Instant::now();
        let mut s = EmulatedServo::new(&ServoSpec::xl330(1), 1000.0, t0);
        assert_eq!(s.write(116, &2148i32.to_le_bytes(), t0).error, 0);
        assert_eq!(s.position_ticks(t0 + Duration::from_millis(50)), 2048); // torque off
        assert_eq!(s.write(64, &[1], t0 + Duration::from_millis(50)).error, 0);
        assert_eq!(s.position_ticks(t0 + Duration::from_millis(100)), 2098);
        assert_eq!(s.position_ticks(t0 + Duration::from_millis(400)), 2148);
    }

    #[test]
    fn eeprom_is_refused_with_torque_on_and_hardware_errors_block_torque() {
        let t0 = Instant::now();
        let mut s = EmulatedServo::new(&ServoSpec::xl330(1), 1000.0, t0);
        assert_eq!(s.write(11, &[4], t0).error, 0);
        assert_eq!(s.write(64, &[1], t0).error, 0);
        assert_eq!(s.write(11, &[3], t0).error, 7);
        assert_eq!(s.get(ct::OPERATING_MODE), 4);
        assert_eq!(s.write(132, &[0, 0, 0, 0], t0).error, 7); // read-only
        s.raise_hardware_error(ct::HardwareErrors::OVERLOAD, t0);
        assert!(!s.torque_on());
        assert_eq!(s.write(64, &[1], t0).error, 0x80);
        assert!(!s.torque_on());
        assert_eq!(s.ping().error, 0x80);
        s.reboot(t0);
        assert_eq!(s.ping().error, 0);
        assert_eq!(s.write(64, &[1], t0).error, 0);
        assert!(s.torque_on());
    }

    #[test]
    fn goals_outside_the_position_limits_are_refused_in_position_mode() {
        let t0 = Instant::now();
        let mut s = EmulatedServo::new(&ServoSpec::xl330(1), 1000.0, t0);
        assert_eq!(s.write(48, &2300i32.to_le_bytes(), t0).error, 0);
        assert_eq!(s.write(116, &2301i32.to_le_bytes(), t0).error, 6);
        assert_eq!(s.write(116, &2300i32.to_le_bytes(), t0).error, 0);
    }
}
