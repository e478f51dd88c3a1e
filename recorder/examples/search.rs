//! Search probe (development aid).
use softspin_recorder::sim::{objects, search};
fn main() {
    let obj = objects::by_name(&std::env::args().nth(1).unwrap()).unwrap();
    let it: usize = std::env::args().nth(2).unwrap().parse().unwrap();
    for rs in 1..=8 {
        let t = std::time::Instant::now();
        let r = search::search(&obj, &search::SearchConfig { iterations: it, rng_seed: rs, ..Default::default() });
        let k = search::successes(&obj, &r.action, 0, 10);
        println!("rs={rs} score={:.2} trials={} {:?} d={:.2} g={:.1} -> {k}/10 ({:?})", r.score, r.trials, r.action.servo_deltas_deg.map(|v| (v*10.0).round()/10.0), r.action.catch_delay_secs, r.action.grasp_offset_mm, t.elapsed());
    }
}
