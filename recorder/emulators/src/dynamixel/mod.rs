//! A DYNAMIXEL Protocol 2.0 servo bus emulated on a pseudo-terminal, for tests and bring-up.
//!
//! [`Emulator::start`] opens a pty pair (`serial2::SerialPort::pair()`), keeps one end, and
//! serves a bus of X-series servos on it from a thread; the driver opens the other end by its
//! path ([`Emulator::port_path`]) with `Bus::open`, exactly as it opens a USB adapter.
//! [`Emulator::serve_on_link`] also puts a symlink at a chosen path so other tools (the
//! ROBOTIS SDK, DYNAMIXEL Wizard under a pty-aware launcher, `softspin-record doctor`) can be
//! pointed at a fixed name.
//!
//! What it emulates: per id the X-series control table ([`servo`]), the present position
//! moving towards the goal at a finite speed (ticks per second), current from the position
//! error, temperature and input voltage; instructions ping (unicast and broadcast), read,
//! write, reboot (clears hardware errors), sync read and sync write; byte stuffing and CRC both
//! ways ([`packet`]); EEPROM writes refused with the access error while torque is on; the
//! status return level. Every instruction received is logged with its arrival time
//! ([`wire_log`]).
//!
//! Timing: bytes cross a pty at once, so the emulator paces its replies as a half-duplex bus
//! at the configured baud would (10 bits per byte): a packet occupies the wire after the
//! traffic before it (a Sync Write just before a Sync Read delays the read's replies by its
//! own wire time), and a reply is written when its last byte would have arrived, counting
//! the instruction's wire time, each servo's return delay (register 9, 2 us per unit, 500 us
//! from the factory) and the replies before it in a sync read. Latency
//! measured against it is therefore wire time plus the host's own overhead, not the latency
//! of a USB adapter (an FTDI latency timer adds up to its setting per reply on a real rig).
//!
//! Faults, switchable while it runs: a silent id (deaf and mute), an error byte on every
//! status, a hardware-error alert (sets address 70, torque off, alert bit on every status
//! until reboot), corrupted CRCs on replies, and the device vanishing (the pty is closed).

pub mod packet;
pub mod servo;
pub mod wire_log;

use std::collections::BTreeMap;
use std::os::unix::io::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serial2::SerialPort;

pub use servo::{EmulatedServo, Fault, ServoSpec};
use softspin_rig::hand::control_table::{self as ct, HardwareErrors, Register};
pub use wire_log::{Instruction, StatusRecord, WireRecord};

use packet::{BROADCAST_ID, InstructionPacket};

/// Default speed of an emulated servo towards its goal, ticks per second (about 44 rev/min:
/// 20 degrees in about 76 ms).
pub const DEFAULT_SPEED_TICKS_PER_S: f64 = 3000.0;

/// The emulator could not be started.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    /// The pseudo-terminal pair could not be opened.
    #[error("cannot open a pseudo-terminal pair: {source}")]
    Pty {
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The client end's path could not be found (`/proc/self/fd`).
    #[error("cannot find the path of the pseudo-terminal: {source}")]
    PtyPath {
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The link could not be made.
    #[error("cannot link {} to the emulated bus: {source}", link.display())]
    Link {
        /// The asked link path.
        link: PathBuf,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Something other than a symlink is in the way of the link.
    #[error("{} exists and is not a symlink: not replacing it", link.display())]
    LinkInTheWay {
        /// The asked link path.
        link: PathBuf,
    },
    /// The configuration lists an id twice or the broadcast id.
    #[error("emulator configuration: {problem}")]
    Config {
        /// What is wrong.
        problem: String,
    },
    /// The serving thread could not be started.
    #[error("cannot start the emulator thread: {source}")]
    Thread {
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
}

/// What bus to emulate.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// Baud rate the replies are paced at, bits per second.
    pub baud: u32,
    /// Speed of every servo towards its goal, ticks per second.
    pub speed_ticks_per_s: f64,
    /// The servos on the bus.
    pub servos: Vec<ServoSpec>,
    /// Most records the wire log keeps; the oldest half is dropped when it is full (a bus
    /// served for hours at 35 state reads per second stays within memory).
    pub max_log_records: usize,
}

/// Default [`EmulatorConfig::max_log_records`]: about an hour of state reads at 57600 baud.
pub const DEFAULT_MAX_LOG_RECORDS: usize = 200_000;

impl EmulatorConfig {
    /// The MOE hand: six XL330-M288 at ids 0..5, at the neutral tick, position mode.
    pub fn moe_hand(baud: u32) -> Self {
        EmulatorConfig {
            baud,
            speed_ticks_per_s: DEFAULT_SPEED_TICKS_PER_S,
            servos: (0..6).map(ServoSpec::xl330).collect(),
            max_log_records: DEFAULT_MAX_LOG_RECORDS,
        }
    }
}

/// A snapshot of one emulated servo, as the emulator holds it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoView {
    /// Bus id.
    pub id: u8,
    /// Torque enable (64).
    pub torque_on: bool,
    /// Goal position (116), ticks.
    pub goal_ticks: i32,
    /// Present position (132), ticks.
    pub position_ticks: i32,
    /// Hardware error status (70).
    pub hardware_errors: HardwareErrors,
    /// Operating mode (11).
    pub operating_mode: u8,
    /// The injected fault, if any.
    pub fault: Option<Fault>,
}

struct BusState {
    servos: BTreeMap<u8, EmulatedServo>,
    log: Vec<WireRecord>,
}

struct Shared {
    bus: Mutex<BusState>,
    stop: AtomicBool,
    baud: u32,
    max_log_records: usize,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, BusState> {
        // A panic elsewhere does not make the emulated table unreadable.
        self.bus
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// A running emulated bus. Dropping it stops the thread, closes the pty and removes the link.
pub struct Emulator {
    shared: Arc<Shared>,
    client_path: PathBuf,
    link: Option<PathBuf>,
    thread: Option<JoinHandle<()>>,
    started_at: Instant,
}

impl std::fmt::Debug for Emulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Emulator")
            .field("client_path", &self.client_path)
            .field("link", &self.link)
            .field("baud", &self.shared.baud)
            .finish_non_exhaustive()
    }
}

/// Time `bytes` take on a bus at `baud` (10 bits per byte: start, 8 data, stop).
pub fn wire_time(bytes: usize, baud: u32) -> Duration {
    Duration::from_secs_f64(bytes as f64 * 10.0 / f64::from(baud.max(1)))
}

impl Emulator {
    /// Starts serving `config`'s bus on a new pseudo-terminal.
    pub fn start(config: EmulatorConfig) -> Result<Emulator, EmulatorError> {
        let now = Instant::now();
        let mut servos = BTreeMap::new();
        for spec in &config.servos {
            if spec.id >= BROADCAST_ID {
                return Err(EmulatorError::Config {
                    problem: format!("id {} is not a servo id", spec.id),
                });
            }
            let servo = EmulatedServo::new(spec, config.speed_ticks_per_s, now);
            if servos.insert(spec.id, servo).is_some() {
                return Err(EmulatorError::Config {
                    problem: format!("id {} listed twice", spec.id),
                });
            }
        }
        let (server, client) =
            SerialPort::pair().map_err(|source| EmulatorError::Pty { source })?;
        let client_path = std::fs::read_link(format!("/proc/self/fd/{}", client.as_raw_fd()))
            .map_err(|source| EmulatorError::PtyPath { source })?;
        let shared = Arc::new(Shared {
            bus: Mutex::new(BusState {
                servos,
                log: Vec::new(),
            }),
            stop: AtomicBool::new(false),
            baud: config.baud,
            max_log_records: config.max_log_records.max(2),
        });
        let thread_shared = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("dxl-emulator".into())
            .spawn(move || serve(server, client, &thread_shared))
            .map_err(|source| EmulatorError::Thread { source })?;
        Ok(Emulator {
            shared,
            client_path,
            link: None,
            thread: Some(thread),
            started_at: now,
        })
    }

    /// Starts serving and links `link` to the pty (an existing symlink there is replaced; any
    /// other file is left alone and refused). The link is removed when the emulator is dropped.
    /// This is what `softspin-record emulate-hand --link PATH` is meant to call.
    pub fn serve_on_link(config: EmulatorConfig, link: &Path) -> Result<Emulator, EmulatorError> {
        let mut emulator = Self::start(config)?;
        match std::fs::symlink_metadata(link) {
            Ok(meta) if meta.file_type().is_symlink() => {
                std::fs::remove_file(link).map_err(|source| EmulatorError::Link {
                    link: link.to_path_buf(),
                    source,
                })?;
            }
            Ok(_) => {
                return Err(EmulatorError::LinkInTheWay {
                    link: link.to_path_buf(),
                });
            }
            Err(_) => {}
        }
        std::os::unix::fs::symlink(&emulator.client_path, link).map_err(|source| {
            EmulatorError::Link {
                link: link.to_path_buf(),
                source,
            }
        })?;
        emulator.link = Some(link.to_path_buf());
        Ok(emulator)
    }

    /// Path of the client's end of the pty (`/dev/pts/N`): open it with `Bus::open`.
    pub fn port_path(&self) -> &Path {
        &self.client_path
    }

    /// The link made by [`Emulator::serve_on_link`], if any.
    pub fn link_path(&self) -> Option<&Path> {
        self.link.as_deref()
    }

    /// Baud rate replies are paced at.
    pub fn baud(&self) -> u32 {
        self.shared.baud
    }

    /// When the emulator started.
    pub fn started_at(&self) -> Instant {
        self.started_at
    }

    /// Every instruction received so far, oldest first.
    pub fn wire_log(&self) -> Vec<WireRecord> {
        self.shared.lock().log.clone()
    }

    /// The instructions received after the first `from` ones (for a caller that polls the log
    /// as it grows without copying all of it each time). Counts restart when the log is
    /// cleared or its oldest half is dropped.
    pub fn wire_log_since(&self, from: usize) -> Vec<WireRecord> {
        self.shared
            .lock()
            .log
            .get(from..)
            .map(<[WireRecord]>::to_vec)
            .unwrap_or_default()
    }

    /// Forgets the instructions received so far.
    pub fn clear_wire_log(&self) {
        self.shared.lock().log.clear();
    }

    /// A snapshot of servo `id`, with its motion brought up to now.
    pub fn servo(&self, id: u8) -> Option<ServoView> {
        let now = Instant::now();
        let mut bus = self.shared.lock();
        let servo = bus.servos.get_mut(&id)?;
        let position_ticks = servo.position_ticks(now);
        Some(ServoView {
            id,
            torque_on: servo.torque_on(),
            goal_ticks: servo.get(ct::GOAL_POSITION) as i32,
            position_ticks,
            hardware_errors: servo.hardware_errors(),
            operating_mode: servo.get(ct::OPERATING_MODE) as u8,
            fault: servo.fault,
        })
    }

    /// Snapshots of every servo, by id.
    pub fn servos(&self) -> Vec<ServoView> {
        let ids: Vec<u8> = self.shared.lock().servos.keys().copied().collect();
        ids.into_iter().filter_map(|id| self.servo(id)).collect()
    }

    /// A register of servo `id` as the emulator holds it.
    pub fn register(&self, id: u8, register: Register) -> Option<i64> {
        let now = Instant::now();
        let mut bus = self.shared.lock();
        let servo = bus.servos.get_mut(&id)?;
        servo.bytes(0, 1, now)?; // brings the motion up to now
        Some(servo.get(register))
    }

    /// Sets a register of servo `id` without any access rule (test set-up: a wrong operating
    /// mode, a hot servo, a torque left on). Returns false when there is no such servo.
    pub fn set_register(&self, id: u8, register: Register, value: i64) -> bool {
        let mut bus = self.shared.lock();
        match bus.servos.get_mut(&id) {
            Some(servo) => {
                servo.put(register, value);
                true
            }
            None => false,
        }
    }

    /// Injects `fault` into servo `id` (replacing any earlier one).
    pub fn inject(&self, id: u8, fault: Fault) -> bool {
        self.with_servo(id, |s| s.fault = Some(fault))
    }

    /// Reboots servo `id` as a Reboot instruction would (hardware errors cleared, torque
    /// off, goal = present position), without anything on the wire: a lab power-cycling a
    /// servo after fixing the cause of its hardware error.
    pub fn reboot(&self, id: u8) -> bool {
        let now = Instant::now();
        self.with_servo(id, |s| s.reboot(now))
    }

    /// Removes servo `id`'s injected fault.
    pub fn clear_fault(&self, id: u8) -> bool {
        self.with_servo(id, |s| s.fault = None)
    }

    /// Raises hardware error bits on servo `id`: address 70 set, torque off, the alert bit on
    /// every status until a reboot.
    pub fn raise_hardware_error(&self, id: u8, bits: u8) -> bool {
        let now = Instant::now();
        self.with_servo(id, |s| s.raise_hardware_error(bits, now))
    }

    fn with_servo(&self, id: u8, f: impl FnOnce(&mut EmulatedServo)) -> bool {
        let mut bus = self.shared.lock();
        match bus.servos.get_mut(&id) {
            Some(servo) => {
                f(servo);
                true
            }
            None => false,
        }
    }

    /// The device vanishes: the pty is closed (as when a USB adapter is unplugged). Returns
    /// once it is closed; the emulated table stays readable.
    pub fn vanish(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        if let Some(thread) = self.thread.take() {
            // The thread only ends by returning; a panic there is already reported.
            let _ = thread.join();
        }
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.vanish();
        if let Some(link) = self.link.take() {
            let _ = std::fs::remove_file(link);
        }
    }
}

/// The serving loop: read bytes, frame packets, answer them paced at the baud rate.
fn serve(server: SerialPort, client_keepalive: SerialPort, shared: &Shared) {
    // Holding the client end open keeps the pty alive while the driver closes and reopens
    // its own descriptor (without it the server end reads EIO).
    let _keepalive = client_keepalive;
    let mut server = server;
    let _ = server.set_read_timeout(Duration::from_millis(2));
    let mut buffer = Vec::with_capacity(256);
    let mut chunk = [0u8; 256];
    // The bus is half-duplex: a packet goes on the wire only after the traffic before it.
    let mut bus_free_at = Instant::now();
    while !shared.stop.load(Ordering::SeqCst) {
        match server.read(&mut chunk) {
            Ok(0) => {}
            Ok(n) => buffer.extend_from_slice(&chunk[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => continue,
            Err(_) => {
                std::thread::sleep(Duration::from_millis(1));
                continue;
            }
        }
        let received_at = Instant::now();
        while let Some(packet) = packet::take_packet(&mut buffer) {
            let on_wire = received_at.max(bus_free_at) + wire_time(packet.wire_bytes, shared.baud);
            let replies = handle(shared, &packet, received_at, on_wire);
            let mut due = on_wire;
            bus_free_at = on_wire;
            for (delay, bytes) in replies {
                due += delay + wire_time(bytes.len(), shared.baud);
                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                }
                if shared.stop.load(Ordering::SeqCst) {
                    return;
                }
                let _ = server.write_all(&bytes);
                bus_free_at = due;
            }
        }
    }
}

/// Executes one packet and returns the status packets to send, each with the return delay
/// before it.
fn handle(
    shared: &Shared,
    p: &InstructionPacket,
    at: Instant,
    on_wire: Instant,
) -> Vec<(Duration, Vec<u8>)> {
    let mut bus = shared.lock();
    let instruction = Instruction::decode(p.instruction, &p.params);
    if bus.log.len() >= shared.max_log_records {
        let half = bus.log.len() / 2;
        bus.log.drain(..half);
    }
    bus.log.push(WireRecord {
        at,
        on_wire,
        id: p.id,
        instruction: instruction.clone(),
        crc_ok: p.crc_ok,
        wire_bytes: p.wire_bytes,
        replies: Vec::new(),
    });
    let mut replies = Vec::new();
    let mut statuses = Vec::new();
    let mut answer = |servo: &EmulatedServo, id: u8, error: u8, params: &[u8]| {
        let mut bytes = packet::status_packet(id, error, params);
        let corrupt = servo.fault == Some(Fault::CorruptCrc);
        if corrupt {
            let last = bytes.len() - 1;
            bytes[last] ^= 0x5A;
        }
        replies.push((Duration::from_micros(servo.return_delay_us()), bytes));
        statuses.push(StatusRecord {
            id,
            error,
            params: params.to_vec(),
            crc_ok: !corrupt,
        });
    };
    let listening = |servo: &EmulatedServo| servo.fault != Some(Fault::Silent);

    if !p.crc_ok {
        // A corrupted instruction is not executed; the addressed servo reports a CRC error.
        if let Some(servo) = bus.servos.get(&p.id).filter(|s| listening(s)) {
            let error = 3 | if servo.hardware_errors().is_clear() {
                0
            } else {
                0x80
            };
            answer(servo, p.id, error, &[]);
        }
        if let Some(record) = bus.log.last_mut() {
            record.replies = statuses;
        }
        return replies;
    }
    let targets: Vec<u8> = if p.id == BROADCAST_ID {
        bus.servos.keys().copied().collect()
    } else {
        vec![p.id]
    };
    match instruction {
        Instruction::Ping => {
            for id in targets {
                if let Some(servo) = bus.servos.get(&id).filter(|s| listening(s)) {
                    let reply = servo.ping();
                    answer(servo, id, reply.error, &reply.params);
                }
            }
        }
        Instruction::Read { address, length } if p.id != BROADCAST_ID => {
            if let Some(servo) = bus.servos.get_mut(&p.id).filter(|s| listening(s)) {
                let reply = servo.read(address, length, at);
                if servo.answers(0x02) {
                    answer(servo, p.id, reply.error, &reply.params);
                }
            }
        }
        Instruction::Write { address, data } => {
            for id in targets {
                if let Some(servo) = bus.servos.get_mut(&id).filter(|s| listening(s)) {
                    let reply = servo.write(address, &data, at);
                    if p.id != BROADCAST_ID && servo.answers(0x03) {
                        answer(servo, id, reply.error, &[]);
                    }
                }
            }
        }
        Instruction::Reboot => {
            for id in targets {
                if let Some(servo) = bus.servos.get_mut(&id).filter(|s| listening(s)) {
                    if p.id != BROADCAST_ID && servo.answers(0x08) {
                        let error = servo.ping().error & 0x7F; // after the reboot: no alert
                        answer(servo, id, error, &[]);
                    }
                    servo.reboot(at);
                }
            }
        }
        Instruction::SyncRead {
            address,
            length,
            ids,
        } if p.id == BROADCAST_ID => {
            for id in ids {
                if let Some(servo) = bus.servos.get_mut(&id).filter(|s| listening(s)) {
                    let reply = servo.read(address, length, at);
                    if servo.answers(0x82) {
                        answer(servo, id, reply.error, &reply.params);
                    }
                }
            }
        }
        Instruction::SyncWrite {
            address, entries, ..
        } if p.id == BROADCAST_ID => {
            for (id, data) in entries {
                if let Some(servo) = bus.servos.get_mut(&id).filter(|s| listening(s)) {
                    servo.write(address, &data, at);
                }
            }
        }
        _ => {
            if p.id != BROADCAST_ID
                && let Some(servo) = bus.servos.get(&p.id).filter(|s| listening(s))
            {
                let error = (servo.ping().error & 0x80) | 2;
                answer(servo, p.id, error, &[]);
            }
        }
    }
    if let Some(record) = bus.log.last_mut() {
        record.replies = statuses;
    }
    replies
}
