//! Sensitivity probe (development aid).
use softspin_recorder::action::Action;
use softspin_recorder::sim::{evaluate, objects};
fn main() {
    let obj = objects::by_name(&std::env::args().nth(1).unwrap()).unwrap();
    let v: Vec<f64> = std::env::args().skip(2).map(|s| s.parse().unwrap()).collect();
    let base = Action { servo_deltas_deg: [v[0], v[1], v[2], v[3], v[4], v[5]], catch_delay_secs: v[6], grasp_offset_mm: v[7] };
    let rate = |a: &Action| (0..10).filter(|&s| evaluate(&obj, a, s).success).count();
    println!("base {}", rate(&base));
    for i in 0..8 {
        print!("param {i}:");
        for dlt in [-10.0, -5.0, -2.0, 2.0, 5.0, 10.0] {
            let mut a = base;
            match i { 0..=5 => a.servo_deltas_deg[i] = (a.servo_deltas_deg[i] + dlt).clamp(-20.0, 20.0), 6 => a.catch_delay_secs = (a.catch_delay_secs + dlt * 0.02).clamp(0.0, 0.5), _ => a.grasp_offset_mm += dlt }
            print!(" {dlt:+}:{}", rate(&a));
        }
        println!();
    }
}
