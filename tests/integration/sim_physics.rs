//! Physics sanity of the simulated rig: a held object stays put, energy never grows without
//! input, runs are deterministic, the hand-crafted action fails as in the paper, and an object
//! grasped far from its centre of mass sags in the grasp.

use softspin_recorder::rig::{Arm, Clock, Hand};
use softspin_schemas::action::Action;
use softspin_sim::hand::HandParams;
use softspin_sim::objects::{self, ObjectSpec};
use softspin_sim::physics::{ContactParams, Physics};
use softspin_sim::{SimRig, evaluate};

fn all_objects() -> Vec<ObjectSpec> {
    ["pen1", "pen2", "pen3", "brush", "screwdriver"]
        .iter()
        .map(|n| objects::by_name(n).unwrap())
        .collect()
}

#[test]
fn held_object_stays_put_without_a_push() {
    for obj in all_objects() {
        // Grasped at the centre and 10 mm towards the centre of mass (pen 3's is on the other
        // side: grasped 10 mm away from it, its centre of mass overhangs the pad by 17 mm and it
        // sags out of the soft grasp, `SIMULATION.md`).
        let towards_com = if obj.flipped { -1.0 } else { 1.0 };
        for grasp_mm in [0.0, 10.0 * towards_com] {
            let mut rig = SimRig::new(obj.clone(), 4, false);
            rig.grasp(grasp_mm).unwrap();
            rig.command(&[0.0; 6]).unwrap();
            // The closing fingers square the object up in its first half second.
            rig.sleep_until_ns(600_000_000).unwrap();
            let start = rig.physics().unwrap().body.clone();
            for k in 61..=400u64 {
                rig.sleep_until_ns(k * 10_000_000).unwrap();
                let b = &rig.physics().unwrap().body;
                let moved_mm = ((b.com_m[0] - start.com_m[0]).powi(2)
                    + (b.com_m[1] - start.com_m[1]).powi(2))
                .sqrt()
                    * 1e3;
                let turned_deg = (b.yaw_rad - start.yaw_rad).abs().to_degrees();
                assert!(
                    b.supported,
                    "{} at g={grasp_mm} fell without a push",
                    obj.name
                );
                assert!(
                    moved_mm < 0.5,
                    "{} at g={grasp_mm} moved {moved_mm} mm",
                    obj.name
                );
                assert!(
                    turned_deg < 0.5,
                    "{} at g={grasp_mm} turned {turned_deg} deg",
                    obj.name
                );
            }
        }
    }
}

#[test]
fn energy_never_grows_without_input() {
    for obj in all_objects() {
        let com_mm = obj.mass_properties().com_u_m * 1e3;
        let mut p = Physics::new(
            obj.clone(),
            HandParams::default(),
            ContactParams::default(),
            com_mm * 1e-3,
            0.0,
            0.0,
            0.0,
        );
        // Open the side fingers out of the way and let everything settle.
        p.hand.command(0.0, &[-20.0, 0.0, 20.0, 0.0, 0.0, 0.0]);
        for _ in 0..2000 {
            p.step();
        }
        // Spin the object by hand, then leave it alone: no servo moves from here on.
        p.body.yaw_rate_radps = -6.0;
        let mut e_prev = p.energy_j();
        let e0 = e_prev;
        for step in 0..8000 {
            p.step();
            let e = p.energy_j();
            assert!(
                e <= e_prev + 1e-9,
                "{}: energy grew from {e_prev} to {e} J at step {step}",
                obj.name
            );
            e_prev = e;
        }
        assert!(
            e_prev < e0,
            "{}: the spin should lose energy to friction",
            obj.name
        );
    }
}

#[test]
fn same_seed_gives_the_same_trajectory_bit_for_bit() {
    let trajectory = |seed: u64| {
        let mut rig = SimRig::new(objects::pen2(), seed, false);
        rig.grasp(14.0).unwrap();
        rig.command(&[0.0; 6]).unwrap();
        let mut states = Vec::new();
        for k in 1..=300u64 {
            if k == 50 {
                rig.command(&[-20.0, 0.0, 17.0, 0.0, 0.0, 0.0]).unwrap();
            }
            rig.sleep_until_ns(k * 10_000_000).unwrap();
            states.push(rig.physics().unwrap().body.clone());
        }
        states
    };
    let a = trajectory(11);
    let b = trajectory(11);
    assert!(a == b, "same seed, different trajectories");
    assert!(
        a != trajectory(12),
        "the seed should change the trial's noise"
    );
    assert!(
        a.last().unwrap().yaw_rad.abs() > 1.0,
        "the spin should have turned the pen"
    );
}

#[test]
fn hand_crafted_initial_action_fails_on_every_pen() {
    for name in ["pen1", "pen2", "pen3"] {
        let obj = objects::by_name(name).unwrap();
        let wins = (0..10)
            .filter(|&s| evaluate(&obj, &Action::INITIAL, s).unwrap().success)
            .count();
        assert_eq!(wins, 0, "the initial action spun {name} {wins}/10 times");
    }
}

#[test]
fn grasped_with_its_centre_of_mass_beyond_the_pad_a_pen_sags_towards_its_heavy_end() {
    // (object, grasp offset mm, sags): pens 2 and 3 at the centre have their centre of mass
    // 16 mm from the pad (radius 9 mm); grasped at it, or a balanced pen at its centre, lie flat.
    for (name, grasp_mm, sags) in [
        ("pen2", 0.0, true),
        ("pen3", 0.0, true),
        ("pen2", 16.0, false),
        ("pen3", -16.0, false),
        ("pen1", 0.0, false),
    ] {
        let obj = objects::by_name(name).unwrap();
        let mut dips_deg = Vec::new();
        for seed in 0..10 {
            let mut rig = SimRig::new(obj.clone(), seed, false);
            rig.grasp(grasp_mm).unwrap();
            let p = rig.physics().unwrap();
            let (origin, axis, _) = p.object_frame();
            let heavy = p.mass.com_u_m.signum() * obj.length_m / 2.0;
            let end_z = |u: f64| origin[2] + axis[2] * u;
            // How far the heavy end sits below the light end, as an angle.
            let dip = ((end_z(-heavy) - end_z(heavy)) / obj.length_m)
                .asin()
                .to_degrees();
            dips_deg.push(dip);
        }
        if sags {
            assert!(
                dips_deg.iter().all(|&d| d > 0.5 && d < 8.0),
                "{name} at g={grasp_mm}: heavy end dips {dips_deg:?} deg"
            );
            let mean = dips_deg.iter().sum::<f64>() / dips_deg.len() as f64;
            assert!(
                (2.0..5.0).contains(&mean),
                "{name} at g={grasp_mm}: mean dip {mean} deg"
            );
        } else {
            assert!(
                dips_deg.iter().all(|d| d.abs() < 0.01),
                "{name} at g={grasp_mm} should lie flat: {dips_deg:?} deg"
            );
        }
    }
}
