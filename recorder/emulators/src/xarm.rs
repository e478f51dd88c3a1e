//! An xArm controller on loopback, for tests: the command port and the real report port
//! (30003's 87-byte frames) on ephemeral ports.
//!
//! What it emulates, from `xarm-python-sdk` 1.18.4's side of the protocol: the command frame
//! and reply (echoing the request's protocol identifier, 2 or 3), the state byte's error,
//! warning and not-ready bits, heartbeats (no reply), and the registers [`frame::reg`] names.
//! The state machine: motors off in state 4 at start; `MOTION_EN` turns them on or off (off:
//! state 4); `SET_MODE`; `SET_STATE` 0 makes it ready (state 0) when the motors are on and
//! there is no error, 4 stops (a move in progress is abandoned where it is), 3 pauses;
//! `MOVE_LINE` moves the TCP in a straight line at the commanded speed (position and
//! orientation interpolated linearly over `distance / speed`; the acceleration is recorded,
//! not modelled): state 1 while moving, then 2 (sleeping, what the SDK's `wait_move` waits
//! for). Queued moves run one after another. Joint angles are fixed values: there is no
//! kinematics here. Every other register gets a reply of 64 zero bytes and is logged.
//!
//! Faults: [`XArmEmulator::inject_error`] sets an error code (state 4, the move abandoned, the
//! error bit on every reply, the code in `GET_ERROR`) until `CLEAN_ERR`;
//! [`XArmEmulator::drop_connections`] closes every connection and refuses new ones;
//! [`XArmEmulator::cut_connections`] closes them and accepts new ones.

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use softspin_rig::arm::frame::{self, Header, RealReport, reg};

/// Emulator settings.
#[derive(Debug, Clone)]
pub struct XArmEmulatorConfig {
    /// The version string `GET_VERSION` answers (40 bytes at most).
    pub version: String,
    /// The TCP pose at start: mm and radians, as on the wire.
    pub initial_pose_mm_rad: [f32; 6],
    /// The joint angles reported, radians.
    pub joints_rad: [f32; 7],
    /// Period of the report stream.
    pub report_period: Duration,
}

impl Default for XArmEmulatorConfig {
    fn default() -> Self {
        Self {
            // Parsed by the SDK's `_check_version` as axis 6, type 6, firmware 1.10.0: below
            // 2.0.102, so the SDK waits on the state (no motion feedback frames), and below
            // 1.11.100, so it sends the 9-float MOVE_LINE.
            version: "6,6,XI1304000000,AC1304000000,v1.10.0".to_owned(),
            initial_pose_mm_rad: [300.0, 0.0, 300.0, std::f32::consts::PI, 0.0, 0.0],
            joints_rad: [0.0; 7],
            report_period: Duration::from_millis(10),
        }
    }
}

/// A command the emulator received, decoded.
#[derive(Debug, Clone, PartialEq)]
pub enum ArmCommand {
    /// `MOTION_EN`.
    MotionEnable {
        /// Axis (8 = all).
        axis: u8,
        /// On or off.
        enable: bool,
    },
    /// `SET_MODE`.
    SetMode(u8),
    /// `SET_STATE`.
    SetState(u8),
    /// `MOVE_LINE`, in the wire's units.
    MoveLine {
        /// x, y, z mm; roll, pitch, yaw rad.
        pose_mm_rad: [f32; 6],
        /// mm/s.
        speed_mm_s: f32,
        /// mm/s^2.
        acc_mm_s2: f32,
    },
    /// `CLEAN_ERR`.
    CleanError,
    /// `CLEAN_WAR`.
    CleanWarning,
    /// A read: version, state, error, cmdnum, pose, joints.
    Get(u8),
    /// A register this emulator does not model.
    Unknown(u8),
}

/// A logged command with its arrival time.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmRecord {
    /// Arrival time.
    pub at: Instant,
    /// The command.
    pub command: ArmCommand,
}

#[derive(Debug, Clone, Copy)]
struct Motion {
    from: [f32; 6],
    to: [f32; 6],
    start: Instant,
    duration: Duration,
}

#[derive(Debug)]
struct ArmState {
    motors_on: bool,
    mode: u8,
    state: u8,
    error_code: u8,
    warn_code: u8,
    pose: [f32; 6],
    joints: [f32; 7],
    motion: Option<Motion>,
    queue: VecDeque<([f32; 6], f32)>,
    log: Vec<ArmRecord>,
    heartbeats: u64,
    /// A report captured earlier, sent on the report stream once the next move has been
    /// answered (`true`: answered; [`XArmEmulator::queue_stale_report`]).
    stale_report: Option<(Vec<u8>, bool)>,
}

impl ArmState {
    /// Advances the motion to `now`.
    fn update(&mut self, now: Instant) {
        loop {
            let Some(m) = self.motion else {
                if self.state == 1 {
                    self.state = 2;
                }
                return;
            };
            let elapsed = now.saturating_duration_since(m.start);
            if elapsed < m.duration {
                let f = (elapsed.as_secs_f64() / m.duration.as_secs_f64()) as f32;
                for i in 0..6 {
                    self.pose[i] = m.from[i] + (m.to[i] - m.from[i]) * f;
                }
                self.state = 1;
                return;
            }
            self.pose = m.to;
            self.motion = None;
            let end = m.start + m.duration;
            if let Some((to, speed)) = self.queue.pop_front() {
                self.start_motion(to, speed, end);
            } else {
                self.state = 2;
            }
        }
    }

    fn start_motion(&mut self, to: [f32; 6], speed_mm_s: f32, start: Instant) {
        let d = ((to[0] - self.pose[0]).powi(2)
            + (to[1] - self.pose[1]).powi(2)
            + (to[2] - self.pose[2]).powi(2))
        .sqrt();
        let secs = if speed_mm_s > 0.0 {
            f64::from(d / speed_mm_s)
        } else {
            0.0
        };
        self.motion = Some(Motion {
            from: self.pose,
            to,
            start,
            duration: Duration::from_secs_f64(secs.max(0.02)),
        });
        self.state = 1;
    }

    fn halt(&mut self) {
        self.motion = None;
        self.queue.clear();
        self.state = 4;
    }

    fn state_byte(&self) -> u8 {
        let mut b = 0;
        if self.error_code != 0 {
            b |= frame::STATE_BIT_ERROR;
        }
        if self.warn_code != 0 {
            b |= frame::STATE_BIT_WARNING;
        }
        if !self.motors_on || self.state >= 4 || self.error_code != 0 {
            b |= frame::STATE_BIT_NOT_READY;
        }
        b
    }

    fn cmdnum(&self) -> u16 {
        u16::try_from(self.queue.len() + usize::from(self.motion.is_some())).unwrap_or(u16::MAX)
    }

    fn report(&self) -> RealReport {
        RealReport {
            state: self.state,
            mode: self.mode,
            cmdnum: self.cmdnum(),
            joints_rad: self.joints,
            pose_mm_rad: self.pose,
            torques: [0.0; 7],
        }
    }
}

struct Shared {
    config: XArmEmulatorConfig,
    state: Mutex<ArmState>,
    dead: AtomicBool,
    stop: AtomicBool,
    sockets: Mutex<Vec<TcpStream>>,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, ArmState> {
        let mut s = self.state.lock().unwrap_or_else(|p| p.into_inner());
        s.update(Instant::now());
        s
    }
}

/// The emulator could not start.
#[derive(Debug, thiserror::Error)]
#[error("cannot listen on {address} for the xArm emulator: {source}")]
pub struct XArmEmulatorError {
    /// The address it tried to listen on (`127.0.0.1:PORT`, port 0 for an ephemeral one).
    pub address: String,
    /// The socket error.
    #[source]
    pub source: std::io::Error,
}

/// An emulated xArm controller; stops when dropped.
pub struct XArmEmulator {
    shared: Arc<Shared>,
    port: u16,
    report_port: u16,
    threads: Vec<JoinHandle<()>>,
}

impl XArmEmulator {
    /// Listens on `127.0.0.1` on two ephemeral ports and serves from threads.
    pub fn start(config: XArmEmulatorConfig) -> Result<Self, XArmEmulatorError> {
        Self::start_on(config, 0, 0)
    }

    /// Listens on `127.0.0.1` at `port` (commands) and `report_port` (the real report
    /// stream), 0 for an ephemeral one, and serves from threads: the rehearsal of a rig file
    /// whose `[arm]` names those ports.
    pub fn start_on(
        config: XArmEmulatorConfig,
        port: u16,
        report_port: u16,
    ) -> Result<Self, XArmEmulatorError> {
        let bind = |port: u16| {
            let address = format!("127.0.0.1:{port}");
            let err = |source| XArmEmulatorError {
                address: address.clone(),
                source,
            };
            let listener = TcpListener::bind(&address).map_err(err)?;
            listener.set_nonblocking(true).map_err(err)?;
            let bound = listener.local_addr().map_err(err)?.port();
            Ok::<_, XArmEmulatorError>((listener, bound))
        };
        let (command, port) = bind(port)?;
        let (report, report_port) = bind(report_port)?;
        let shared = Arc::new(Shared {
            state: Mutex::new(ArmState {
                motors_on: false,
                mode: 0,
                state: 4,
                error_code: 0,
                warn_code: 0,
                pose: config.initial_pose_mm_rad,
                joints: config.joints_rad,
                motion: None,
                queue: VecDeque::new(),
                log: Vec::new(),
                heartbeats: 0,
                stale_report: None,
            }),
            config,
            dead: AtomicBool::new(false),
            stop: AtomicBool::new(false),
            sockets: Mutex::new(Vec::new()),
        });
        let mut threads = Vec::new();
        let s = Arc::clone(&shared);
        threads.push(std::thread::spawn(move || {
            accept(&command, &s, serve_commands)
        }));
        let s = Arc::clone(&shared);
        threads.push(std::thread::spawn(move || {
            accept(&report, &s, serve_reports)
        }));
        Ok(Self {
            shared,
            port,
            report_port,
            threads,
        })
    }

    /// The command port.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// The real report port.
    pub fn report_port(&self) -> u16 {
        self.report_port
    }

    /// Sets an error code: state 4, the move abandoned, the error bit on every reply.
    pub fn inject_error(&self, code: u8) {
        let mut s = self.shared.lock();
        s.error_code = code;
        s.halt();
    }

    /// Captures a report now and sends it on the report stream once the next `MOVE_LINE` is
    /// answered, before the fresh ones: a report still in flight when a move is answered (a
    /// loaded machine or network), showing the controller as it was before.
    pub fn queue_stale_report(&self) {
        let mut s = self.shared.lock();
        let bytes = s.report().encode();
        s.stale_report = Some((bytes, false));
    }

    /// Sets a warning code (the warning bit on every reply; nothing stops).
    pub fn inject_warning(&self, code: u8) {
        self.shared.lock().warn_code = code;
    }

    /// Closes every connection and refuses new ones.
    pub fn drop_connections(&self) {
        self.shared.dead.store(true, Ordering::SeqCst);
        self.cut_connections();
    }

    /// Closes every connection open now (a network blip, or a controller that drops its
    /// clients) but accepts new ones; nothing else changes (a move in progress goes on).
    pub fn cut_connections(&self) {
        for s in self
            .shared
            .sockets
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .drain(..)
        {
            let _ = s.shutdown(Shutdown::Both);
        }
    }

    /// The controller state now.
    pub fn state(&self) -> u8 {
        self.shared.lock().state
    }

    /// The mode now.
    pub fn mode(&self) -> u8 {
        self.shared.lock().mode
    }

    /// Whether the motors are enabled.
    pub fn motors_on(&self) -> bool {
        self.shared.lock().motors_on
    }

    /// The error and warning codes now.
    pub fn error_warning(&self) -> (u8, u8) {
        let s = self.shared.lock();
        (s.error_code, s.warn_code)
    }

    /// The TCP pose now, mm and radians.
    pub fn pose_mm_rad(&self) -> [f32; 6] {
        self.shared.lock().pose
    }

    /// Whether a move is in progress.
    pub fn moving(&self) -> bool {
        self.shared.lock().motion.is_some()
    }

    /// Every command received, in order.
    pub fn log(&self) -> Vec<ArmRecord> {
        self.shared.lock().log.clone()
    }

    /// Heartbeats received.
    pub fn heartbeats(&self) -> u64 {
        self.shared.lock().heartbeats
    }
}

impl Drop for XArmEmulator {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        self.drop_connections();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

fn accept(listener: &TcpListener, shared: &Arc<Shared>, serve: fn(TcpStream, &Shared)) {
    let mut workers = Vec::new();
    while !shared.stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, _)) => {
                if shared.dead.load(Ordering::SeqCst) {
                    let _ = stream.shutdown(Shutdown::Both);
                    continue;
                }
                let _ = stream.set_nonblocking(false);
                let _ = stream.set_nodelay(true);
                if let Ok(clone) = stream.try_clone() {
                    shared
                        .sockets
                        .lock()
                        .unwrap_or_else(|p| p.into_inner())
                        .push(clone);
                }
                let s = Arc::clone(shared);
                workers.push(std::thread::spawn(move || serve(stream, &s)));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    for w in workers {
        let _ = w.join();
    }
}

fn serve_reports(mut stream: TcpStream, shared: &Shared) {
    let period = shared.config.report_period;
    let mut next = Instant::now();
    while !shared.stop.load(Ordering::SeqCst) && !shared.dead.load(Ordering::SeqCst) {
        // A queued stale report takes this period's place, alone: the client reads it as
        // the newest report until the next one.
        let bytes = {
            let mut s = shared.lock();
            match s.stale_report.take() {
                Some((b, true)) => b,
                other => {
                    s.stale_report = other;
                    s.report().encode()
                }
            }
        };
        if stream.write_all(&bytes).is_err() {
            return;
        }
        next += period;
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        } else {
            next = Instant::now();
        }
    }
}

fn serve_commands(mut stream: TcpStream, shared: &Shared) {
    let _ = stream.set_read_timeout(Some(Duration::from_millis(100)));
    let mut buffer: Vec<u8> = Vec::new();
    let mut chunk = [0u8; 1024];
    while !shared.stop.load(Ordering::SeqCst) && !shared.dead.load(Ordering::SeqCst) {
        match stream.read(&mut chunk) {
            Ok(0) => return,
            Ok(n) => buffer.extend_from_slice(&chunk[..n]),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue;
            }
            Err(_) => return,
        }
        while buffer.len() >= 6 {
            let header = Header::parse([
                buffer[0], buffer[1], buffer[2], buffer[3], buffer[4], buffer[5],
            ]);
            let total = 6 + usize::from(header.length);
            if buffer.len() < total {
                break;
            }
            let body: Vec<u8> = buffer[6..total].to_vec();
            buffer.drain(..total);
            if header.protocol == 1 || body.is_empty() {
                shared.lock().heartbeats += 1;
                continue;
            }
            let reply = handle(shared, header, body[0], &body[1..]);
            if stream.write_all(&reply).is_err() {
                return;
            }
            if body[0] == reg::MOVE_LINE
                && let Some((_, answered)) = shared.lock().stale_report.as_mut()
            {
                *answered = true;
            }
        }
    }
}

fn handle(shared: &Shared, header: Header, register: u8, params: &[u8]) -> Vec<u8> {
    let now = Instant::now();
    let mut s = shared.lock();
    let mut invalid = false;
    let mut out: Vec<u8> = Vec::new();
    let command = match register {
        reg::MOTION_EN if params.len() >= 2 => {
            let enable = params[1] != 0;
            s.motors_on = enable;
            if !enable {
                s.halt();
            }
            ArmCommand::MotionEnable {
                axis: params[0],
                enable,
            }
        }
        reg::SET_MODE if !params.is_empty() => {
            s.mode = params[0];
            ArmCommand::SetMode(params[0])
        }
        reg::SET_STATE if !params.is_empty() => {
            match params[0] {
                0 => {
                    if s.motors_on && s.error_code == 0 && s.state >= 3 {
                        s.state = 0;
                    }
                }
                3 => s.state = 3,
                4 => s.halt(),
                _ => invalid = true,
            }
            ArmCommand::SetState(params[0])
        }
        reg::MOVE_LINE if params.len() >= 36 => {
            let v = frame::bytes_to_f32s(&params[..36]);
            let mut to = [0.0f32; 6];
            to.copy_from_slice(&v[..6]);
            let ready = s.motors_on && s.error_code == 0 && s.state < 3;
            if ready {
                if s.motion.is_some() {
                    s.queue.push_back((to, v[6]));
                } else {
                    s.start_motion(to, v[6], now);
                }
            }
            ArmCommand::MoveLine {
                pose_mm_rad: to,
                speed_mm_s: v[6],
                acc_mm_s2: v[7],
            }
        }
        reg::CLEAN_ERR => {
            s.error_code = 0;
            ArmCommand::CleanError
        }
        reg::CLEAN_WAR => {
            s.warn_code = 0;
            ArmCommand::CleanWarning
        }
        reg::GET_VERSION => {
            let mut v = shared.config.version.as_bytes().to_vec();
            v.resize(40, 0);
            out = v;
            ArmCommand::Get(register)
        }
        reg::GET_STATE => {
            out = vec![s.state];
            ArmCommand::Get(register)
        }
        reg::GET_CMDNUM => {
            out = s.cmdnum().to_be_bytes().to_vec();
            ArmCommand::Get(register)
        }
        reg::GET_ERROR => {
            out = vec![s.error_code, s.warn_code];
            ArmCommand::Get(register)
        }
        reg::GET_TCP_POSE => {
            out = frame::f32s_to_bytes(&s.pose);
            ArmCommand::Get(register)
        }
        reg::GET_JOINT_POS => {
            out = frame::f32s_to_bytes(&s.joints);
            ArmCommand::Get(register)
        }
        _ => {
            out = vec![0; 64];
            ArmCommand::Unknown(register)
        }
    };
    s.log.push(ArmRecord { at: now, command });
    let mut state = s.state_byte();
    if invalid {
        state |= frame::STATE_BIT_INVALID;
    }
    frame::encode_reply(header.trans_id, header.protocol, register, state, &out)
}
