//! The emergency stop: everything that must stop on any way out of a run (the hand's torque
//! and, on the full rig, the arm), and its installation on SIGINT/SIGTERM and on panic.

use softspin_recorder::rig::RigError;

use crate::hand::torque_off::TorqueOff;

/// Everything that must stop on any way out: the hand's torque and, on the full rig, the arm.
#[derive(Debug, Clone)]
pub struct EmergencyStop {
    torque: TorqueOff,
    arm: Option<crate::arm::ArmStop>,
}

impl From<TorqueOff> for EmergencyStop {
    fn from(torque: TorqueOff) -> Self {
        EmergencyStop { torque, arm: None }
    }
}

impl EmergencyStop {
    /// The hand's torque and the arm.
    pub fn new(torque: TorqueOff, arm: Option<crate::arm::ArmStop>) -> Self {
        EmergencyStop { torque, arm }
    }

    /// Stops the arm (state 4) first, the heavier hazard, then turns torque off; both are
    /// tried whatever the first gives. Returns what failed, if anything.
    pub fn engage(&self) -> Vec<String> {
        let mut failed = Vec::new();
        if let Some(arm) = &self.arm
            && let Err(e) = arm.engage()
        {
            failed.push(format!("stopping the arm: {e}"));
        }
        if let Err(e) = self.torque.engage() {
            failed.push(format!("turning torque off: {e}"));
        }
        failed
    }
}

/// Installs a panic hook that stops the arm and turns torque off before the previous hook
/// runs (the panic is otherwise reported as before).
pub fn install_stop_on_panic(stop: impl Into<EmergencyStop>) {
    let stop = stop.into();
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let _ = stop.engage();
        previous(info);
    }));
}

/// The thread that turns torque off on SIGINT or SIGTERM; see [`install_stop_on_signals`].
#[derive(Debug)]
pub struct SignalStop {
    handle: signal_hook::iterator::Handle,
    /// Set when the run is over: a thread in its grace period returns without ending it.
    done: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl SignalStop {
    /// Stops listening (the signals get their default action again once the thread ends).
    pub fn uninstall(mut self) {
        self.close();
    }

    fn close(&mut self) {
        self.done.store(true, std::sync::atomic::Ordering::SeqCst);
        self.handle.close();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

impl Drop for SignalStop {
    fn drop(&mut self) {
        self.close();
    }
}

/// What the process does once a signal has stopped the rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AfterStop {
    /// The signal's default action at once (the process ends as it would have).
    EndNow,
    /// The signal noted as [`stop_request`], so the run's next rig call fails with it and the
    /// trial is closed as `.partial` naming it; the default action after `grace` if the run has
    /// not ended by then (it waits on the operator, say). The run ends itself with
    /// [`end_by_stop_signal`] once it has reported.
    LetTrialClose {
        /// The most the run gets to close its trial.
        grace: std::time::Duration,
    },
}

/// A stop asked of the run by a signal: which, and why, for the trial's fault.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StopRequest {
    /// SIGINT or SIGTERM.
    pub signal: i32,
    /// Who asked, in words: the signal, or the death of the process that started the run.
    pub reason: String,
}

static STOP_REQUEST: std::sync::Mutex<Option<StopRequest>> = std::sync::Mutex::new(None);
/// The pid of the parent whose death raised SIGTERM (0 when it did not).
static PARENT_DIED: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);

/// The stop a signal asked of this process, once one has (see [`AfterStop::LetTrialClose`]);
/// set before the rig is stopped, so whatever the stop makes a device report is blamed on it.
pub fn stop_request() -> Option<StopRequest> {
    STOP_REQUEST
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .clone()
}

fn set_stop_request(request: StopRequest) {
    *STOP_REQUEST.lock().unwrap_or_else(|p| p.into_inner()) = Some(request);
}

fn stop_error(request: &StopRequest, then: Option<&RigError>) -> RigError {
    let mut message = format!(
        "{}; the arm was stopped and torque turned off",
        request.reason
    );
    if let Some(e) = then {
        message.push_str(&format!(" (then: {e})"));
    }
    RigError::Device {
        device: "recorder",
        message,
        source: None,
    }
}

/// `Err` naming the stop once a signal has asked for one: what a real rig's calls return from
/// then on, so the trial ends as `.partial` with the reason as its fault and nothing moves again.
pub fn check_stop_request() -> Result<(), RigError> {
    match stop_request() {
        None => Ok(()),
        Some(r) => Err(stop_error(&r, None)),
    }
}

/// A rig call's failure, blamed on the stop when a signal has asked for one (the arm's stop
/// state, a bus read the signal interrupted: what the stop itself made the devices report).
pub fn blame_stop<T>(result: Result<T, RigError>) -> Result<T, RigError> {
    match (result, stop_request()) {
        (Err(e), Some(r)) => Err(stop_error(&r, Some(&e))),
        (result, _) => result,
    }
}

/// Ends the process by the stop's signal (its default action), so whoever waits on it sees it
/// die by that signal as it would have without the handler; returns when there was no stop.
pub fn end_by_stop_signal() {
    if let Some(r) = stop_request() {
        let _ = signal_hook::low_level::emulate_default_handler(r.signal);
    }
}

fn signal_name(signal: i32) -> &'static str {
    match signal {
        signal_hook::consts::SIGINT => "SIGINT",
        signal_hook::consts::SIGTERM => "SIGTERM",
        _ => "a signal",
    }
}

/// On SIGINT or SIGTERM: the arm stopped (when there is one) and torque off on every servo,
/// then what `after` says (the default action at once, or once the trial is closed). Uses
/// `signal-hook`'s self-pipe thread, so the writes run on an ordinary thread, not in a signal
/// handler.
pub fn install_stop_on_signals(
    stop: impl Into<EmergencyStop>,
    after: AfterStop,
) -> Result<SignalStop, std::io::Error> {
    let handle = stop.into();
    use signal_hook::consts::{SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])?;
    let signal_handle = signals.handle();
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let thread_done = done.clone();
    let thread = std::thread::Builder::new()
        .name("emergency-stop".into())
        .spawn(move || {
            let Some(signal) = signals.forever().next() else {
                return;
            };
            let AfterStop::LetTrialClose { grace } = after else {
                let _ = handle.engage();
                let _ = signal_hook::low_level::emulate_default_handler(signal);
                return;
            };
            let parent = PARENT_DIED.load(std::sync::atomic::Ordering::SeqCst);
            let mut reason = if parent != 0 {
                format!("the process that started this recorder (pid {parent}) died")
            } else {
                format!("stopped by {} (signal {signal})", signal_name(signal))
            };
            set_stop_request(StopRequest {
                signal,
                reason: reason.clone(),
            });
            let failed = handle.engage();
            if !failed.is_empty() {
                for f in failed {
                    reason.push_str(&format!("; {f}"));
                }
                set_stop_request(StopRequest { signal, reason });
            }
            let until = std::time::Instant::now() + grace;
            while std::time::Instant::now() < until {
                if thread_done.load(std::sync::atomic::Ordering::SeqCst) {
                    return;
                }
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
            let _ = signal_hook::low_level::emulate_default_handler(signal);
        })?;
    Ok(SignalStop {
        handle: signal_handle,
        done,
        thread: Some(thread),
    })
}

/// SIGINT and SIGTERM caught for a program that serves until stopped (`softspin-record
/// emulate-hand`): listen first, then make what the signal will stop, then [`Self::wait`].
#[derive(Debug)]
pub struct StopSignals {
    signals: signal_hook::iterator::Signals,
}

impl StopSignals {
    /// Starts catching SIGINT and SIGTERM (they no longer end the process by themselves).
    pub fn listen() -> Result<StopSignals, std::io::Error> {
        use signal_hook::consts::{SIGINT, SIGTERM};
        Ok(StopSignals {
            signals: signal_hook::iterator::Signals::new([SIGINT, SIGTERM])?,
        })
    }

    /// Blocks until one arrives; returns its number.
    pub fn wait(&mut self) -> i32 {
        self.signals
            .forever()
            .next()
            .unwrap_or(signal_hook::consts::SIGTERM)
    }
}

/// How often [`stop_when_parent_dies`] looks at its parent.
pub const PARENT_POLL: std::time::Duration = std::time::Duration::from_millis(20);

/// The process that started this one is gone already.
#[derive(Debug, thiserror::Error)]
#[error(
    "the process that started this recorder (pid {expected}) is gone (the parent is now pid \
     {now}); nothing was moved"
)]
pub struct ParentGone {
    /// The parent it was started by.
    pub expected: u32,
    /// Its parent now (1 or a subreaper: it was reparented).
    pub now: u32,
}

/// The recorder dies with whoever started it: from a thread, every [`PARENT_POLL`], this
/// process's parent is checked, and when it is no longer `parent_pid` (the parent died, however
/// it died: SIGKILL, a crash, the OOM killer; the process was reparented) this process gets
/// SIGTERM, whose handler ([`install_stop_on_signals`]) stops the arm and turns torque off.
/// Refused when the parent is gone already.
pub fn stop_when_parent_dies(parent_pid: u32) -> Result<(), ParentGone> {
    let now = std::os::unix::process::parent_id();
    if now != parent_pid {
        return Err(ParentGone {
            expected: parent_pid,
            now,
        });
    }
    std::thread::Builder::new()
        .name("parent-watch".into())
        .spawn(move || {
            loop {
                std::thread::sleep(PARENT_POLL);
                if std::os::unix::process::parent_id() != parent_pid {
                    PARENT_DIED.store(parent_pid, std::sync::atomic::Ordering::SeqCst);
                    let _ = signal_hook::low_level::raise(signal_hook::consts::SIGTERM);
                    return;
                }
            }
        })
        .map(drop)
        .map_err(|_| ParentGone {
            expected: parent_pid,
            now,
        })
}
