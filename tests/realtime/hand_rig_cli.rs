//! `softspin-record` on the real hand's code path against an emulated Protocol 2.0 bus: this
//! test process hosts the emulator (`Emulator::serve_on_link` on a temporary path) and runs
//! the real binary with a temporary `RIG.toml` pointing at it. Every assertion reads what the
//! emulator saw on the wire (its log of instructions and of its servos' replies, its control
//! table) or the files the binary wrote, not what the binary says about itself.
//!
//! The tests run one at a time (a trial is 4 s of real time, and the timing asserted is the
//! binary's, on a machine that may have two cores).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use softspin_emulators::dynamixel::{Emulator, EmulatorConfig, Fault, Instruction, WireRecord};
use softspin_recorder::record_plan::plan_timeline;
use softspin_recorder::schedule::schedule;
use softspin_rig::hand::control_table::{self as ct, HardwareErrors};
use softspin_schemas::action::Action;
use softspin_schemas::softspin::{ServoCommand, ServoState, TrialMetadata};
use softspin_schemas::topics;
use softspin_trial::TrialFile;

use crate::common::*;

const BAUD: u32 = 57_600;
const ALL: [u8; 6] = [0, 1, 2, 3, 4, 5];
/// The hand-crafted initial action: spin at 0.5 s, catch at 0.95 s.
const SPIN: ([f64; 6], f64, f64) = ([-12.0, 0.0, 12.0, 0.0, 0.0, 0.0], 0.25, 0.0);
/// Another action within the default limits (+-20 degrees).
pub(crate) const SPIN_B: ([f64; 6], f64, f64) = ([-16.0, 3.0, 10.0, -4.0, 6.0, -2.0], 0.4, 5.0);

/// Rig-file keys for the tests that do not measure how soon a silent servo is caught: the
/// emulator is a thread of this test process, and a loaded test machine can delay its replies
/// past the default 20 ms margin, which the watchdog would rightly call a silent servo. The
/// silent-servo test keeps the default, since its detection time includes the margin.
pub(crate) const TOLERANT: &str = "[hand.watchdog]\nreply_margin_ms = 60";

/// A plan's candidate: its id and its action `(s, d, g)`.
type Candidate<'a> = (&'a str, ([f64; 6], f64, f64));

/// One test at a time (see the module doc).
pub(crate) fn serial() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

/// An emulated hand on a link in a temporary folder, a rig file naming it, and a plan.
pub(crate) struct Bench {
    pub(crate) _dir: tempfile::TempDir,
    pub(crate) emulator: Emulator,
    pub(crate) rig: PathBuf,
    pub(crate) plan: PathBuf,
    pub(crate) out: PathBuf,
}

impl Bench {
    /// `extra` goes into the rig file's `[hand]` table (or after it, e.g. `[arm]`).
    pub(crate) fn new(extra: &str, candidates: &[Candidate<'_>]) -> Bench {
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("hand-bus");
        let emulator = Emulator::serve_on_link(EmulatorConfig::moe_hand(BAUD), &link).unwrap();
        let rig = dir.path().join("RIG.toml");
        std::fs::write(
            &rig,
            format!(
                "name = \"test-lab\"\n[hand]\nport = \"{}\"\nbaud = {BAUD}\n{extra}\n",
                link.display()
            ),
        )
        .unwrap();
        let plan = dir.path().join("plan.json");
        let cands: Vec<(&str, [f64; 6], f64, f64)> = candidates
            .iter()
            .map(|(id, (s, d, g))| (*id, *s, *d, *g))
            .collect();
        write_plan(&plan, "pen1", &cands);
        let out = dir.path().join("trials");
        Bench {
            _dir: dir,
            emulator,
            rig,
            plan,
            out,
        }
    }

    fn run_args(&self) -> Vec<std::ffi::OsString> {
        vec![
            "run".into(),
            "--rig".into(),
            self.rig.clone().into(),
            "--object".into(),
            "pen1".into(),
            "--plan".into(),
            self.plan.clone().into(),
            "--out".into(),
            self.out.clone().into(),
        ]
    }

    /// `softspin-record run --operator auto` to completion.
    pub(crate) fn run(&self) -> Output {
        TestCommand::new("softspin-record")
            .args(self.run_args())
            .args(["--operator", "auto"])
            .output()
    }

    /// `softspin-record run --operator auto` to completion with `LD_PRELOAD` set to `preload`
    /// (the RealSense tests: the library they load needs libpython loaded first).
    pub(crate) fn run_preloading(&self, preload: &Path) -> Output {
        TestCommand::new("softspin-record")
            .args(self.run_args())
            .args(["--operator", "auto"])
            .env("LD_PRELOAD", preload)
            .output()
    }

    /// `softspin-record run --operator auto` started in the background.
    pub(crate) fn spawn(&self) -> Child {
        self.spawn_with(&["--operator", "auto"])
    }

    /// `softspin-record run` with `extra` arguments, started in the background with its
    /// standard input and error piped.
    pub(crate) fn spawn_with(&self, extra: &[&str]) -> Child {
        Command::new(bin("softspin-record"))
            .args(self.run_args())
            .args(extra)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    }

    pub(crate) fn trial(&self, id: &str) -> PathBuf {
        self.out.join(format!("{id}.mcap"))
    }

    pub(crate) fn partial(&self, id: &str) -> PathBuf {
        self.out.join(format!("{id}.mcap.partial"))
    }
}

/// The Sync Writes of goal position in the log (the trials' goals; start-up sets each goal
/// with a plain Write), with their indices.
pub(crate) fn goal_writes(log: &[WireRecord]) -> Vec<(usize, &WireRecord)> {
    log.iter()
        .enumerate()
        .filter(|(_, r)| r.is_sync_write() && !r.register_writes(ct::GOAL_POSITION).is_empty())
        .collect()
}

/// The first Sync Write of torque enable = 0 at or after `from`.
pub(crate) fn torque_off_write(log: &[WireRecord], from: usize) -> Option<&WireRecord> {
    log.iter().skip(from).find(|r| {
        r.is_sync_write()
            && r.register_writes(ct::TORQUE_ENABLE)
                .iter()
                .any(|(_, v)| *v == 0)
    })
}

/// [`torque_off_write`] in the emulator's log, waited for up to a second: a process that has
/// just ended may still have its last writes in the pseudo-terminal, unread by the emulator
/// (regression: the torque-off a SIGTERM sent was sometimes looked for before it was read).
pub(crate) fn torque_off_write_once_read(emulator: &Emulator, from: usize) -> Option<WireRecord> {
    let mut off = None;
    eventually(Duration::from_secs(1), || {
        off = torque_off_write(&emulator.wire_log(), from).cloned();
        off.is_some()
    });
    off
}

fn torque_off_on(emulator: &Emulator, ids: &[u8]) -> bool {
    ids.iter()
        .all(|&id| emulator.register(id, ct::TORQUE_ENABLE) == Some(0))
}

/// Clears the emulator's wire log once no packet has arrived for 100 ms (2 s at most): a
/// process that has just ended may still have its last writes in the pseudo-terminal, and
/// those must not be counted against the next command (regression: CI saw a late torque-off
/// from the previous run in a log that had to stay empty).
pub(crate) fn clear_wire_log_when_quiet(emulator: &Emulator) {
    let until = Instant::now() + Duration::from_secs(2);
    let mut seen = emulator.wire_log().len();
    let mut quiet_since = Instant::now();
    while Instant::now() < until && quiet_since.elapsed() < Duration::from_millis(100) {
        std::thread::sleep(Duration::from_millis(5));
        let now = emulator.wire_log().len();
        if now != seen {
            seen = now;
            quiet_since = Instant::now();
        }
    }
    emulator.clear_wire_log();
}

pub(crate) fn eventually(timeout: Duration, mut f: impl FnMut() -> bool) -> bool {
    let until = Instant::now() + timeout;
    while Instant::now() < until {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    f()
}

/// The goal tick of `deg` on a default servo (neutral 2048, direction +1).
fn tick_of(deg: f64) -> i64 {
    2048 + (deg / ct::DEG_PER_TICK).round() as i64
}

fn deg_of(tick: i64) -> f64 {
    (tick - 2048) as f64 * ct::DEG_PER_TICK
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

pub(crate) fn metadata(path: &Path) -> TrialMetadata {
    TrialFile::open(path)
        .unwrap()
        .read_last::<TrialMetadata>(topics::METADATA)
        .unwrap()
        .unwrap()
        .1
}

/// Waits until the run has sent its `n`-th trial goal (1-based), then for the next state read
/// after it and 1 ms more: the worst moment to inject a fault, since that read is already
/// answered and the next one starts a state period later. Fails with the run's standard
/// error if it ended before. Reads only the new part of the wire log each time, so that the
/// waiting does not compete with the emulator for its lock or the CPU.
fn wait_for_goal_then_a_read(emulator: &Emulator, n: usize, child: &mut Child) {
    let until = Instant::now() + Duration::from_secs(15);
    let (mut seen, mut goals) = (0, 0);
    loop {
        for record in emulator.wire_log_since(seen) {
            seen += 1;
            if goals >= n && record.is_sync_read() {
                std::thread::sleep(Duration::from_millis(1));
                return;
            }
            if record.is_sync_write() && !record.register_writes(ct::GOAL_POSITION).is_empty() {
                goals += 1;
            }
        }
        if let Ok(Some(status)) = child.try_wait() {
            let mut err = String::new();
            if let Some(mut pipe) = child.stderr.take() {
                let _ = std::io::Read::read_to_string(&mut pipe, &mut err);
            }
            panic!("the run ended ({status}) before goal {n} and a read after it:\n{err}");
        }
        assert!(
            Instant::now() < until,
            "{goals} goals on the wire, waiting for goal {n} and a read after it"
        );
        std::thread::sleep(Duration::from_micros(300));
    }
}

// ---- the goals and states on the wire are the schedule and the MCAP ----------

#[test]
fn hand_rig_run_sends_the_schedule_on_time_and_logs_what_the_bus_saw() {
    let _serial = serial();
    let bench = Bench::new(TOLERANT, &[("a", SPIN), ("b", SPIN_B)]);
    let o = bench.run();
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("hand-only bring-up rig \"test-lab\""), "{err}");
    assert!(err.contains("torque off on every servo"), "{err}");
    assert!(
        eventually(Duration::from_millis(300), || torque_off_on(
            &bench.emulator,
            &ALL
        )),
        "torque left on"
    );
    let log = bench.emulator.wire_log();
    let goals = goal_writes(&log);
    assert_eq!(goals.len(), 6, "three goals per trial (grasp, spin, catch)");

    for (j, (id, (s, d, g))) in [("a", SPIN), ("b", SPIN_B)].into_iter().enumerate() {
        let action = Action {
            servo_deltas_deg: s,
            catch_delay_secs: d,
            grasp_offset_mm: g,
        };
        let steps: Vec<_> = schedule(&action, &plan_timeline())
            .into_iter()
            .filter_map(|s| s.targets_deg.map(|t| (s.time_ns, t)))
            .collect();
        let wire = &goals[3 * j..3 * j + 3];
        let (first_index, first) = wire[0];
        let mut worst_ms: f64 = 0.0;
        for ((_, record), (time_ns, targets)) in wire.iter().zip(&steps) {
            let want = Duration::from_nanos(*time_ns).as_secs_f64() * 1e3;
            for at in [
                record.at.duration_since(first.at),
                record.on_wire.duration_since(first.on_wire),
            ] {
                let late_ms = ms(at) - want;
                worst_ms = worst_ms.max(late_ms.abs());
                assert!(
                    late_ms.abs() <= 5.0,
                    "trial {id}: goal due at {want} ms sent at {at:?}"
                );
            }
            let ticks = record.register_writes(ct::GOAL_POSITION);
            assert_eq!(ticks.iter().map(|t| t.0).collect::<Vec<_>>(), ALL);
            for (i, (_, tick)) in ticks.iter().enumerate() {
                assert!(
                    (tick - tick_of(targets[i])).abs() <= 1,
                    "trial {id}, servo {i}: tick {tick} for {} deg",
                    targets[i]
                );
            }
        }
        eprintln!("trial {id}: goals on the wire within {worst_ms:.2} ms of the schedule");

        // The MCAP against the wire: commands = the Sync Writes, in order.
        let path = bench.trial(id);
        let mut file = TrialFile::open(&path).unwrap();
        let commands = file
            .read_all::<ServoCommand>(topics::SERVO_COMMAND)
            .unwrap();
        assert_eq!(commands.len(), 3);
        for ((t, cmd), (_, record)) in commands.iter().zip(wire) {
            let commanded: Vec<(u8, i64)> = cmd
                .targets
                .iter()
                .map(|tg| (tg.servo_id as u8, tick_of(tg.target_deg)))
                .collect();
            assert_eq!(
                commanded,
                record.register_writes(ct::GOAL_POSITION),
                "at {t} ns"
            );
        }
        // States = the positions the emulated servos reported, one message per Sync Read of
        // this trial, in order, stamped when the read went out. A servo whose reply the
        // driver could not use is read again alone at once (the watchdog's confirming read):
        // its logged sample is then what it answered to that read.
        let end = goals.get(3 * j + 3).map_or(log.len(), |g| g.0);
        let mut readings: Vec<(&WireRecord, BTreeMap<u8, i64>)> = Vec::new();
        let mut confirms = 0;
        for record in &log[first_index..end] {
            if record.is_sync_read() {
                let reported = record.reported(ct::PRESENT_POSITION).into_iter().collect();
                readings.push((record, reported));
            } else if let (Instruction::Read { .. }, Some((_, reported))) =
                (&record.instruction, readings.last_mut())
            {
                confirms += 1;
                reported.extend(record.reported(ct::PRESENT_POSITION));
            }
        }
        let states = file.read_all::<ServoState>(topics::SERVO_STATE).unwrap();
        assert_eq!(
            states.len(),
            readings.len(),
            "one /hand/servo_state per bus read"
        );
        assert!(
            states.len() >= 80,
            "{} state reads in a 4 s trial",
            states.len()
        );
        let mut moved = false;
        let mut worst_stamp_ms: f64 = 0.0;
        for (k, ((t, state), (read, reported))) in states.iter().zip(&readings).enumerate() {
            assert_eq!(state.servos.len(), 6, "every servo answered read {k}");
            for reading in &state.servos {
                let rid = reading.servo_id as u8;
                let tick = reported[&rid];
                assert!(
                    (reading.position_deg - deg_of(tick)).abs() <= ct::DEG_PER_TICK,
                    "trial {id}, state {k} of {}: servo {rid} logged {} deg, reported tick {tick}",
                    states.len(),
                    reading.position_deg,
                );
            }
            moved |= (state.servos[0].position_deg - s[0]).abs() < 0.5;
            // Stamped when the read was sent: before the emulator's thread got it (a loaded
            // machine may wake that thread late), and after the read before it.
            let read_ms = ms(read.at.duration_since(first.at));
            let stamp_ms = *t as f64 / 1e6;
            worst_stamp_ms = worst_stamp_ms.max(read_ms - stamp_ms);
            let previous_ms = k.checked_sub(1).map_or(f64::NEG_INFINITY, |p| {
                ms(readings[p].0.at.duration_since(first.at))
            });
            assert!(
                stamp_ms <= read_ms + 0.5 && stamp_ms > previous_ms,
                "state {k} stamped {stamp_ms} ms, its read reached the emulator at {read_ms} ms, \
                 the read before at {previous_ms} ms"
            );
        }
        assert!(
            moved,
            "trial {id}: the states never show servo 0 at its spin goal"
        );
        eprintln!(
            "trial {id}: {} state messages = {} bus reads ({confirms} confirming reads), the \
             emulator saw each read {worst_stamp_ms:.2} ms after its stamp at most",
            states.len(),
            readings.len()
        );
        let meta = metadata(&path);
        assert!(meta.complete && meta.fault.is_empty(), "{meta:?}");
        assert_eq!(meta.rig, "test-lab");
        assert_eq!(meta.frame_count, 0);
    }
}

// ---- safety ------------------------------------------------------------------------------

#[test]
fn hand_rig_a_plan_beyond_a_servo_limit_is_refused_with_nothing_on_the_wire() {
    let _serial = serial();
    // Servo 2 may go to +10 degrees; the second candidate's spin asks +12.
    let bench = Bench::new(
        "max_deg = [20.0, 20.0, 10.0, 20.0, 20.0, 20.0]",
        &[
            ("ok", ([-5.0, 0.0, 5.0, 0.0, 0.0, 0.0], 0.25, 0.0)),
            ("far", SPIN),
        ],
    );
    bench.emulator.clear_wire_log();
    let o = bench.run();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("plan refused before anything moved"), "{e}");
    assert!(e.contains("candidate far, spin goal"), "{e}");
    assert!(
        e.contains("servo 2 (action index 2): target 12 deg is outside its limits [-20, 10] deg"),
        "{e}"
    );
    std::thread::sleep(Duration::from_millis(50));
    assert!(
        bench.emulator.wire_log().is_empty(),
        "{:?}",
        bench.emulator.wire_log()
    );
    assert!(
        !bench.out.exists(),
        "the refused run wrote into its output folder"
    );
}

#[test]
fn hand_rig_a_rig_file_with_an_arm_or_a_camera_alone_is_refused_before_anything_moves() {
    let _serial = serial();
    for (extra, missing) in [
        ("[arm]\nhost = \"xarm.local\"", "[camera]"),
        ("[camera]\nkind = \"replay\"\nfile = \"t.mcap\"", "[arm]"),
    ] {
        let bench = Bench::new(extra, &[("a", SPIN)]);
        bench.emulator.clear_wire_log();
        let o = bench.run();
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        let e = stderr(&o);
        let table = extra.lines().next().unwrap();
        assert!(
            e.contains(&format!("it has {table} but no {missing} table")),
            "{e}"
        );
        assert!(e.contains("nothing was moved"), "{e}");
        assert!(bench.emulator.wire_log().is_empty());
    }
}

/// A signal mid-trial (once the spin goal is on the wire): torque off on every servo, read
/// back from the emulator; the process ends by the signal, the trial stays `.partial` with the
/// signal named as its fault.
fn signal_mid_trial(signal: &str, number: i32, name: &str) {
    use std::os::unix::process::ExitStatusExt;
    let _serial = serial();
    let bench = Bench::new(TOLERANT, &[("a", SPIN)]);
    let mut child = bench.spawn();
    wait_for_goal_then_a_read(&bench.emulator, 2, &mut child);
    assert!(bench.emulator.servos().iter().all(|s| s.torque_on));
    let sent_at = Instant::now();
    let killed = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let o = child.wait_with_output().unwrap();
    assert_eq!(
        o.status.signal(),
        Some(number),
        "{:?}: {}",
        o.status,
        stderr(&o)
    );
    assert!(
        eventually(Duration::from_millis(300), || torque_off_on(
            &bench.emulator,
            &ALL
        )),
        "torque still on: {:?}",
        bench.emulator.servos()
    );
    let log = bench.emulator.wire_log();
    let off = torque_off_write(&log, 0).expect("a torque-off Sync Write");
    eprintln!(
        "{signal}: torque off on the wire {:.1} ms after the signal was sent",
        ms(off.at.duration_since(sent_at))
    );
    assert!(bench.partial("a").exists() && !bench.trial("a").exists());
    let meta = metadata(&bench.partial("a"));
    let want = format!("stopped by {name} (signal {number})");
    assert!(!meta.complete && meta.fault.contains(&want), "{meta:?}");
    assert!(stderr(&o).contains(&want), "{}", stderr(&o));
}

#[test]
fn hand_rig_sigterm_mid_trial_leaves_torque_off() {
    signal_mid_trial("-TERM", 15, "SIGTERM");
}

#[test]
fn hand_rig_sigint_mid_trial_leaves_torque_off() {
    signal_mid_trial("-INT", 2, "SIGINT");
}

/// What a fault test runs and expects.
struct FaultCase<'a> {
    /// Extra rig-file keys.
    rig_extra: &'a str,
    /// The plan.
    candidates: &'a [Candidate<'a>],
    /// The goal (1-based over the run) after which the fault is injected.
    goal: usize,
    /// The servos that still hear the torque-off write.
    listening: &'a [u8],
    /// The candidate the fault stops.
    faulted: &'a str,
    /// What stderr and the metadata's fault must say (the first is the fault's own text).
    wants: &'a [&'a str],
}

/// Runs the plan, injects a fault once goal `goal` (1-based over the run) is on the wire, and
/// checks the trial stopped as a trial outcome: within 100 ms of the injection the torque-off
/// write is on the wire, torque is off on every servo that still listens, exit 1 naming the
/// servo and the fault, the partial file kept with `complete = false` and the fault. Then
/// clears the fault and reruns: the plan finishes, the faulted attempt moved aside.
fn fault_mid_trial(
    case: FaultCase<'_>,
    inject: impl FnOnce(&Emulator),
    clear: impl FnOnce(&Emulator),
) {
    let FaultCase {
        rig_extra,
        candidates,
        goal,
        listening,
        faulted,
        wants,
    } = case;
    let _serial = serial();
    let bench = Bench::new(rig_extra, candidates);
    let mut child = bench.spawn();
    wait_for_goal_then_a_read(&bench.emulator, goal, &mut child);
    let from = bench.emulator.wire_log().len();
    let injected_at = Instant::now();
    inject(&bench.emulator);
    let o = child.wait_with_output().unwrap();
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    let off = torque_off_write_once_read(&bench.emulator, from)
        .expect("a torque-off Sync Write after the fault");
    let elapsed = off.at.duration_since(injected_at);
    eprintln!(
        "{}: torque off on the wire {:.1} ms after the injection",
        wants[0],
        ms(elapsed)
    );
    assert!(elapsed < Duration::from_millis(100), "{elapsed:?}");
    assert_eq!(
        off.register_writes(ct::TORQUE_ENABLE),
        ALL.map(|id| (id, 0)).to_vec(),
        "the torque-off write addresses every servo"
    );
    assert!(
        torque_off_on(&bench.emulator, listening),
        "torque still on: {:?}",
        bench.emulator.servos()
    );
    for want in wants {
        assert!(e.contains(want), "stderr lacks {want:?}:\n{e}");
    }
    assert!(e.contains("torque turned off on every servo"), "{e}");
    let partial = bench.partial(faulted);
    assert!(e.contains(&partial.display().to_string()), "{e}");
    assert!(!bench.trial(faulted).exists());
    let meta = metadata(&partial);
    assert!(!meta.complete, "{meta:?}");
    for want in wants {
        assert!(
            meta.fault.contains(want),
            "fault {:?} lacks {want:?}",
            meta.fault
        );
    }
    let states = TrialFile::open(&partial)
        .unwrap()
        .read_all::<ServoState>(topics::SERVO_STATE)
        .unwrap();
    assert!(
        !states.is_empty(),
        "the partial trial keeps what was recorded"
    );

    // Fault cleared: the rerun skips finished trials and records the faulted one again.
    clear(&bench.emulator);
    let o = bench.run();
    let e = stderr(&o);
    assert!(o.status.success(), "{e}");
    for (id, _) in candidates {
        assert!(metadata(&bench.trial(id)).complete);
    }
    let finished_before = candidates
        .iter()
        .take_while(|(id, _)| *id != faulted)
        .count();
    assert_eq!(
        e.matches("skipped (already recorded)").count(),
        finished_before,
        "{e}"
    );
    let aside = bench.out.join(format!("{faulted}.mcap.attempt-1.partial"));
    assert!(!partial.exists(), "the rerun left a partial file");
    let kept = metadata(&aside);
    assert!(!kept.complete && !kept.fault.is_empty(), "{kept:?}");
    assert!(eventually(Duration::from_millis(300), || torque_off_on(
        &bench.emulator,
        &ALL
    )));
}

#[test]
fn hand_rig_a_silent_servo_stops_the_trial_and_the_rerun_resumes() {
    // Two trials: the fault comes in the second (its spin is the run's fifth goal), so the
    // rerun skips the first.
    fault_mid_trial(
        FaultCase {
            rig_extra: "",
            candidates: &[("a", SPIN), ("b", SPIN_B)],
            goal: 5,
            listening: &[0, 1, 2, 4, 5],
            faulted: "b",
            wants: &["servo 3: no reply to a state read (silent)"],
        },
        |e| {
            e.inject(3, Fault::Silent);
        },
        |e| {
            e.clear_fault(3);
        },
    );
}

#[test]
fn hand_rig_a_crc_error_streak_stops_the_trial_and_the_rerun_resumes() {
    fault_mid_trial(
        FaultCase {
            rig_extra: TOLERANT,
            candidates: &[("a", SPIN)],
            goal: 2,
            listening: &ALL,
            faulted: "a",
            wants: &["servo 1: 2 replies in a row with a bad CRC"],
        },
        |e| {
            e.inject(1, Fault::CorruptCrc);
        },
        |e| {
            e.clear_fault(1);
        },
    );
}

#[test]
fn hand_rig_a_hardware_error_alert_stops_the_trial_and_the_rerun_resumes() {
    fault_mid_trial(
        FaultCase {
            rig_extra: TOLERANT,
            candidates: &[("a", SPIN)],
            goal: 2,
            listening: &ALL,
            faulted: "a",
            wants: &["servo 5: hardware error alert: overload"],
        },
        |e| {
            e.raise_hardware_error(5, HardwareErrors::OVERLOAD);
        },
        |e| {
            // The lab fixes the cause and reboots the servo.
            e.reboot(5);
        },
    );
}

// ---- doctor ------------------------------------------------------------------------------

fn doctor(bench: &Bench) -> Output {
    TestCommand::new("softspin-record")
        .arg("doctor")
        .arg("--rig")
        .arg(&bench.rig)
        .output()
}

#[test]
fn hand_rig_doctor_reports_a_healthy_hand_one_line_per_servo() {
    let _serial = serial();
    let bench = Bench::new("", &[]);
    bench.emulator.clear_wire_log();
    let o = doctor(&bench);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let servo_lines: Vec<&str> = out.lines().filter(|l| l.starts_with("servo ")).collect();
    assert_eq!(servo_lines.len(), 6, "{out}");
    for (id, line) in servo_lines.iter().enumerate() {
        assert!(
            line.starts_with(&format!("servo {id}: ping ok, XL330-M288 (1200), firmware 46, mode position (3), torque off, position +0.0 deg")),
            "{line}"
        );
    }
    // Nothing moved: only pings and reads went on the wire.
    assert!(
        bench
            .emulator
            .wire_log()
            .iter()
            .all(|r| r.writes().is_empty())
    );
}

fn doctor_fails(inject: impl FnOnce(&Emulator), wants: &[&str]) {
    let _serial = serial();
    let bench = Bench::new("", &[]);
    inject(&bench.emulator);
    let o = doctor(&bench);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    for want in wants {
        assert!(e.contains(want), "stderr lacks {want:?}:\n{e}");
    }
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        out.lines().filter(|l| l.starts_with("servo ")).count(),
        6,
        "{out}"
    );
}

#[test]
fn hand_rig_doctor_fails_on_a_silent_servo() {
    doctor_fails(
        |e| {
            e.inject(4, Fault::Silent);
        },
        &["problem: servo 4: ping: no reply", "1 problem(s)"],
    );
}

#[test]
fn hand_rig_doctor_fails_on_an_error_byte() {
    doctor_fails(
        |e| {
            e.inject(2, Fault::ErrorByte(1));
        },
        &["problem: servo 2: ping: status error 1 (result fail)"],
    );
}

#[test]
fn hand_rig_doctor_fails_on_a_hardware_error() {
    doctor_fails(
        |e| {
            e.raise_hardware_error(0, HardwareErrors::OVERHEATING);
        },
        &["problem: servo 0: hardware error: overheating"],
    );
}

#[test]
fn hand_rig_doctor_fails_on_corrupted_crcs() {
    doctor_fails(
        |e| {
            e.inject(1, Fault::CorruptCrc);
        },
        &["problem: servo 1: ping: reply with a bad CRC"],
    );
}

// ---- bring-up: hand and emulate-hand -------------------------------------------------------

#[test]
fn hand_rig_hand_moves_by_the_deltas_and_back_then_torque_off() {
    let _serial = serial();
    let bench = Bench::new(TOLERANT, &[]);
    bench.emulator.clear_wire_log();
    let o = TestCommand::new("softspin-record")
        .arg("hand")
        .arg("--rig")
        .arg(&bench.rig)
        .args([
            "--deltas-deg",
            "-6,0,6,0,3,0",
            "--hold-s",
            "0.3",
            "--settle-s",
            "0.3",
        ])
        .assert_ok();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("servo 0: target -6.0 deg, reached -6.0 deg, back at +0.0 deg"),
        "{out}"
    );
    let log = bench.emulator.wire_log();
    let goals: Vec<Vec<(u8, i64)>> = goal_writes(&log)
        .iter()
        .map(|(_, r)| r.register_writes(ct::GOAL_POSITION))
        .collect();
    let want = |d: [f64; 6]| -> Vec<(u8, i64)> {
        ALL.iter().map(|&i| (i, tick_of(d[i as usize]))).collect()
    };
    assert_eq!(
        goals,
        vec![want([-6.0, 0.0, 6.0, 0.0, 3.0, 0.0]), want([0.0; 6])]
    );
    // The last write may still be in the pseudo-terminal when the process has ended.
    assert!(eventually(Duration::from_millis(300), || torque_off_on(
        &bench.emulator,
        &ALL
    )));

    // Beyond a limit: refused before the bus is opened.
    clear_wire_log_when_quiet(&bench.emulator);
    let o = TestCommand::new("softspin-record")
        .arg("hand")
        .arg("--rig")
        .arg(&bench.rig)
        .args(["--deltas-deg", "0,0,25,0,0,0"])
        .assert_fails();
    assert!(
        stderr(&o).contains("servo 2 (action index 2): target 25 deg"),
        "{}",
        stderr(&o)
    );
    assert!(bench.emulator.wire_log().is_empty());
}

#[test]
fn hand_rig_emulate_hand_serves_a_bus_the_doctor_finds_healthy_until_ctrl_c() {
    use std::os::unix::process::ExitStatusExt;
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("bus");
    let mut child = Command::new(bin("softspin-record"))
        .arg("emulate-hand")
        .arg("--link")
        .arg(&link)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    assert!(
        eventually(Duration::from_secs(5), || link.exists()),
        "no link"
    );
    let rig = dir.path().join("RIG.toml");
    std::fs::write(
        &rig,
        format!("name = \"x\"\n[hand]\nport = \"{}\"\n", link.display()),
    )
    .unwrap();
    let o = TestCommand::new("softspin-record")
        .arg("doctor")
        .arg("--rig")
        .arg(&rig)
        .assert_ok();
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        out.lines()
            .filter(|l| l.contains(": ping ok, XL330-M288"))
            .count(),
        6,
        "{out}"
    );
    let killed = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let status = child.wait().unwrap();
    assert!(
        status.success(),
        "{status:?} (signal {:?})",
        status.signal()
    );
    assert!(
        std::fs::symlink_metadata(&link).is_err(),
        "the link was left behind"
    );
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(err.contains("Ctrl-C to stop"), "{err}");
}
