//! Grid probe (development aid).
use softspin_recorder::action::Action;
use softspin_recorder::sim::{evaluate, objects};
fn main() {
    let obj = objects::by_name(&std::env::args().nth(1).unwrap()).unwrap();
    let g: f64 = std::env::args().nth(2).unwrap().parse().unwrap();
    let b: f64 = std::env::args().nth(3).map(|s| s.parse().unwrap()).unwrap_or(0.0);
    for a1 in [-20.0, -16.0, -12.0] { for a2 in [8.0, 11.0, 14.0, 17.0, 20.0] {
        print!("m1={a1:5} m2={a2:5}:");
        for d in [0.0, 0.1, 0.2, 0.3, 0.4, 0.5] {
            let a = Action { servo_deltas_deg: [a1, 0.0, a2, b, 0.0, 0.0], catch_delay_secs: d, grasp_offset_mm: g };
            let o = evaluate(&obj, &a, 0);
            let k = (0..10).filter(|&s| evaluate(&obj, &a, s).success).count();
            print!(" {:6.2}{}{k:2}", o.total_rotation_turns, if o.dropped {"D"} else {" "});
        }
        println!();
    } }
}
