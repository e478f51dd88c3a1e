use softspin_recorder::action::Action;
use softspin_recorder::sim::{objects, SimRig};
use softspin_recorder::rig::{Arm, Clock, Hand};
use softspin_recorder::schedule::{schedule, Timeline};
fn main() {
    let args: Vec<f64> = std::env::args().skip(2).map(|s| s.parse().unwrap()).collect();
    let obj = objects::by_name(&std::env::args().nth(1).unwrap()).unwrap();
    let a = if args.len() == 8 { Action { servo_deltas_deg: [args[0],args[1],args[2],args[3],args[4],args[5]], catch_delay_secs: args[6], grasp_offset_mm: args[7] } } else { Action::INITIAL };
    let mut rig = SimRig::new(obj, 0, false);
    let steps = schedule(&a, &Timeline::default());
    let mut next = 0;
    for tick in 0..=400u64 {
        let t = tick * 10_000_000;
        rig.sleep_until_ns(t).unwrap();
        while next < steps.len() && steps[next].time_ns <= t { let s = steps[next]; next += 1;
            if s.phase as i32 == 2 { rig.grasp(a.grasp_offset_mm).unwrap(); }
            if let Some(tg) = s.targets_deg { rig.command(&tg).unwrap(); } }
        if tick % 5 == 0 { if let Some(p) = rig.physics() { let b = &p.body;
            let t1 = p.hand.tip_m(&p.hand_params, 0); let t2 = p.hand.tip_m(&p.hand_params, 1);
            println!("t={:.2} com=({:6.1},{:6.1})mm yaw={:7.1}deg w={:6.1} tilt={:5.1} sup={} m1=({:5.1},{:5.1},{:5.1}) m2=({:5.1},{:5.1},{:5.1})", t as f64*1e-9, b.com_m[0]*1e3, b.com_m[1]*1e3, b.yaw_rad.to_degrees(), b.yaw_rate_radps, b.tilt_rad.to_degrees(), b.supported, t1[0]*1e3,t1[1]*1e3,t1[2]*1e3,t2[0]*1e3,t2[1]*1e3,t2[2]*1e3); } }
    }
}
