//! A trial's hand part executed in real time: the goals reach the wire at the schedule's
//! times, while state reads go on between them.

use std::time::{Duration, Instant};

use softspin_recorder::rig::Hand;
use softspin_recorder::schedule::{Timeline, schedule};
use softspin_rig::DynamixelHand;
use softspin_rig::hand::control_table as ct;
use softspin_schemas::action::Action;

use crate::common::{expected_tick, hand_bus, timing};

fn sleep_until(at: Instant) {
    if let Some(d) = at.checked_duration_since(Instant::now()) {
        std::thread::sleep(d);
    }
}

#[test]
fn the_schedule_reaches_the_wire_at_its_times_within_a_tick_and_5_ms() {
    let _serial = timing();
    let (emulator, config) = hand_bus();
    let mut hand = DynamixelHand::open(&config).unwrap();
    let timeline = Timeline {
        duration_secs: 1.4,
        ..Timeline::default()
    };
    let action = Action::INITIAL;
    let steps = schedule(&action, &timeline);
    hand.check_steps(&steps).unwrap();
    let goals: Vec<(Duration, [f64; 6])> = steps
        .iter()
        .filter_map(|s| s.targets_deg.map(|t| (Duration::from_nanos(s.time_ns), t)))
        .collect();
    // grasp (pre-spin angles) at 0, spin at 0.5 s, catch at 0.5 + 0.2 + 0.25 s.
    assert_eq!(goals.len(), 3);
    emulator.clear_wire_log();

    let start = Instant::now();
    hand.reserve_schedule(start, &steps);
    let mut reads = Vec::new();
    let end = start + Duration::from_secs_f64(timeline.duration_secs);
    let mut next = 0;
    while Instant::now() < end {
        if next < goals.len() {
            let at = start + goals[next].0;
            if Instant::now() + Duration::from_millis(2) >= at {
                sleep_until(at);
                hand.command(&goals[next].1).unwrap();
                next += 1;
                continue;
            }
        }
        if let Some(r) = hand.poll_state().unwrap() {
            reads.push(r);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let log = emulator.wire_log();
    let sent: Vec<_> = log
        .iter()
        .filter(|r| !r.register_writes(ct::GOAL_POSITION).is_empty())
        .collect();
    assert_eq!(sent.len(), 3, "{sent:#?}");
    for (record, (t, targets)) in sent.iter().zip(&goals) {
        // When the driver wrote it, and when its last byte left the emulated wire (after any
        // traffic before it): both within 5 ms of the schedule.
        for (name, at) in [
            ("written", record.at.duration_since(sent[0].at)),
            (
                "on the wire",
                record.on_wire.duration_since(sent[0].on_wire),
            ),
        ] {
            let late_ms = (at.as_secs_f64() - t.as_secs_f64()) * 1e3;
            assert!(late_ms.abs() <= 5.0, "goal for {t:?} {name} at {at:?}");
        }
        let wire = record.register_writes(ct::GOAL_POSITION);
        assert_eq!(wire.len(), 6);
        for (i, (id, tick)) in wire.iter().enumerate() {
            let s = &config.servos[i];
            assert_eq!(*id, s.id);
            let want = expected_tick(s.neutral_tick, s.direction, targets[i]);
            assert!(
                (*tick as f64 - want).abs() <= 1.0,
                "servo {id}: {tick} vs {want}"
            );
        }
    }
    // State reads went on between the goals, at about the servo-state rate (30 per second;
    // fewer near the goals, whose slots are kept free).
    let sync_reads = log.iter().filter(|r| r.is_sync_read()).count();
    assert_eq!(sync_reads, reads.len());
    assert!(reads.len() >= 25, "{} state reads in 1.4 s", reads.len());
    // The last reading shows the hand where the catch sent it (emulated servos move at
    // 3000 ticks/s, so 0.45 s later they are there).
    let last = reads.last().unwrap();
    let catch = goals[2].1;
    for (i, (sample, want)) in last.samples.iter().zip(catch).enumerate() {
        assert!(last.fresh[i]);
        assert!(
            (sample.position_deg - want).abs() <= 360.0 / 4096.0,
            "servo {i}: {} vs {want}",
            sample.position_deg
        );
    }
}
