//! [`XArmClient`]: commands on the command port, the real report stream read on a thread,
//! heartbeats on another.

use std::io::{Read, Write};
use std::net::{Shutdown, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::codes;
use super::frame::{self, Header, RealReport, reg};

/// A pose of the TCP in the xArm's own units: millimetres and degrees.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// x, mm.
    pub x_mm: f64,
    /// y, mm.
    pub y_mm: f64,
    /// z, mm.
    pub z_mm: f64,
    /// Roll, degrees.
    pub roll_deg: f64,
    /// Pitch, degrees.
    pub pitch_deg: f64,
    /// Yaw, degrees.
    pub yaw_deg: f64,
}

impl Pose {
    /// The wire's values: mm and radians.
    pub fn to_wire(&self) -> [f32; 6] {
        [
            self.x_mm as f32,
            self.y_mm as f32,
            self.z_mm as f32,
            self.roll_deg.to_radians() as f32,
            self.pitch_deg.to_radians() as f32,
            self.yaw_deg.to_radians() as f32,
        ]
    }

    /// From the wire's values (mm and radians).
    pub fn from_wire(v: &[f32; 6]) -> Self {
        Self {
            x_mm: f64::from(v[0]),
            y_mm: f64::from(v[1]),
            z_mm: f64::from(v[2]),
            roll_deg: f64::from(v[3]).to_degrees(),
            pitch_deg: f64::from(v[4]).to_degrees(),
            yaw_deg: f64::from(v[5]).to_degrees(),
        }
    }

    /// Straight-line distance to `other`, mm.
    pub fn distance_mm(&self, other: &Pose) -> f64 {
        ((self.x_mm - other.x_mm).powi(2)
            + (self.y_mm - other.y_mm).powi(2)
            + (self.z_mm - other.z_mm).powi(2))
        .sqrt()
    }

    /// The largest difference of roll, pitch or yaw to `other`, degrees, wrapped to [0, 180].
    pub fn max_angle_error_deg(&self, other: &Pose) -> f64 {
        let wrap = |d: f64| {
            let r = d.rem_euclid(360.0);
            if r > 180.0 { 360.0 - r } else { r }
        };
        wrap(self.roll_deg - other.roll_deg)
            .max(wrap(self.pitch_deg - other.pitch_deg))
            .max(wrap(self.yaw_deg - other.yaw_deg))
    }
}

/// How close [`XArmClient::wait_until_reached`] must see the TCP to the target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerance {
    /// Position, mm.
    pub position_mm: f64,
    /// Each of roll, pitch, yaw, degrees.
    pub angle_deg: f64,
}

/// One report frame in the client's units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmReport {
    /// When it arrived.
    pub received: Instant,
    /// Controller state (1 moving, 2 sleeping, 3 paused, 4 stopped, 0 ready).
    pub state: u8,
    /// Controller mode.
    pub mode: u8,
    /// Motion commands queued.
    pub cmdnum: u16,
    /// Joint angles, degrees.
    pub joints_deg: [f64; 7],
    /// TCP pose.
    pub pose: Pose,
}

/// A controller error or warning code with the SDK's text for it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ControllerCode {
    /// The code (0 = none).
    pub code: u8,
    /// Its title and advice, or "unknown code" when the SDK's table lacks it.
    pub message: String,
}

/// The error and warning codes at once (`GET_ERROR`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ErrorWarning {
    /// The error.
    pub error: ControllerCode,
    /// The warning.
    pub warning: ControllerCode,
}

/// The controller's text for an error code.
pub fn error_message(code: u8) -> String {
    lookup(codes::ERRORS, code, "error")
}

/// The controller's text for a warning code.
pub fn warning_message(code: u8) -> String {
    lookup(codes::WARNINGS, code, "warning")
}

fn lookup(table: &[(u8, &str, &str)], code: u8, kind: &str) -> String {
    if code == 0 {
        return format!("no {kind}");
    }
    match table.iter().find(|(c, _, _)| *c == code) {
        Some((_, title, "")) => (*title).to_owned(),
        Some((_, title, advice)) => format!("{title} ({advice})"),
        None => format!("unknown {kind} code"),
    }
}

/// A failure talking to the xArm.
#[derive(Debug, thiserror::Error)]
pub enum XArmError {
    /// The TCP connection could not be opened.
    #[error("xArm {arm}: cannot connect to the {port_name} port: {source}")]
    Connect {
        /// host:port.
        arm: String,
        /// "command" or "report".
        port_name: &'static str,
        /// The socket error.
        #[source]
        source: std::io::Error,
    },
    /// A connection broke or closed.
    #[error("xArm {arm}: the {port_name} connection was lost: {reason}")]
    ConnectionLost {
        /// host:port of the command port.
        arm: String,
        /// "command" or "report".
        port_name: &'static str,
        /// What was seen.
        reason: String,
    },
    /// A command failed on the socket.
    #[error("xArm {arm}: register {register}: {source}")]
    Io {
        /// host:port.
        arm: String,
        /// The register of the command.
        register: u8,
        /// The socket error.
        #[source]
        source: std::io::Error,
    },
    /// A reply did not match the request.
    #[error("xArm {arm}: register {register}: bad reply: {detail}")]
    BadReply {
        /// host:port.
        arm: String,
        /// The register of the command.
        register: u8,
        /// What was wrong.
        detail: String,
    },
    /// The controller refused a command as invalid (state bit 0x08).
    #[error("xArm {arm}: register {register}: the controller calls the command invalid")]
    Invalid {
        /// host:port.
        arm: String,
        /// The register.
        register: u8,
    },
    /// The controller is in an error state.
    #[error("xArm {arm}: controller error {code}: {message}")]
    Controller {
        /// host:port.
        arm: String,
        /// The error code.
        code: u8,
        /// The SDK's text for it.
        message: String,
    },
    /// The arm stopped (state 4 or 5) with no error code while a move was awaited.
    #[error("xArm {arm}: stopped (state {state}) before reaching the target")]
    Stopped {
        /// host:port.
        arm: String,
        /// The reported state.
        state: u8,
    },
    /// The target was not reached in time.
    #[error(
        "xArm {arm}: target not reached within {timeout_ms} ms (last pose {last:?}, state {state})"
    )]
    Timeout {
        /// host:port.
        arm: String,
        /// The timeout, ms.
        timeout_ms: u128,
        /// The last pose reported, if any.
        last: Option<Pose>,
        /// The last state reported (255 if none).
        state: u8,
    },
}

/// Connection settings.
#[derive(Debug, Clone)]
pub struct ClientConfig {
    /// Host name or address.
    pub host: String,
    /// Command port (502 on a real controller).
    pub port: u16,
    /// Real report port (30003 on a real controller).
    pub report_port: u16,
    /// Connect and reply timeout.
    pub timeout: Duration,
    /// Heartbeat period (the SDK's is 1 s).
    pub heartbeat_period: Duration,
}

impl ClientConfig {
    /// The real controller's ports on `host`.
    pub fn new(host: impl Into<String>) -> Self {
        Self {
            host: host.into(),
            port: 502,
            report_port: 30003,
            timeout: Duration::from_secs(2),
            heartbeat_period: Duration::from_secs(1),
        }
    }
}

#[derive(Debug, Default)]
struct ReportShared {
    latest: Option<ArmReport>,
    count: u64,
    closed: Option<String>,
}

struct Reports {
    state: Mutex<ReportShared>,
    changed: Condvar,
}

impl Reports {
    fn lock(&self) -> MutexGuard<'_, ReportShared> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// A client of one xArm controller.
pub struct XArmClient {
    arm: String,
    /// Host and command port, for [`ArmStop`]'s fresh connection.
    host: String,
    port: u16,
    writer: Arc<Mutex<TcpStream>>,
    reader: TcpStream,
    trans_id: u16,
    protocol: u16,
    reports: Arc<Reports>,
    report_socket: TcpStream,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

fn connect(
    host: &str,
    port: u16,
    timeout: Duration,
    arm: &str,
    port_name: &'static str,
) -> Result<TcpStream, XArmError> {
    let err = |source| XArmError::Connect {
        arm: arm.to_owned(),
        port_name,
        source,
    };
    let addrs: Vec<_> = (host, port).to_socket_addrs().map_err(err)?.collect();
    let mut last = std::io::Error::new(std::io::ErrorKind::NotFound, "no address");
    for addr in addrs {
        match TcpStream::connect_timeout(&addr, timeout) {
            Ok(s) => {
                let _ = s.set_nodelay(true);
                return Ok(s);
            }
            Err(e) => last = e,
        }
    }
    Err(err(last))
}

impl XArmClient {
    /// Opens the command and report connections and starts the report and heartbeat threads.
    pub fn connect(config: &ClientConfig) -> Result<Self, XArmError> {
        let arm = format!("{}:{}", config.host, config.port);
        let command = connect(&config.host, config.port, config.timeout, &arm, "command")?;
        let report = connect(
            &config.host,
            config.report_port,
            config.timeout,
            &arm,
            "report",
        )?;
        let io = |source| XArmError::Connect {
            arm: arm.clone(),
            port_name: "command",
            source,
        };
        command.set_read_timeout(Some(config.timeout)).map_err(io)?;
        let reader = command.try_clone().map_err(io)?;
        let writer = Arc::new(Mutex::new(command));
        let reports = Arc::new(Reports {
            state: Mutex::new(ReportShared::default()),
            changed: Condvar::new(),
        });
        let stop = Arc::new(AtomicBool::new(false));
        let report_socket = report.try_clone().map_err(|source| XArmError::Connect {
            arm: arm.clone(),
            port_name: "report",
            source,
        })?;
        let mut threads = Vec::new();
        {
            let reports = Arc::clone(&reports);
            threads.push(std::thread::spawn(move || read_reports(report, &reports)));
        }
        {
            let writer = Arc::clone(&writer);
            let stop = Arc::clone(&stop);
            let period = config.heartbeat_period;
            threads.push(std::thread::spawn(move || {
                heartbeat(&writer, &stop, period)
            }));
        }
        Ok(Self {
            arm,
            host: config.host.clone(),
            port: config.port,
            writer,
            reader,
            trans_id: 1,
            protocol: frame::PROTOCOL_PRIVATE,
            reports,
            report_socket,
            stop,
            threads,
        })
    }

    /// `host:port` of the command port, as errors name the arm.
    pub fn arm(&self) -> &str {
        &self.arm
    }

    fn lost(&self, port_name: &'static str, reason: impl Into<String>) -> XArmError {
        XArmError::ConnectionLost {
            arm: self.arm.clone(),
            port_name,
            reason: reason.into(),
        }
    }

    /// Sends one command and returns the reply's state byte and params.
    fn command(&mut self, register: u8, params: &[u8]) -> Result<(u8, Vec<u8>), XArmError> {
        let trans_id = self.trans_id;
        self.trans_id = if self.trans_id == u16::MAX {
            1
        } else {
            self.trans_id + 1
        };
        let request = frame::encode_request(trans_id, self.protocol, register, params);
        let io = |arm: &str, source: std::io::Error| {
            if matches!(
                source.kind(),
                std::io::ErrorKind::UnexpectedEof
                    | std::io::ErrorKind::ConnectionReset
                    | std::io::ErrorKind::ConnectionAborted
                    | std::io::ErrorKind::BrokenPipe
            ) {
                XArmError::ConnectionLost {
                    arm: arm.to_owned(),
                    port_name: "command",
                    reason: source.to_string(),
                }
            } else {
                XArmError::Io {
                    arm: arm.to_owned(),
                    register,
                    source,
                }
            }
        };
        {
            let mut w = self.writer.lock().unwrap_or_else(|p| p.into_inner());
            w.write_all(&request).map_err(|e| io(&self.arm, e))?;
        }
        loop {
            let mut head = [0u8; 6];
            self.reader
                .read_exact(&mut head)
                .map_err(|e| io(&self.arm, e))?;
            let header = Header::parse(head);
            let mut body = vec![0u8; usize::from(header.length)];
            self.reader
                .read_exact(&mut body)
                .map_err(|e| io(&self.arm, e))?;
            // Other traffic on the connection (motion feedback frames of newer firmware,
            // register 0xFF) is skipped, as the SDK skips frames of another transaction.
            if header.trans_id != trans_id {
                continue;
            }
            let bad = |detail: String| XArmError::BadReply {
                arm: self.arm.clone(),
                register,
                detail,
            };
            if body.len() < 2 {
                return Err(bad(format!("{} bytes after the header", body.len())));
            }
            if body[0] != register {
                return Err(bad(format!("reply for register {}", body[0])));
            }
            let state = body[1];
            if state & frame::STATE_BIT_INVALID != 0 {
                return Err(XArmError::Invalid {
                    arm: self.arm.clone(),
                    register,
                });
            }
            return Ok((state, body[2..].to_vec()));
        }
    }

    /// A command that must not run while the controller has an error: an error bit in the
    /// reply becomes [`XArmError::Controller`] with the code read back.
    fn checked(&mut self, register: u8, params: &[u8]) -> Result<Vec<u8>, XArmError> {
        let (state, params) = self.command(register, params)?;
        if state & frame::STATE_BIT_ERROR != 0 {
            return Err(self.controller_error()?);
        }
        Ok(params)
    }

    fn controller_error(&mut self) -> Result<XArmError, XArmError> {
        let ew = self.error_warning()?;
        Ok(XArmError::Controller {
            arm: self.arm.clone(),
            code: ew.error.code,
            message: ew.error.message,
        })
    }

    fn need(&self, register: u8, params: &[u8], n: usize) -> Result<(), XArmError> {
        if params.len() < n {
            return Err(XArmError::BadReply {
                arm: self.arm.clone(),
                register,
                detail: format!("{} reply bytes, want {n}", params.len()),
            });
        }
        Ok(())
    }

    /// The controller's version string (`GET_VERSION`).
    pub fn version(&mut self) -> Result<String, XArmError> {
        let (_, params) = self.command(reg::GET_VERSION, &[])?;
        let end = params.iter().position(|b| *b == 0).unwrap_or(params.len());
        Ok(String::from_utf8_lossy(&params[..end]).trim().to_owned())
    }

    /// The controller state (`GET_STATE`: 0 ready, 1 moving, 2 sleeping, 3 paused, 4 stopped).
    pub fn state(&mut self) -> Result<u8, XArmError> {
        let (_, params) = self.command(reg::GET_STATE, &[])?;
        self.need(reg::GET_STATE, &params, 1)?;
        Ok(params[0])
    }

    /// The error and warning codes, decoded (`GET_ERROR`).
    pub fn error_warning(&mut self) -> Result<ErrorWarning, XArmError> {
        let (_, params) = self.command(reg::GET_ERROR, &[])?;
        self.need(reg::GET_ERROR, &params, 2)?;
        Ok(ErrorWarning {
            error: ControllerCode {
                code: params[0],
                message: error_message(params[0]),
            },
            warning: ControllerCode {
                code: params[1],
                message: warning_message(params[1]),
            },
        })
    }

    /// Clears the controller's error (`CLEAN_ERR`); motion needs enabling and state 0 after.
    pub fn clean_error(&mut self) -> Result<(), XArmError> {
        self.command(reg::CLEAN_ERR, &[]).map(|_| ())
    }

    /// Clears the controller's warning (`CLEAN_WAR`).
    pub fn clean_warning(&mut self) -> Result<(), XArmError> {
        self.command(reg::CLEAN_WAR, &[]).map(|_| ())
    }

    /// Enables (or disables) all joints' motors (`MOTION_EN`, axis 8).
    pub fn motion_enable(&mut self, enable: bool) -> Result<(), XArmError> {
        self.checked(reg::MOTION_EN, &[8, u8::from(enable)])
            .map(|_| ())
    }

    /// Sets the mode (`SET_MODE`; 0 is position mode, the one used here).
    pub fn set_mode(&mut self, mode: u8) -> Result<(), XArmError> {
        self.checked(reg::SET_MODE, &[mode]).map(|_| ())
    }

    /// Sets the state (`SET_STATE`): 0 ready to move.
    pub fn set_state(&mut self, state: u8) -> Result<(), XArmError> {
        self.checked(reg::SET_STATE, &[state]).map(|_| ())
    }

    /// Stops the arm (`SET_STATE` 4); sent even while the controller reports an error.
    pub fn stop(&mut self) -> Result<(), XArmError> {
        self.command(reg::SET_STATE, &[4]).map(|_| ())
    }

    /// Queues a linear move of the TCP to `target` (`MOVE_LINE`), at most `speed_mm_s` and
    /// `acc_mm_s2`. Returns once the controller accepts it; see [`Self::wait_until_reached`].
    pub fn move_line(
        &mut self,
        target: &Pose,
        speed_mm_s: f64,
        acc_mm_s2: f64,
    ) -> Result<(), XArmError> {
        let mut values = target.to_wire().to_vec();
        values.extend([speed_mm_s as f32, acc_mm_s2 as f32, 0.0]);
        let (state, _) = self.command(reg::MOVE_LINE, &frame::f32s_to_bytes(&values))?;
        if state & frame::STATE_BIT_ERROR != 0 {
            return Err(self.controller_error()?);
        }
        if state & frame::STATE_BIT_NOT_READY != 0 {
            let state = self.state()?;
            return Err(XArmError::Stopped {
                arm: self.arm.clone(),
                state,
            });
        }
        Ok(())
    }

    /// The TCP pose (`GET_TCP_POSE`).
    pub fn tcp_pose(&mut self) -> Result<Pose, XArmError> {
        let (_, params) = self.command(reg::GET_TCP_POSE, &[])?;
        self.need(reg::GET_TCP_POSE, &params, 24)?;
        let f = frame::bytes_to_f32s(&params[..24]);
        let mut v = [0.0; 6];
        v.copy_from_slice(&f);
        Ok(Pose::from_wire(&v))
    }

    /// The joint positions, degrees (`GET_JOINT_POS`, 7 values; unused joints read 0).
    pub fn joint_positions_deg(&mut self) -> Result<[f64; 7], XArmError> {
        let (_, params) = self.command(reg::GET_JOINT_POS, &[])?;
        self.need(reg::GET_JOINT_POS, &params, 28)?;
        let f = frame::bytes_to_f32s(&params[..28]);
        let mut out = [0.0; 7];
        for (o, v) in out.iter_mut().zip(f) {
            *o = f64::from(v).to_degrees();
        }
        Ok(out)
    }

    /// The newest report, and how many have arrived.
    pub fn latest_report(&self) -> (Option<ArmReport>, u64) {
        let s = self.reports.lock();
        (s.latest, s.count)
    }

    /// The newest report, or why the stream is unusable: closed (the connection was lost) or
    /// silent for longer than `max_age` (a cable pulled leaves the socket open).
    pub fn fresh_report(&self, max_age: Duration) -> Result<ArmReport, XArmError> {
        let s = self.reports.lock();
        if let Some(reason) = &s.closed {
            return Err(self.lost("report", reason.clone()));
        }
        match s.latest {
            Some(r) if r.received.elapsed() <= max_age => Ok(r),
            Some(r) => Err(self.lost(
                "report",
                format!(
                    "no report for {} ms (the stream sends one every few ms)",
                    r.received.elapsed().as_millis()
                ),
            )),
            None => Err(self.lost("report", "no report received")),
        }
    }

    /// A handle that stops the arm from any thread (signals, panics, a lost connection).
    pub fn stop_handle(&self) -> ArmStop {
        ArmStop {
            arm: self.arm.clone(),
            host: self.host.clone(),
            port: self.port,
            protocol: self.protocol,
            writer: Arc::clone(&self.writer),
            reports: Arc::clone(&self.reports),
        }
    }

    /// Waits, on the report stream, for a report newer than the call.
    pub fn next_report(&self, timeout: Duration) -> Result<ArmReport, XArmError> {
        self.wait_for_report(timeout, |r| Some(Ok(r)))?
            .map_err(|state| XArmError::Stopped {
                arm: self.arm.clone(),
                state,
            })
    }

    /// Waits on the report stream, through reports newer than the call, until `judge` gives a
    /// verdict (`Ok(report)` done, `Err(state)` a fault), the report connection closes, or
    /// `timeout` passes.
    fn wait_for_report(
        &self,
        timeout: Duration,
        mut judge: impl FnMut(ArmReport) -> Option<Result<ArmReport, u8>>,
    ) -> Result<Result<ArmReport, u8>, XArmError> {
        let deadline = Instant::now() + timeout;
        let mut s = self.reports.lock();
        let seen = s.count;
        loop {
            if let Some(reason) = &s.closed {
                return Err(self.lost("report", reason.clone()));
            }
            if s.count > seen
                && let Some(r) = s.latest
                && let Some(verdict) = judge(r)
            {
                return Ok(verdict);
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(XArmError::Timeout {
                    arm: self.arm.clone(),
                    timeout_ms: timeout.as_millis(),
                    last: s.latest.map(|r| r.pose),
                    state: s.latest.map_or(255, |r| r.state),
                });
            }
            s = self
                .reports
                .changed
                .wait_timeout(s, deadline - now)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    /// Waits until a report shows the TCP within `tolerance` of `target` and the arm no
    /// longer moving (state other than 1). A report in state 4 or 5 (stopped), confirmed by
    /// the state asked on the command connection, or the report connection closing, ends the
    /// wait with the fault: the controller's error code and its
    /// message when it has one ([`XArmError::Controller`]), else [`XArmError::Stopped`] or
    /// [`XArmError::ConnectionLost`].
    pub fn wait_until_reached(
        &mut self,
        target: &Pose,
        tolerance: Tolerance,
        timeout: Duration,
    ) -> Result<ArmReport, XArmError> {
        let deadline = Instant::now() + timeout;
        let fault = loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let verdict = self.wait_for_report(left, |r| {
                if r.state >= 4 {
                    Some(Err(r.state))
                } else if r.state != 1
                    && r.pose.distance_mm(target) <= tolerance.position_mm
                    && r.pose.max_angle_error_deg(target) <= tolerance.angle_deg
                {
                    Some(Ok(r))
                } else {
                    None
                }
            })?;
            match verdict {
                Ok(r) => return Ok(r),
                // A report sent before the controller took the move can still be on its way
                // and show the state before it (regression: a loaded machine read "stopped"
                // from one sent before `SET_STATE 0`). The state asked on the command
                // connection, answered after the move, decides, as the official SDK's
                // `wait_move` asks it.
                Err(_) => match self.state()? {
                    state if state >= 4 => break state,
                    _ => continue,
                },
            }
        };
        let ew = self.error_warning()?;
        if ew.error.code != 0 {
            return Err(XArmError::Controller {
                arm: self.arm.clone(),
                code: ew.error.code,
                message: ew.error.message,
            });
        }
        Err(XArmError::Stopped {
            arm: self.arm.clone(),
            state: fault,
        })
    }
}

/// The transaction id [`ArmStop`] sends with (the client's own commands skip replies with
/// another id, so a stop sent from another thread does not confuse a command in flight).
pub const STOP_TRANS_ID: u16 = 0;

/// How long [`ArmStop::engage`] waits for the command connection, and for a fresh one.
pub const STOP_WAIT: Duration = Duration::from_millis(100);

/// Stops one xArm (`SET_STATE` 4) from any thread: on the client's command connection, or,
/// when that is lost or busy, on a fresh one.
#[derive(Clone)]
pub struct ArmStop {
    arm: String,
    host: String,
    port: u16,
    protocol: u16,
    writer: Arc<Mutex<TcpStream>>,
    reports: Arc<Reports>,
}

impl std::fmt::Debug for ArmStop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ArmStop")
            .field("arm", &self.arm)
            .finish_non_exhaustive()
    }
}

/// How [`ArmStop::engage`] reached the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopRoute {
    /// On the client's command connection.
    Connection,
    /// On a fresh connection (the client's was lost or busy).
    FreshConnection,
}

impl ArmStop {
    /// `host:port` of the arm.
    pub fn arm(&self) -> &str {
        &self.arm
    }

    /// Sends `SET_STATE` 4 (no reply awaited: the request is what stops the arm). Tries the
    /// client's connection (waiting at most [`STOP_WAIT`] for it) unless its report stream
    /// has closed (the controller dropped the client), then a fresh one.
    pub fn engage(&self) -> Result<StopRoute, XArmError> {
        if self.reports.lock().closed.is_some() {
            return self.engage_fresh();
        }
        let request = frame::encode_request(STOP_TRANS_ID, self.protocol, reg::SET_STATE, &[4]);
        let until = Instant::now() + STOP_WAIT;
        loop {
            match self.writer.try_lock() {
                Ok(mut w) => {
                    if w.write_all(&request).and_then(|()| w.flush()).is_ok() {
                        return Ok(StopRoute::Connection);
                    }
                    break;
                }
                Err(std::sync::TryLockError::Poisoned(p)) => {
                    let mut w = p.into_inner();
                    if w.write_all(&request).is_ok() {
                        return Ok(StopRoute::Connection);
                    }
                    break;
                }
                Err(std::sync::TryLockError::WouldBlock) if Instant::now() < until => {
                    std::thread::sleep(Duration::from_millis(1));
                }
                Err(std::sync::TryLockError::WouldBlock) => break,
            }
        }
        self.engage_fresh()
    }

    /// Sends `SET_STATE` 4 on a fresh connection to the command port (the client's is lost).
    pub fn engage_fresh(&self) -> Result<StopRoute, XArmError> {
        let request = frame::encode_request(STOP_TRANS_ID, self.protocol, reg::SET_STATE, &[4]);
        let mut fresh = connect(&self.host, self.port, STOP_WAIT, &self.arm, "command")?;
        fresh.write_all(&request).map_err(|source| XArmError::Io {
            arm: self.arm.clone(),
            register: reg::SET_STATE,
            source,
        })?;
        // Wait briefly for the reply, so the request is not lost to a reset as the socket
        // closes; a missing reply is not an error (the request went out).
        let _ = fresh.set_read_timeout(Some(STOP_WAIT));
        let mut reply = [0u8; 16];
        let _ = fresh.read(&mut reply);
        Ok(StopRoute::FreshConnection)
    }
}

/// Sends `SET_STATE` 4 (stop) to the controller at `host:port` on a connection of its own,
/// without bringing a client up: the stop a program that did not drive the arm sends after
/// the one that did died without stopping it (`softspin-record stop`).
pub fn stop_arm_at(host: &str, port: u16) -> Result<(), XArmError> {
    let arm = format!("{host}:{port}");
    let request =
        frame::encode_request(STOP_TRANS_ID, frame::PROTOCOL_PRIVATE, reg::SET_STATE, &[4]);
    let mut fresh = connect(host, port, STOP_WAIT, &arm, "command")?;
    fresh.write_all(&request).map_err(|source| XArmError::Io {
        arm: arm.clone(),
        register: reg::SET_STATE,
        source,
    })?;
    let _ = fresh.set_read_timeout(Some(STOP_WAIT));
    let mut reply = [0u8; 16];
    let _ = fresh.read(&mut reply);
    Ok(())
}

impl Drop for XArmClient {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        let _ = self.report_socket.shutdown(Shutdown::Both);
        let _ = self.reader.shutdown(Shutdown::Both);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

fn read_reports(mut socket: TcpStream, reports: &Reports) {
    let reason = loop {
        let mut len = [0u8; 4];
        if let Err(e) = socket.read_exact(&mut len) {
            break format!("report stream: {e}");
        }
        let total = u32::from_be_bytes(len) as usize;
        if !(frame::REAL_REPORT_LEN..=4096).contains(&total) {
            break format!("report frame of {total} bytes (not a real report, port 30003?)");
        }
        let mut frame_bytes = vec![0u8; total];
        frame_bytes[..4].copy_from_slice(&len);
        if let Err(e) = socket.read_exact(&mut frame_bytes[4..]) {
            break format!("report stream: {e}");
        }
        let Some(r) = RealReport::parse(&frame_bytes) else {
            break "short report frame".to_owned();
        };
        let mut joints_deg = [0.0; 7];
        for (o, v) in joints_deg.iter_mut().zip(r.joints_rad) {
            *o = f64::from(v).to_degrees();
        }
        let mut s = reports.lock();
        s.latest = Some(ArmReport {
            received: Instant::now(),
            state: r.state,
            mode: r.mode,
            cmdnum: r.cmdnum,
            joints_deg,
            pose: Pose::from_wire(&r.pose_mm_rad),
        });
        s.count += 1;
        drop(s);
        reports.changed.notify_all();
    };
    reports.lock().closed = Some(reason);
    reports.changed.notify_all();
}

fn heartbeat(writer: &Mutex<TcpStream>, stop: &AtomicBool, period: Duration) {
    let step = Duration::from_millis(20);
    let mut last = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        std::thread::sleep(step);
        if last.elapsed() >= period {
            last = Instant::now();
            let mut w = writer.lock().unwrap_or_else(|p| p.into_inner());
            if w.write_all(&frame::HEARTBEAT).is_err() {
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_decode_into_the_sdks_messages() {
        assert_eq!(error_message(0), "no error");
        assert!(error_message(1).starts_with("The Emergency Stop Button"));
        assert!(error_message(22).starts_with("Self-Collision Error ("));
        assert_eq!(error_message(250), "unknown error code");
        assert_eq!(warning_message(11), "Current controller cache is full");
        assert_eq!(warning_message(0), "no warning");
    }

    #[test]
    fn poses_go_to_the_wire_in_radians_and_compare_wrapped() {
        let p = Pose {
            x_mm: 1.0,
            y_mm: 2.0,
            z_mm: 3.0,
            roll_deg: 180.0,
            pitch_deg: -90.0,
            yaw_deg: 45.0,
        };
        let w = p.to_wire();
        assert!((w[3] - std::f32::consts::PI).abs() < 1e-6);
        assert!((w[4] + std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        let back = Pose::from_wire(&w);
        assert!(back.distance_mm(&p) < 1e-6 && back.max_angle_error_deg(&p) < 1e-4);
        let flipped = Pose {
            roll_deg: -180.0,
            ..p
        };
        assert!(flipped.max_angle_error_deg(&p) < 1e-9);
    }
}
