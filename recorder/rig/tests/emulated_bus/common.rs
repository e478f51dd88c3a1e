use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use softspin_emulators::dynamixel::{Emulator, EmulatorConfig, WireRecord};
use softspin_rig::HandConfig;
use softspin_rig::hand::control_table::{self as ct, Register};

/// The MOE lab's bus speed.
pub const BAUD: u32 = 57_600;

/// Tests whose timing is asserted run one at a time (the machine may have two cores).
pub fn timing() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

/// A six-servo emulated hand and the default `[hand]` table for it.
pub fn hand_bus() -> (Emulator, HandConfig) {
    hand_bus_at(BAUD)
}

/// The same at another baud rate.
pub fn hand_bus_at(baud: u32) -> (Emulator, HandConfig) {
    let emulator = Emulator::start(EmulatorConfig::moe_hand(baud)).unwrap();
    let config = HandConfig::with_defaults(emulator.port_path(), baud);
    (emulator, config)
}

/// Register writes in the log, in order: `(record index, id, address, data)`.
pub fn writes(log: &[WireRecord]) -> Vec<(usize, u8, u16, Vec<u8>)> {
    log.iter()
        .enumerate()
        .flat_map(|(i, r)| r.writes().into_iter().map(move |(id, a, d)| (i, id, a, d)))
        .collect()
}

/// Writes of `register` with `value` in the log: `(record index, id)`.
pub fn writes_of(log: &[WireRecord], register: Register, value: i64) -> Vec<(usize, u8)> {
    log.iter()
        .enumerate()
        .flat_map(|(i, r)| {
            r.register_writes(register)
                .into_iter()
                .filter(move |(_, v)| *v == value)
                .map(move |(id, _)| (i, id))
        })
        .collect()
}

/// Waits until `f` holds or `timeout` passes; returns whether it held.
pub fn eventually(timeout: Duration, mut f: impl FnMut() -> bool) -> bool {
    let until = Instant::now() + timeout;
    loop {
        if f() {
            return true;
        }
        if Instant::now() > until {
            return false;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Whether every listed servo's torque is off in the emulator.
pub fn torque_off_on(emulator: &Emulator, ids: &[u8]) -> bool {
    ids.iter()
        .all(|&id| emulator.register(id, ct::TORQUE_ENABLE) == Some(0))
}

/// The goal tick the rig file's conventions give: neutral + sign * deg * 4096 / 360.
pub fn expected_tick(neutral: i32, direction: i32, deg: f64) -> f64 {
    f64::from(neutral) + f64::from(direction) * deg * 4096.0 / 360.0
}
