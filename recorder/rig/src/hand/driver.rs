//! The MOE hand on its DYNAMIXEL Protocol 2.0 bus: [`DynamixelHand`] implements the
//! recorder's [`Hand`] with the `dynamixel2` crate.
//!
//! Start-up ([`DynamixelHand::open`]), in this order, refusing to start on any problem: ping
//! every id and check the model is X-series; read hardware error status (70) and refuse when
//! set; operating mode (11) must be 3, 4 or 5; if the rig file asks, write the limits into the
//! position limits (48/52, EEPROM) when they differ, turning torque off first if it is on;
//! write the profile velocity/acceleration (RAM) if asked; set each goal to the present
//! position (so torque on does not jump), refusing a servo resting outside its limits; turn
//! torque on (64) last, servo by servo with a reply.
//!
//! Goals go out as one Sync Write of goal position (116) after every target was checked
//! against its servo's limits. State comes from one Sync Read per read (see
//! [`crate::hand::state_read`]), at most at the rig file's servo-state rate; the watchdog
//! ([`crate::hand::watchdog`]) stops the hand on a silent servo, a CRC-error streak, an error-reply
//! streak or an alert bit: torque off on every servo, and every later call returns the fault.
//! Torque goes off on `Drop` too, and through [`DynamixelHand::torque_off_handle`] from signal
//! handlers and panic hooks.

use std::time::{Duration, Instant};

use dynamixel2::instructions::SyncWriteData;
use softspin_recorder::rig::{Hand, RigError, ServoSample};
use softspin_recorder::schedule::Step;
use softspin_schemas::action::SERVO_COUNT;

use crate::hand::control_table::{self as ct, CurrentSense, HardwareErrors, OperatingMode, XModel};
use crate::hand::error::{HandError, HandFault};
use crate::hand::state_read::{self, ReplyOutcome, StateReadError};
use crate::hand::torque_off::{SharedBus, TorqueOff};
use crate::hand::watchdog::{Verdict, Watchdog};
use crate::rig_file::HandConfig;

/// What start-up learnt about one servo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoIdentity {
    /// Bus id.
    pub id: u8,
    /// Its model.
    pub model: XModel,
    /// Firmware version.
    pub firmware: u8,
    /// Operating mode.
    pub operating_mode: OperatingMode,
}

/// One state read that went to the bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateReading {
    /// When the read's instruction was sent.
    pub sent_at: Instant,
    /// The samples in the action's order; a servo that did not answer this read keeps its
    /// previous sample (see `fresh`).
    pub samples: [ServoSample; SERVO_COUNT],
    /// Which samples came from this read.
    pub fresh: [bool; SERVO_COUNT],
}

/// The real hand on a Protocol 2.0 bus.
pub struct DynamixelHand {
    bus: SharedBus,
    config: HandConfig,
    servos: Vec<ServoIdentity>,
    stop: TorqueOff,
    watchdog: Watchdog,
    fault: Option<HandFault>,
    torque_on: bool,
    last: [ServoSample; SERVO_COUNT],
    last_read_at: Option<Instant>,
    reservations: Vec<Instant>,
    read_budget: Duration,
    read_expected: Duration,
    /// Until when the last goal Sync Write occupies the wire (its replies-free wire time).
    wire_busy_until: Instant,
}

impl std::fmt::Debug for DynamixelHand {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DynamixelHand")
            .field("port", &self.config.port)
            .field("servos", &self.servos)
            .field("fault", &self.fault)
            .finish_non_exhaustive()
    }
}

type DxlBus = dynamixel2::Bus<Vec<u8>, Vec<u8>>;

fn transfer(
    id: u8,
    during: impl Into<String>,
) -> impl FnOnce(dynamixel2::TransferError) -> HandError {
    let during = during.into();
    move |source| HandError::Transfer { id, during, source }
}

impl DynamixelHand {
    /// Opens the bus the `[hand]` table names and brings the hand up (see the module doc).
    pub fn open(config: &HandConfig) -> Result<DynamixelHand, HandError> {
        let mut bus =
            DxlBus::open(&config.port, config.baud).map_err(|source| HandError::Open {
                port: config.port.clone(),
                baud: config.baud,
                source,
            })?;
        let raw_port = bus
            .serial_port()
            .try_clone()
            .map_err(|source| HandError::Open {
                port: config.port.clone(),
                baud: config.baud,
                source,
            })?;
        let servos = start_up(&mut bus, config)?;
        let mut return_delay_us = 0u64;
        for s in &config.servos {
            let raw = bus
                .read_u8(s.id, ct::RETURN_DELAY_TIME.address)
                .map_err(transfer(s.id, "reading return delay time"))?;
            return_delay_us = return_delay_us.max(2 * u64::from(raw.data));
        }
        for s in &config.servos {
            bus.write_u8(s.id, ct::TORQUE_ENABLE.address, 1)
                .map_err(transfer(s.id, "turning torque on"))?;
        }
        let ids = config.ids().to_vec();
        let read_expected = state_read::expected_duration(ids.len(), config.baud, return_delay_us);
        let read_budget = read_expected + Duration::from_millis(config.watchdog.reply_margin_ms);
        let bus: SharedBus = std::sync::Arc::new(std::sync::Mutex::new(bus));
        let stop = TorqueOff::new(bus.clone(), raw_port, config.port.clone(), ids.clone());
        let mut hand = DynamixelHand {
            bus,
            config: config.clone(),
            servos,
            stop,
            watchdog: Watchdog::new(config.watchdog, &ids),
            fault: None,
            torque_on: true,
            last: [ServoSample::default(); SERVO_COUNT],
            last_read_at: None,
            reservations: Vec::new(),
            read_budget,
            read_expected,
            wire_busy_until: Instant::now(),
        };
        // A first read fills the samples (and catches a fault before the trial starts).
        hand.read_from_bus()?;
        Ok(hand)
    }

    /// What start-up learnt about each servo, in the action's order.
    pub fn servos(&self) -> &[ServoIdentity] {
        &self.servos
    }

    /// The configuration it was opened with.
    pub fn config(&self) -> &HandConfig {
        &self.config
    }

    /// A handle that turns torque off on every servo, from any thread (signal handlers, panic
    /// hooks); see [`crate::hand::torque_off`].
    pub fn torque_off_handle(&self) -> TorqueOff {
        self.stop.clone()
    }

    /// The samples of the latest state read (zero before the first), in the action's order.
    pub fn latest_samples(&self) -> [ServoSample; SERVO_COUNT] {
        self.last
    }

    /// The fault that stopped the hand, if any.
    pub fn fault(&self) -> Option<&HandFault> {
        self.fault.as_ref()
    }

    /// Expected duration of one healthy state read (wire time and return delays).
    pub fn read_duration(&self) -> Duration {
        self.read_expected
    }

    /// Longest a state read waits for its replies (expected duration plus the margin).
    pub fn read_timeout(&self) -> Duration {
        self.read_budget
    }

    /// Checks targets against every servo's limits without sending anything.
    pub fn check_targets(&self, targets_deg: &[f64; SERVO_COUNT]) -> Result<(), HandError> {
        check_targets(&self.config, targets_deg)
    }

    /// Checks every goal of a trial's schedule, so a plan beyond a limit is refused before
    /// anything moves.
    pub fn check_steps(&self, steps: &[Step]) -> Result<(), HandError> {
        steps
            .iter()
            .filter_map(|s| s.targets_deg.as_ref())
            .try_for_each(|t| self.check_targets(t))
    }

    /// Announces that a goal will be sent at `at`: until then, a state read that would not
    /// end before it is skipped (the previous samples are returned), so goals leave on time.
    /// At 57600 baud a state read occupies the bus for about 28 ms.
    pub fn reserve_bus_at(&mut self, at: Instant) {
        self.reservations.push(at);
        self.reservations.sort();
    }

    /// [`Self::reserve_bus_at`] for every goal of a schedule that starts at `start`.
    pub fn reserve_schedule(&mut self, start: Instant, steps: &[Step]) {
        for step in steps.iter().filter(|s| s.targets_deg.is_some()) {
            self.reserve_bus_at(start + Duration::from_nanos(step.time_ns));
        }
    }

    /// Sends the goals in one Sync Write of goal position, after checking every target.
    pub fn send_goals(&mut self, targets_deg: &[f64; SERVO_COUNT]) -> Result<(), HandError> {
        self.fail_if_faulted()?;
        self.check_targets(targets_deg)?;
        let data: Vec<SyncWriteData<u32>> = self
            .config
            .servos
            .iter()
            .zip(targets_deg)
            .map(|(s, &deg)| SyncWriteData {
                motor_id: s.id,
                data: s.scale().ticks_from_deg(deg) as u32,
            })
            .collect();
        let now = Instant::now();
        self.reservations
            .retain(|&r| r > now + Duration::from_millis(1));
        let result = self
            .lock()
            .sync_write_u32(ct::GOAL_POSITION.address, data)
            .map_err(|e| e.to_string());
        match result {
            Ok(()) => {
                // header 4, id, length 2, instruction, address 2, size 2, 5 per servo, CRC 2
                let bytes = 14 + 5 * SERVO_COUNT;
                let wire =
                    Duration::from_secs_f64(bytes as f64 * 10.0 / f64::from(self.config.baud));
                self.wire_busy_until = now + wire;
                Ok(())
            }
            Err(message) => Err(self.trip(HandFault::BusLost {
                port: self.config.port.clone(),
                message,
            })),
        }
    }

    /// A state read if one is due (the servo-state rate, or at once while the watchdog has a
    /// streak to confirm) and fits before the next reserved goal; `None` when none was made.
    /// Runs the watchdog.
    pub fn poll_state(&mut self) -> Result<Option<StateReading>, HandError> {
        self.fail_if_faulted()?;
        let now = Instant::now();
        let period = Duration::from_secs_f64(1.0 / self.config.state_rate_hz);
        let confirming = self.watchdog.streak_open();
        if !confirming && self.last_read_at.is_some_and(|t| now < t + period) {
            return Ok(None);
        }
        self.reservations
            .retain(|&r| r + Duration::from_millis(5) > now);
        let ends_at = now.max(self.wire_busy_until) + self.read_expected + Duration::from_millis(2);
        if self.reservations.iter().any(|&r| r > now && r < ends_at) {
            return Ok(None);
        }
        self.read_from_bus().map(Some)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, DxlBus> {
        // A panic while the bus was held leaves it usable: the bus resyncs on the next packet.
        self.bus.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn read_from_bus(&mut self) -> Result<StateReading, HandError> {
        let ids = self.config.ids();
        let sent_at = Instant::now();
        // Replies come after any goal still on the wire.
        let waiting = self.read_budget + self.wire_busy_until.saturating_duration_since(sent_at);
        let replies = state_read::sync_read_state(&mut self.lock(), &ids, waiting);
        self.last_read_at = Some(sent_at);
        let replies = match replies {
            Ok(r) => r,
            Err(e) => {
                let message = match &e {
                    StateReadError::Write(w) => w.to_string(),
                    StateReadError::Io(io) => io.to_string(),
                };
                return Err(self.trip(HandFault::BusLost {
                    port: self.config.port.clone(),
                    message,
                }));
            }
        };
        let outcomes = state_read::attribute(&ids, &replies);
        let verdict = self.watchdog.observe(&outcomes);
        self.act_on(verdict)?;
        let mut fresh = [false; SERVO_COUNT];
        for (i, outcome) in outcomes.iter().enumerate() {
            fresh[i] = self.take_sample(i, outcome);
        }
        // A streak just opened is confirmed (or cleared) at once by reading that servo alone.
        for i in self.watchdog.open_streaks() {
            let timeout = Duration::from_secs_f64(
                state_read::read_one_bytes() as f64 * 10.0 / f64::from(self.config.baud),
            ) + Duration::from_millis(self.config.watchdog.reply_margin_ms);
            let outcome = state_read::read_one(&mut self.lock(), ids[i], timeout);
            let outcome = match outcome {
                Ok(o) => o,
                Err(e) => {
                    return Err(self.trip(HandFault::BusLost {
                        port: self.config.port.clone(),
                        message: e.to_string(),
                    }));
                }
            };
            let verdict = self.watchdog.observe_one(i, &outcome);
            self.act_on(verdict)?;
            fresh[i] |= self.take_sample(i, &outcome);
        }
        Ok(StateReading {
            sent_at,
            samples: self.last,
            fresh,
        })
    }

    /// Stops on a fault or an alert (reading the alerting servo's hardware error status).
    fn act_on(&mut self, verdict: Verdict) -> Result<(), HandError> {
        match verdict {
            Verdict::Healthy => Ok(()),
            Verdict::Alert { id } => {
                let errors = self
                    .lock()
                    .read_u8(id, ct::HARDWARE_ERROR_STATUS.address)
                    .ok()
                    .map(|r| HardwareErrors(r.data));
                Err(self.trip(HandFault::HardwareAlert { id, errors }))
            }
            Verdict::Fault(fault) => Err(self.trip(fault)),
        }
    }

    /// Keeps the sample of servo `i` from a valid reply; whether there was one.
    fn take_sample(&mut self, i: usize, outcome: &ReplyOutcome) -> bool {
        let ReplyOutcome::Data { bytes, .. } = outcome else {
            return false;
        };
        let (current_raw, position_ticks) = state_read::decode(bytes);
        let current_ma = match self.servos[i].model.current {
            CurrentSense::MilliampsPerUnit(unit) => f64::from(current_raw) * unit,
            CurrentSense::LoadOnly => f64::NAN,
        };
        self.last[i] = ServoSample {
            position_deg: self.config.servos[i].scale().deg_from_ticks(position_ticks),
            current_ma,
        };
        true
    }

    fn fail_if_faulted(&self) -> Result<(), HandError> {
        match &self.fault {
            Some(f) => Err(HandError::Fault(f.clone())),
            None => Ok(()),
        }
    }

    /// Latches the fault, turns torque off on every servo, returns the error to report.
    fn trip(&mut self, fault: HandFault) -> HandError {
        let _ = self.stop.engage();
        self.torque_on = false;
        self.fault = Some(fault.clone());
        HandError::Fault(fault)
    }

    /// Turns torque off on every servo now (the end of a trial, a bring-up move).
    pub fn torque_off(&mut self) -> Result<(), HandError> {
        self.stop.engage()?;
        self.torque_on = false;
        Ok(())
    }
}

impl Hand for DynamixelHand {
    fn command(&mut self, targets_deg: &[f64; SERVO_COUNT]) -> Result<(), RigError> {
        self.send_goals(targets_deg).map_err(RigError::from)
    }

    /// The latest samples: a bus read when one is due at the servo-state rate and fits before
    /// the next reserved goal, otherwise the previous read's samples.
    fn read_state(&mut self) -> Result<[ServoSample; SERVO_COUNT], RigError> {
        self.poll_state().map_err(RigError::from)?;
        Ok(self.last)
    }
}

impl Drop for DynamixelHand {
    fn drop(&mut self) {
        if self.torque_on {
            let _ = self.stop.engage();
        }
    }
}

/// Checks targets against the limits of `config`'s servos (a NaN is outside every limit).
pub fn check_targets(
    config: &HandConfig,
    targets_deg: &[f64; SERVO_COUNT],
) -> Result<(), HandError> {
    for (index, (s, &target_deg)) in config.servos.iter().zip(targets_deg).enumerate() {
        if !(target_deg >= s.min_deg && target_deg <= s.max_deg) {
            return Err(HandError::TargetOutOfLimits {
                index,
                id: s.id,
                target_deg,
                min_deg: s.min_deg,
                max_deg: s.max_deg,
            });
        }
    }
    Ok(())
}

/// The start-up checks and writes before torque on.
fn start_up(bus: &mut DxlBus, config: &HandConfig) -> Result<Vec<ServoIdentity>, HandError> {
    let mut identities = Vec::with_capacity(SERVO_COUNT);
    for s in &config.servos {
        let ping = bus.ping(s.id).map_err(transfer(s.id, "ping"))?;
        let model = ct::x_model(ping.data.model).ok_or(HandError::NotXSeries {
            id: s.id,
            model: ping.data.model,
        })?;
        identities.push((s, model, ping.data.firmware));
    }
    let mut out = Vec::with_capacity(SERVO_COUNT);
    for (s, model, firmware) in identities {
        let errors = bus
            .read_u8(s.id, ct::HARDWARE_ERROR_STATUS.address)
            .map_err(transfer(s.id, "reading hardware error status"))?;
        let errors = HardwareErrors(errors.data);
        if !errors.is_clear() {
            return Err(HandError::HardwareError { id: s.id, errors });
        }
        let mode = bus
            .read_u8(s.id, ct::OPERATING_MODE.address)
            .map_err(transfer(s.id, "reading operating mode"))?;
        let operating_mode = OperatingMode::from_raw(mode.data);
        if !operating_mode.is_position_controlled() {
            return Err(HandError::OperatingMode {
                id: s.id,
                mode: operating_mode,
            });
        }
        let torque_on = bus
            .read_u8(s.id, ct::TORQUE_ENABLE.address)
            .map_err(transfer(s.id, "reading torque enable"))?
            .data
            != 0;
        if config.write_position_limits && operating_mode == OperatingMode::Position {
            let (lo, hi) = s.limit_ticks();
            let max = bus
                .read_u32(s.id, ct::MAX_POSITION_LIMIT.address)
                .map_err(transfer(s.id, "reading max position limit"))?
                .data as i32;
            let min = bus
                .read_u32(s.id, ct::MIN_POSITION_LIMIT.address)
                .map_err(transfer(s.id, "reading min position limit"))?
                .data as i32;
            if (min, max) != (lo, hi) {
                if torque_on {
                    // EEPROM is written only with torque off.
                    bus.write_u8(s.id, ct::TORQUE_ENABLE.address, 0)
                        .map_err(transfer(s.id, "turning torque off before an EEPROM write"))?;
                }
                bus.write_u32(s.id, ct::MAX_POSITION_LIMIT.address, hi as u32)
                    .map_err(transfer(s.id, "writing max position limit"))?;
                bus.write_u32(s.id, ct::MIN_POSITION_LIMIT.address, lo as u32)
                    .map_err(transfer(s.id, "writing min position limit"))?;
            }
        }
        if config.profile_velocity_rpm.is_some()
            || config.profile_acceleration_rev_per_min2.is_some()
        {
            let drive_mode = bus
                .read_u8(s.id, ct::DRIVE_MODE.address)
                .map_err(transfer(s.id, "reading drive mode"))?
                .data;
            if drive_mode & 0x04 != 0 {
                return Err(HandError::TimeBasedProfile {
                    id: s.id,
                    drive_mode,
                });
            }
        }
        if let Some(rpm) = config.profile_velocity_rpm {
            bus.write_u32(
                s.id,
                ct::PROFILE_VELOCITY.address,
                (rpm / 0.229).round() as u32,
            )
            .map_err(transfer(s.id, "writing profile velocity"))?;
        }
        if let Some(acc) = config.profile_acceleration_rev_per_min2 {
            bus.write_u32(
                s.id,
                ct::PROFILE_ACCELERATION.address,
                (acc / 214.577).round() as u32,
            )
            .map_err(transfer(s.id, "writing profile acceleration"))?;
        }
        let present = bus
            .read_u32(s.id, ct::PRESENT_POSITION.address)
            .map_err(transfer(s.id, "reading present position"))?
            .data as i32;
        let position_deg = s.scale().deg_from_ticks(present);
        let slack_deg = ct::DEG_PER_TICK;
        if position_deg < s.min_deg - slack_deg || position_deg > s.max_deg + slack_deg {
            return Err(HandError::PositionOutsideLimits {
                id: s.id,
                position_deg,
                min_deg: s.min_deg,
                max_deg: s.max_deg,
            });
        }
        let (lo, hi) = s.limit_ticks();
        bus.write_u32(
            s.id,
            ct::GOAL_POSITION.address,
            present.clamp(lo, hi) as u32,
        )
        .map_err(transfer(s.id, "setting the goal to the present position"))?;
        out.push(ServoIdentity {
            id: s.id,
            model,
            firmware,
            operating_mode,
        });
    }
    Ok(out)
}
