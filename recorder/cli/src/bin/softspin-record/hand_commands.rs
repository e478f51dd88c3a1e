//! The real hand's bring-up commands: `doctor` (check without moving), `hand` (a move by
//! deltas and back) and `emulate-hand` (an emulated bus on a pseudo-terminal).

use std::path::Path;
use std::time::Duration;

use anyhow::{Context, bail};
use softspin_emulators::dynamixel::{Emulator, EmulatorConfig};
use softspin_emulators::xarm::{XArmEmulator, XArmEmulatorConfig};
use softspin_rig::{
    AfterStop, DynamixelHand, RigFile, RigLocks, StopSignals, check, check_targets,
    install_stop_on_panic, install_stop_on_signals, move_and_return,
};
use softspin_schemas::action::SERVO_COUNT;

/// Longest hold or settle a bring-up move accepts, seconds.
const MAX_HOLD_S: f64 = 600.0;

/// `softspin-record doctor --rig RIG.toml`.
pub fn doctor(rig: &Path) -> anyhow::Result<()> {
    let rig_file = RigFile::load(rig)?;
    // A doctor's pings on a bus another program drives would garble both: refused at once.
    let _locks = RigLocks::take(&rig_file)?;
    let report = check(&rig_file.hand);
    println!(
        "hand bus {} at {} baud:",
        report.port.display(),
        report.baud
    );
    for line in report.lines() {
        println!("{line}");
    }
    let mut problems = report.problems();
    for device in [
        softspin_rig::doctor::check_arm(&rig_file),
        softspin_rig::doctor::check_camera(&rig_file),
    ] {
        for line in &device.lines {
            println!("{line}");
        }
        problems.extend(device.problems);
    }
    if problems.is_empty() {
        let mut healthy = vec![format!("the hand ({} servos)", report.servos.len())];
        if rig_file.arm.is_some() {
            healthy.push("the arm".into());
        }
        if rig_file.camera.is_some() {
            healthy.push("the camera".into());
        }
        eprintln!("healthy: {}", healthy.join(", "));
        return Ok(());
    }
    for p in &problems {
        eprintln!("problem: {p}");
    }
    bail!(
        "{} problem(s) on rig {:?}: {}",
        problems.len(),
        rig_file.name,
        problems.join("; ")
    )
}

fn parse_deltas(text: &str) -> anyhow::Result<[f64; SERVO_COUNT]> {
    let values: Vec<f64> = text
        .split(',')
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .with_context(|| format!("--deltas-deg: {v:?} is not a number of degrees"))
        })
        .collect::<Result<_, _>>()?;
    let deltas = <[f64; SERVO_COUNT]>::try_from(values.as_slice()).map_err(|_| {
        anyhow::anyhow!(
            "--deltas-deg has {} values; it needs {SERVO_COUNT}, one per servo in the action's order",
            values.len()
        )
    })?;
    Ok(deltas)
}

fn seconds(name: &str, value_s: f64) -> anyhow::Result<Duration> {
    if !(value_s.is_finite() && (0.0..=MAX_HOLD_S).contains(&value_s)) {
        bail!("{name} = {value_s} must be between 0 and {MAX_HOLD_S} seconds");
    }
    Ok(Duration::from_secs_f64(value_s))
}

/// `softspin-record hand --rig RIG.toml --deltas-deg a,b,c,d,e,f [--hold-s T]`.
pub fn bring_up(rig: &Path, deltas_deg: &str, hold_s: f64, settle_s: f64) -> anyhow::Result<()> {
    let rig_file = RigFile::load(rig)?;
    let _bus = softspin_rig::device_lock::hold_bus(&rig_file.hand.port)?;
    let deltas = parse_deltas(deltas_deg)?;
    let hold = seconds("--hold-s", hold_s)?;
    let settle = seconds("--settle-s", settle_s)?;
    // Refused before the bus is even opened.
    check_targets(&rig_file.hand, &deltas)?;
    check_targets(&rig_file.hand, &[0.0; SERVO_COUNT])?;
    let mut hand = DynamixelHand::open(&rig_file.hand)?;
    let signals = match install_stop_on_signals(hand.torque_off_handle(), AfterStop::EndNow) {
        Ok(s) => s,
        Err(e) => {
            let _ = hand.torque_off();
            return Err(
                anyhow::anyhow!(e).context("cannot catch SIGINT/SIGTERM; torque turned off")
            );
        }
    };
    install_stop_on_panic(hand.torque_off_handle());
    let ids = hand.config().ids();
    eprintln!(
        "moving the hand on {} by {deltas:?} deg, holding {hold_s} s, back to neutral",
        rig_file.hand.port.display()
    );
    let result = move_and_return(&mut hand, &deltas, hold, settle);
    // move_and_return turns torque off when it ends; on an error it may not have.
    let off = hand.torque_off();
    signals.uninstall();
    let report = result?;
    off.context("turning torque off after the move")?;
    for line in report.lines(&ids) {
        println!("{line}");
    }
    eprintln!("torque off on every servo ({} state reads)", report.reads);
    Ok(())
}

/// `softspin-record emulate-hand --link PATH [--baud B]`.
pub fn emulate(link: &Path, baud: u32) -> anyhow::Result<()> {
    if baud == 0 {
        bail!("--baud must be positive");
    }
    // Replacing the link of a bus a driver is using would pull it from under the driver.
    drop(softspin_rig::device_lock::hold_bus(link)?);
    // Listen first, so a Ctrl-C right after the link appears still removes it.
    let mut signals = StopSignals::listen().context("cannot catch SIGINT/SIGTERM")?;
    let emulator = Emulator::serve_on_link(EmulatorConfig::moe_hand(baud), link)?;
    eprintln!(
        "emulated MOE hand (six XL330-M288, ids 0..5, {baud} baud) on {} -> {}; Ctrl-C to stop",
        link.display(),
        emulator.port_path().display()
    );
    let signal = signals.wait();
    drop(emulator);
    eprintln!("stopped by signal {signal}; {} removed", link.display());
    Ok(())
}

/// `emulate-arm`: an emulated xArm controller on 127.0.0.1 until SIGINT or SIGTERM.
pub fn emulate_arm(port: u16, report_port: u16) -> anyhow::Result<()> {
    if port != 0 && port == report_port {
        bail!("--port and --report-port are both {port}; the controller needs two ports");
    }
    // An arm address a driver holds is refused (its port is in use, or about to be).
    if port != 0 {
        drop(softspin_rig::device_lock::hold_arm("127.0.0.1", port)?);
    }
    let mut signals = StopSignals::listen().context("cannot catch SIGINT/SIGTERM")?;
    let emulator = XArmEmulator::start_on(XArmEmulatorConfig::default(), port, report_port)?;
    eprintln!(
        "emulated xArm controller on 127.0.0.1: commands on port {}, reports on port {}; in the \
         rig file: [arm] host = \"127.0.0.1\", port = {}, report_port = {}; Ctrl-C to stop",
        emulator.port(),
        emulator.report_port(),
        emulator.port(),
        emulator.report_port()
    );
    let signal = signals.wait();
    let commands = emulator.log().len();
    drop(emulator);
    eprintln!("stopped by signal {signal} after {commands} commands");
    Ok(())
}

/// `stop`: torque off on every servo of the rig's hand and the arm stopped (state 4), sent
/// directly (no start-up, no checks that could refuse): what `softspin campaign` runs after
/// its recorder died without stopping the rig itself (SIGKILL). Both are tried whatever the
/// first gives; the rig's devices are locked first, as for any driver.
pub fn stop(rig: &Path) -> anyhow::Result<()> {
    let rig_file = RigFile::load(rig)?;
    let _locks = RigLocks::take(&rig_file)?;
    let mut failed = Vec::new();
    let ids = rig_file.hand.ids();
    let packet = softspin_rig::hand::torque_off::torque_off_packet(&ids);
    let port = &rig_file.hand.port;
    match serial2::SerialPort::open(port, rig_file.hand.baud).and_then(|p| p.write_all(&packet)) {
        Ok(_) => eprintln!(
            "torque off sent to servos {ids:?} on {} at {} baud",
            port.display(),
            rig_file.hand.baud
        ),
        Err(e) => failed.push(format!("hand bus {}: {e}", port.display())),
    }
    if let Some(arm) = softspin_rig::arm::ArmConfig::from_rig_file(&rig_file)? {
        match softspin_rig::arm::stop_arm_at(&arm.host, arm.port) {
            Ok(()) => eprintln!("xArm {}:{}: stop sent (state 4)", arm.host, arm.port),
            Err(e) => failed.push(e.to_string()),
        }
    }
    if failed.is_empty() {
        Ok(())
    } else {
        bail!("could not stop everything: {}", failed.join("; "))
    }
}
