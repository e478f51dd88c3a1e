//! Energy probe (development aid).
use softspin_recorder::sim::{hand::HandParams, objects, physics::{ContactParams, Physics}};
fn main() {
    let obj = objects::by_name(&std::env::args().nth(1).unwrap()).unwrap();
    let com = obj.mass_properties().com_u_m;
    let mut p = Physics::new(obj, HandParams::default(), ContactParams::default(), com, 0.0, 0.0, 0.0);
    p.hand.command(0.0, &[-20.0, 0.0, 20.0, 0.0, 0.0, 0.0]);
    for _ in 0..2000 { p.step(); }
    p.body.yaw_rate_radps = -6.0;
    let mut e = p.energy_j();
    for step in 0..8000 { p.step(); let e2 = p.energy_j(); if e2 > e + 1e-9 { println!("step {step}: {e} -> {e2} sup={} reason={:?} yaw={:.1} w={:.2} tilt={:.3}", p.body.supported, p.body.drop_reason, p.body.yaw_rad.to_degrees(), p.body.yaw_rate_radps, p.body.tilt_rad); } e = e2; }
}
