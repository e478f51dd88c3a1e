//! The emergency stop: everything that must stop on any way out of a run (the hand's torque
//! and, on the full rig, the arm), and its installation on SIGINT/SIGTERM and on panic.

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
    thread: Option<std::thread::JoinHandle<()>>,
}

impl SignalStop {
    /// Stops listening (the signals get their default action again once the thread ends).
    pub fn uninstall(mut self) {
        self.close();
    }

    fn close(&mut self) {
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

/// On SIGINT or SIGTERM: the arm stopped (when there is one) and torque off on every servo,
/// then the signal's default action (the process ends as it would have, so a trial file stays
/// `.partial` and finished trials are untouched). Uses `signal-hook`'s self-pipe thread, so
/// the writes run on an ordinary thread, not in a signal handler.
pub fn install_stop_on_signals(
    stop: impl Into<EmergencyStop>,
) -> Result<SignalStop, std::io::Error> {
    let handle = stop.into();
    use signal_hook::consts::{SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])?;
    let signal_handle = signals.handle();
    let thread = std::thread::Builder::new()
        .name("emergency-stop".into())
        .spawn(move || {
            if let Some(signal) = signals.forever().next() {
                let _ = handle.engage();
                let _ = signal_hook::low_level::emulate_default_handler(signal);
            }
        })?;
    Ok(SignalStop {
        handle: signal_handle,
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
