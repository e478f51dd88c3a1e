//! `softspin-soak [TRIALS] [--seed S]`: a real-rig campaign of at least TRIALS trials (default
//! 150: 15 generations of 10) on emulated devices (the Dynamixel bus and the xArm controller
//! hosted here, a replay camera), with a fault injected at random in every run: a silent
//! servo, a CRC streak, a hardware error, an arm error, a lost arm connection, a camera that
//! stops, SIGTERM of the recorder, SIGKILL of the campaign, SIGKILL of the recorder. After each
//! the campaign is run again with the same command, until it completes. Beside it the same
//! campaign runs uninterrupted on a second emulated rig. Then it checks, and prints:
//!
//! - every candidate of every generation is exactly one finished trial;
//! - every fault left its `.partial` with the fault named: in the file's last metadata (a rig
//!   fault, SIGTERM, the campaign's death), or, for a file cut by the recorder's SIGKILL, in
//!   the trials folder's faults journal the loop writes;
//! - the arm's stop and the hand's torque-off followed every fault within 200 ms (from the
//!   emulators' logs; a stopped camera's fault is only seen 150 ms after its last frame, so it
//!   is not timed here);
//! - the campaign's plans and CMA-ES state equal the uninterrupted run's, byte for byte;
//! - never two recorders on one rig at once (the processes, sampled every 10 ms).
//!
//! The binaries `softspin` and `softspin-record` are taken from beside this one. Exit 1 when a
//! check fails.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use softspin_emulators::dynamixel::{Emulator, EmulatorConfig, Fault, WireRecord};
use softspin_emulators::xarm::{ArmCommand, XArmEmulator, XArmEmulatorConfig};
use softspin_rig::hand::control_table as ct;

/// The hand's baud rate on the emulated bus.
const BAUD: u32 = 1_000_000;
/// The bound every stop must meet.
const STOP_BOUND: Duration = Duration::from_millis(200);

/// A fault the soak injects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Kind {
    SilentServo,
    CrcStreak,
    HardwareError,
    ArmError,
    ArmLost,
    CameraStops,
    SigtermRecorder,
    SigkillCampaign,
    SigkillRecorder,
}

const KINDS: [Kind; 9] = [
    Kind::SilentServo,
    Kind::CrcStreak,
    Kind::HardwareError,
    Kind::ArmError,
    Kind::ArmLost,
    Kind::CameraStops,
    Kind::SigtermRecorder,
    Kind::SigkillCampaign,
    Kind::SigkillRecorder,
];

/// A counter-based generator (SplitMix64), so a seed gives the same soak.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }
}

/// An emulated rig: the bus on a link, the arm on loopback, and its rig files.
struct Rig {
    hand: Emulator,
    arm: XArmEmulator,
    file: PathBuf,
    file_camera_stops: PathBuf,
}

fn rig(dir: &Path, name: &str, source: &Path) -> Result<Rig, Box<dyn std::error::Error>> {
    let hand = Emulator::serve_on_link(
        EmulatorConfig::moe_hand(BAUD),
        &dir.join(format!("{name}-bus")),
    )?;
    let arm = XArmEmulator::start(XArmEmulatorConfig::default())?;
    let text = |camera_extra: &str| {
        format!(
            "name = \"{name}\"\n[hand]\nport = \"{}\"\nbaud = {BAUD}\n[hand.watchdog]\n\
             reply_margin_ms = 60\n[arm]\nhost = \"127.0.0.1\"\nport = {}\nreport_port = {}\n\
             speed_mm_s = 1000\nacc_mm_s2 = 20000\nabove_slot = [300.0, 0.0, 280.0, 180.0, 0.0, \
             0.0]\ngrasp = [310.0, 0.0, 260.0, 180.0, 0.0, 0.0]\npre_spin = [300.0, 40.0, 300.0, \
             180.0, 0.0, 0.0]\nhome = [300.0, 0.0, 300.0, 180.0, 0.0, 0.0]\nobject_axis_deg = \
             90.0\n[camera]\nkind = \"replay\"\nfile = \"{}\"\n{camera_extra}",
            dir.join(format!("{name}-bus")).display(),
            arm.port(),
            arm.report_port(),
            source.display()
        )
    };
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, text(""))?;
    let file_camera_stops = dir.join(format!("{name}-camera-stops.toml"));
    std::fs::write(&file_camera_stops, text("stop_after_frames = 40\n"))?;
    Ok(Rig {
        hand,
        arm,
        file,
        file_camera_stops,
    })
}

fn bin(name: &str) -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(|d| d.join(name)))
        .unwrap_or_else(|| PathBuf::from(name))
}

fn campaign(
    rig_file: &Path,
    out: &Path,
    generations: u64,
    popsize: u64,
    seed: u64,
) -> std::io::Result<Child> {
    Command::new(bin("softspin"))
        .args([
            "campaign",
            "--object",
            "pen1",
            "--operator",
            "auto",
            "--jobs",
            "1",
        ])
        .args([
            "--generations",
            &generations.to_string(),
            "--popsize",
            &popsize.to_string(),
        ])
        .args(["--seed", &seed.to_string()])
        .arg("--rig")
        .arg(rig_file)
        .arg("--out")
        .arg(out)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
}

/// The `softspin-record` processes whose command line names `rig_file`.
fn recorders_on(rig_file: &Path) -> Vec<u32> {
    let needle = rig_file.display().to_string();
    std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()))
        .filter(|pid| {
            let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
            let zombie = std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| {
                s.rsplit(')')
                    .next()
                    .unwrap_or("")
                    .trim_start()
                    .starts_with('Z')
            });
            !zombie
                && cmd.contains("softspin-record")
                && cmd.contains(" run ")
                && cmd.contains(&needle)
        })
        .collect()
}

fn signal(pid: u32, sig: &str) {
    let _ = Command::new("kill")
        .args(["-s", sig, &pid.to_string()])
        .status();
}

fn goal_writes(log: &[WireRecord]) -> usize {
    log.iter()
        .filter(|r| r.is_sync_write() && !r.register_writes(ct::GOAL_POSITION).is_empty())
        .count()
}

fn torque_off_after(log: &[WireRecord], t: Instant) -> Option<Instant> {
    log.iter()
        .filter(|r| r.at >= t)
        .find(|r| {
            r.is_sync_write()
                && r.register_writes(ct::TORQUE_ENABLE)
                    .iter()
                    .any(|(_, v)| *v == 0)
        })
        .map(|r| r.at)
}

/// The partial files under `campaign` (unfinished trials and kept attempts).
fn partials(campaign: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![campaign.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.to_string_lossy().ends_with(".partial") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// What a partial file's last metadata says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Unfinished {
    /// `complete = false` with the fault named.
    FaultNamed,
    /// `complete = false`, no fault: the metadata of the trial's start, the file cut after it.
    NoFault,
    /// No readable metadata: the file is cut before it.
    Cut,
}

/// How many faults the trials folder's journal names for each trial.
fn journaled_faults(trials: &Path) -> std::collections::BTreeMap<String, usize> {
    let mut out = std::collections::BTreeMap::new();
    let path = trials.join(softspin_recorder::child_recorder::FAULT_JOURNAL);
    let text = std::fs::read_to_string(path).unwrap_or_default();
    for line in text.lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        let named = v
            .get("fault")
            .and_then(|f| f.as_str())
            .is_some_and(|f| !f.is_empty());
        if let (Some(trial), true) = (v.get("trial").and_then(|t| t.as_str()), named) {
            *out.entry(trial.to_owned()).or_default() += 1;
        }
    }
    out
}

fn unfinished(path: &Path) -> Unfinished {
    let last = softspin_trial::TrialFile::open(path)
        .ok()
        .and_then(|mut f| {
            f.read_last::<softspin_schemas::softspin::TrialMetadata>(
                softspin_schemas::topics::METADATA,
            )
            .ok()
            .flatten()
        });
    match last {
        Some((_, m)) if !m.complete && !m.fault.is_empty() => Unfinished::FaultNamed,
        Some(_) => Unfinished::NoFault,
        None => Unfinished::Cut,
    }
}

/// Every `gen*/plan.json`, `state.json` of a campaign, with their bytes.
fn campaign_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name == "state.json" {
            out.push((name.clone(), std::fs::read(e.path()).unwrap_or_default()));
        }
        if name.starts_with("gen") {
            let plan = e.path().join("plan.json");
            if let Ok(b) = std::fs::read(&plan) {
                out.push((format!("{name}/plan.json"), b));
            }
        }
    }
    out.sort();
    out
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut seed = 1u64;
    let mut trials = 150u64;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--seed" => seed = it.next().ok_or("--seed needs a number")?.parse()?,
            "--help" | "-h" => {
                println!("softspin-soak [TRIALS] [--seed S]: see the source's header");
                return Ok(());
            }
            n => trials = n.parse()?,
        }
    }
    let popsize = 10u64;
    let generations = trials.div_ceil(popsize).max(1);
    let dir = tempfile_dir()?;
    println!(
        "soak: {generations} generations of {popsize} ({} trials), seed {seed}, in {}",
        generations * popsize,
        dir.display()
    );

    // The replay camera's source: one trial on the simulated rig.
    let plan = dir.join("source-plan.json");
    run_ok(
        Command::new(bin("softspin-record"))
            .args(["init-plan", "--object", "pen1", "--out"])
            .arg(&plan),
    )?;
    run_ok(
        Command::new(bin("softspin-record"))
            .args([
                "run", "--rig", "sim", "--object", "pen1", "--seed", "7", "--plan",
            ])
            .arg(&plan)
            .arg("--out")
            .arg(dir.join("source")),
    )?;
    let source = dir.join("source").join("t000.mcap");
    let soak = rig(&dir, "soak", &source)?;
    let reference = rig(&dir, "reference", &source)?;
    // The same folder name for both: a plan names its campaign by its folder.
    let soak_out = dir.join("soak").join("campaign");
    let ref_out = dir.join("reference").join("campaign");
    let started = Instant::now();
    let mut reference_run = campaign(&reference.file, &ref_out, generations, popsize, seed)?;

    let mut rng = Rng(seed ^ 0x50AC);
    let mut counts: std::collections::BTreeMap<Kind, u32> = Default::default();
    let mut stop_delays: Vec<(Kind, Duration, Duration)> = Vec::new();
    let mut failures: Vec<String> = Vec::new();
    let mut restarts = 0u32;
    let mut two_at_once = 0u32;
    let mut completed = false;
    let mut order: Vec<Kind> = Vec::new();
    for _run in 0..400u32 {
        // Every fault kind once before any repeats, in a seeded order.
        if order.is_empty() {
            order = KINDS.to_vec();
            for i in (1..order.len()).rev() {
                order.swap(i, rng.below(i as u64 + 1) as usize);
            }
        }
        let kind = order.pop().unwrap_or(Kind::SigtermRecorder);
        let rig_file = if kind == Kind::CameraStops {
            &soak.file_camera_stops
        } else {
            &soak.file
        };
        let goals_before = goal_writes(&soak.hand.wire_log());
        let mut child = campaign(rig_file, &soak_out, generations, popsize, seed)?;
        // The fault comes 3 to 40 s after the run's first goal (a few trials in).
        let delay = Duration::from_millis(3000 + rng.below(37_000));
        let mut first_goal: Option<Instant> = None;
        let mut injected: Option<Instant> = None;
        let status = loop {
            if recorders_on(&soak.file).len() + recorders_on(&soak.file_camera_stops).len() > 1 {
                two_at_once += 1;
            }
            if let Some(s) = child.try_wait()? {
                break Some(s);
            }
            if first_goal.is_none() && goal_writes(&soak.hand.wire_log()) > goals_before {
                first_goal = Some(Instant::now());
            }
            if injected.is_none()
                && kind != Kind::CameraStops
                && first_goal.is_some_and(|t| t.elapsed() >= delay)
            {
                // Mid-trial: wait for the next goal write (the spin's) before striking.
                let n = goal_writes(&soak.hand.wire_log());
                while goal_writes(&soak.hand.wire_log()) == n && child.try_wait()?.is_none() {
                    std::thread::sleep(Duration::from_millis(5));
                }
                let recorder = recorders_on(&soak.file).first().copied();
                let now = Instant::now();
                match kind {
                    Kind::SilentServo => {
                        soak.hand.inject(2, Fault::Silent);
                    }
                    Kind::CrcStreak => {
                        soak.hand.inject(4, Fault::CorruptCrc);
                    }
                    Kind::HardwareError => {
                        soak.hand.raise_hardware_error(1, 0x04);
                    }
                    Kind::ArmError => soak.arm.inject_error(22),
                    Kind::ArmLost => soak.arm.cut_connections(),
                    Kind::SigtermRecorder => recorder.into_iter().for_each(|p| signal(p, "TERM")),
                    Kind::SigkillRecorder => recorder.into_iter().for_each(|p| signal(p, "KILL")),
                    Kind::SigkillCampaign => signal(child.id(), "KILL"),
                    Kind::CameraStops => {}
                }
                injected = Some(now);
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        // A killed campaign's recorder stops on its own: wait for it to be gone.
        let until = Instant::now() + Duration::from_secs(5);
        while !recorders_on(&soak.file).is_empty() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(10));
        }
        for id in 0..6u8 {
            soak.hand.clear_fault(id);
            soak.hand.reboot(id);
        }
        if status.is_some_and(|s| s.success()) {
            completed = true;
            break;
        }
        restarts += 1;
        let fired = injected.is_some() || kind == Kind::CameraStops;
        if !fired {
            continue;
        }
        *counts.entry(kind).or_default() += 1;
        if let Some(t) = injected {
            let log = soak.hand.wire_log();
            let off = torque_off_after(&log, t).map(|a| a - t);
            let stop = soak
                .arm
                .log()
                .into_iter()
                .find(|r| r.at >= t && r.command == ArmCommand::SetState(4))
                .map(|r| r.at - t);
            match (off, stop) {
                (Some(off), Some(stop)) => {
                    if off > STOP_BOUND || stop > STOP_BOUND {
                        failures.push(format!(
                            "{kind:?}: torque off after {off:?}, arm stop after {stop:?}"
                        ));
                    }
                    stop_delays.push((kind, off, stop));
                }
                _ => failures.push(format!("{kind:?}: torque off {off:?}, arm stop {stop:?}")),
            }
        }
    }
    let _ = reference_run.wait();
    let elapsed = started.elapsed();

    // The checks.
    let mut finished_ok = true;
    for e in std::fs::read_dir(&soak_out)?.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if !name.starts_with("gen") || !e.path().join("trials").is_dir() {
            continue;
        }
        let plan = softspin_schemas::plan::Plan::load(&e.path().join("plan.json"))?;
        for id in plan.candidates.iter().map(|c| c.id.clone()) {
            let n = std::fs::read_dir(e.path().join("trials"))?
                .flatten()
                .filter(|f| f.file_name().to_string_lossy() == format!("{id}.mcap"))
                .count();
            if n != 1 {
                finished_ok = false;
                failures.push(format!("{name}: candidate {id} finished {n} times"));
            }
        }
    }
    let (mut named, mut journaled, mut unnamed) = (0, 0, 0);
    let mut cut_of: std::collections::BTreeMap<(PathBuf, String), usize> = Default::default();
    for p in partials(&soak_out) {
        match unfinished(&p) {
            Unfinished::FaultNamed => named += 1,
            // Without a fault in the file (a cut file, or the metadata of the trial's start):
            // a SIGKILL of the recorder, which the folder's journal must name.
            Unfinished::NoFault | Unfinished::Cut => {
                let dir = p.parent().map(Path::to_path_buf).unwrap_or_default();
                let file = p.file_name().map(|f| f.to_string_lossy().into_owned());
                let trial = file
                    .as_deref()
                    .and_then(|f| f.split(".mcap").next())
                    .unwrap_or_default()
                    .to_owned();
                *cut_of.entry((dir, trial)).or_default() += 1;
            }
        }
    }
    for ((dir, trial), n) in cut_of {
        let noted = journaled_faults(&dir).get(&trial).copied().unwrap_or(0);
        journaled += n.min(noted);
        if noted < n {
            unnamed += n - noted;
            failures.push(format!(
                "{}: {n} partial files of trial {trial} without a fault, {noted} in its journal",
                dir.display()
            ));
        }
    }
    let same = campaign_files(&soak_out) == campaign_files(&ref_out)
        && !campaign_files(&ref_out).is_empty();
    if !same {
        failures.push("the campaign's plans or state differ from the uninterrupted run's".into());
    }
    if two_at_once > 0 {
        failures.push(format!(
            "two recorders on the rig at once, seen {two_at_once} times"
        ));
    }
    if !completed {
        failures.push("the campaign did not complete".into());
    }
    let max = |f: fn(&(Kind, Duration, Duration)) -> Duration| {
        stop_delays.iter().map(f).max().unwrap_or_default()
    };
    println!(
        "soak: completed {completed} after {restarts} restarts in {:.0} s",
        elapsed.as_secs_f64()
    );
    for (k, n) in &counts {
        println!("soak: fault {k:?}: {n}");
    }
    println!(
        "soak: every candidate one finished trial: {finished_ok}; partial files {}: {named} naming \
         their fault in their metadata, {journaled} cut by a SIGKILL with the fault in the \
         folder's journal, {unnamed} without a fault named",
        named + journaled + unnamed
    );
    println!(
        "soak: torque off after a fault: max {:?}; arm stop: max {:?} (over {} timed faults; bound {STOP_BOUND:?})",
        max(|d| d.1),
        max(|d| d.2),
        stop_delays.len()
    );
    println!("soak: plans and state equal the uninterrupted run's: {same}");
    println!("soak: two recorders on the rig at once: {two_at_once} samples");
    for f in &failures {
        println!("soak: FAILED: {f}");
    }
    if std::env::var_os("SOFTSPIN_SOAK_KEEP").is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    if failures.is_empty() {
        Ok(())
    } else {
        std::process::exit(1)
    }
}

fn run_ok(cmd: &mut Command) -> Result<(), Box<dyn std::error::Error>> {
    let o = cmd.output()?;
    if !o.status.success() {
        return Err(format!("{cmd:?}: {}", String::from_utf8_lossy(&o.stderr)).into());
    }
    Ok(())
}

fn tempfile_dir() -> std::io::Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("softspin-soak-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}
