//! `softspin-hand-bench [CYCLES]`: round-trip latency of one Sync Write of six goals plus one
//! state Sync Read of six servos through the driver against the emulated bus, at 57600 and
//! 1000000 baud, and the servo-state rate achieved. The emulator paces its replies at the
//! baud rate (10 bits per byte) and the servos' return delay (500 us from the factory), so
//! the figures are wire time plus the host's overhead; a real USB adapter adds its own
//! latency (an FTDI latency timer of 1 to 16 ms per reply burst).

use std::time::{Duration, Instant};

use softspin_emulators::dynamixel::{Emulator, EmulatorConfig, wire_time};
use softspin_rig::hand::state_read;
use softspin_rig::{DynamixelHand, HandConfig};

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn bench(baud: u32, cycles: usize) -> Result<(), Box<dyn std::error::Error>> {
    let emulator = Emulator::start(EmulatorConfig::moe_hand(baud))?;
    let mut config = HandConfig::with_defaults(emulator.port_path(), baud);
    config.state_rate_hz = 1000.0; // read whenever asked
    let mut hand = DynamixelHand::open(&config)?;
    emulator.clear_wire_log();
    let mut round_trips_ms = Vec::with_capacity(cycles);
    for k in 0..cycles {
        let deg = if k % 2 == 0 { 5.0 } else { -5.0 };
        let t0 = Instant::now();
        hand.send_goals(&[deg, 0.0, -deg, 0.0, deg, 0.0])?;
        let reading = hand.poll_state()?;
        round_trips_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        if reading.is_none() {
            return Err("a state read was skipped".into());
        }
    }
    let log = emulator.wire_log();
    let writes = log.iter().filter(|r| r.is_sync_write()).count();
    let reads = log.iter().filter(|r| r.is_sync_read()).count();
    round_trips_ms.sort_by(f64::total_cmp);

    let rate_window = Duration::from_secs(2);
    let t0 = Instant::now();
    let mut state_reads = 0u32;
    while t0.elapsed() < rate_window {
        if hand.poll_state()?.is_some() {
            state_reads += 1;
        }
    }
    let rate_hz = f64::from(state_reads) / t0.elapsed().as_secs_f64();

    let write_bytes = 12 + 6 * 5 + 2;
    let read_bytes = state_read::instruction_bytes(6) + 6 * state_read::reply_bytes();
    let wire_ms = wire_time(write_bytes + read_bytes, baud).as_secs_f64() * 1e3;
    let delays_ms = 6.0 * 0.5;
    println!(
        "{baud:>8} baud: sync write + sync read of 6 servos over {cycles} cycles: median {:.2} ms, p95 {:.2} ms, max {:.2} ms",
        percentile(&round_trips_ms, 0.5),
        percentile(&round_trips_ms, 0.95),
        percentile(&round_trips_ms, 1.0),
    );
    println!(
        "{:>14}  wire time {wire_ms:.2} ms ({} + {} bytes) + return delays {delays_ms:.1} ms = {:.2} ms; on the wire: {writes} sync writes, {reads} sync reads",
        "",
        write_bytes,
        read_bytes,
        wire_ms + delays_ms,
    );
    println!(
        "{:>14}  servo-state rate, reads back to back: {rate_hz:.1} per second ({:.2} ms per read; wire {:.2} ms + delays {delays_ms:.1} ms)",
        "",
        1e3 / rate_hz,
        wire_time(read_bytes, baud).as_secs_f64() * 1e3,
    );
    Ok(())
}

fn main() -> std::process::ExitCode {
    let cycles = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(200);
    for baud in [57_600, 1_000_000] {
        if let Err(e) = bench(baud, cycles) {
            eprintln!("softspin-hand-bench: {baud} baud: {e}");
            return std::process::ExitCode::FAILURE;
        }
    }
    std::process::ExitCode::SUCCESS
}
