//! Landscape probe (development aid).
use softspin_recorder::action::Action;
use softspin_recorder::sim::{objects, rng::SplitMix64, SimRig};
use softspin_recorder::rig::{Arm, Clock, Hand};
use softspin_recorder::schedule::{schedule, Timeline};
fn eval(obj: &objects::ObjectSpec, a: &Action, seed: u64) -> (f64, bool, Option<&'static str>) {
    let mut rig = SimRig::new(obj.clone(), seed, false);
    let steps = schedule(a, &Timeline::default());
    let mut next = 0;
    for tick in 0..=400u64 { let t = tick * 10_000_000; rig.sleep_until_ns(t).unwrap();
        while next < steps.len() && steps[next].time_ns <= t { let s = steps[next]; next += 1;
            if s.phase as i32 == 2 { rig.grasp(a.grasp_offset_mm).unwrap(); }
            if let Some(tg) = s.targets_deg { rig.command(&tg).unwrap(); } } }
    let o = rig.current_outcome().unwrap();
    (o.total_rotation_turns, o.success, rig.physics().unwrap().body.drop_reason)
}
fn main() {
    let obj = objects::by_name(&std::env::args().nth(1).unwrap_or("pen1".into())).unwrap();
    let n: usize = std::env::args().nth(2).map(|s| s.parse().unwrap()).unwrap_or(300);
    let g0: f64 = std::env::args().nth(3).map(|s| s.parse().unwrap()).unwrap_or(-40.0); let g1: f64 = std::env::args().nth(4).map(|s| s.parse().unwrap()).unwrap_or(40.0);
    let mut rng = SplitMix64::new(1);
    let mut reasons = std::collections::BTreeMap::new();
    let mut best = vec![];
    for _ in 0..n {
        let mut s = [0.0; 6];
        for v in s.iter_mut() { *v = -20.0 + 40.0 * rng.uniform(); }
        let a = Action { servo_deltas_deg: s, catch_delay_secs: 0.5 * rng.uniform(), grasp_offset_mm: g0 + (g1 - g0) * rng.uniform() };
        let (turns, ok, reason) = eval(&obj, &a, 0);
        let key = format!("{} {}", reason.unwrap_or("held"), if turns.abs() < 0.1 {"~0"} else if turns < 0.0 {"neg"} else if turns < 1.0 {"<1"} else {">=1"});
        let e = reasons.entry(key.clone()).or_insert(0); *e += 1;
        if *e == 1 { println!("{key}: {:?} d={:.2} g={:.1} turns={turns:.2}", a.servo_deltas_deg.map(|v| v.round()), a.catch_delay_secs, a.grasp_offset_mm); }
        if ok { best.push((a, turns)); }
    }
    println!("{reasons:?}");
    for (a, t) in best.iter().take(10) { let k: usize = (0..10).filter(|&sd| eval(&obj, a, sd).1).count(); println!("{:?} d={:.2} g={:.1} turns={t:.2} rep={k}/10", a.servo_deltas_deg.map(|v| v.round()), a.catch_delay_secs, a.grasp_offset_mm); }
}
