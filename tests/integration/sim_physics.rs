//! Physics sanity of the simulated rig: a held object stays put, energy never grows without
//! input, runs are deterministic, and the hand-crafted action fails as in the paper.

use softspin_recorder::action::Action;
use softspin_recorder::rig::{Arm, Clock, Hand};
use softspin_recorder::sim::hand::HandParams;
use softspin_recorder::sim::objects::{self, ObjectSpec};
use softspin_recorder::sim::physics::{ContactParams, Physics};
use softspin_recorder::sim::{SimRig, evaluate};

fn all_objects() -> Vec<ObjectSpec> {
    ["pen1", "pen2", "pen3", "brush", "screwdriver"]
        .iter()
        .map(|n| objects::by_name(n).unwrap())
        .collect()
}

#[test]
fn held_object_stays_put_without_a_push() {
    for obj in all_objects() {
        for grasp_mm in [0.0, 10.0] {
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
            .filter(|&s| evaluate(&obj, &Action::INITIAL, s).success)
            .count();
        assert_eq!(wins, 0, "the initial action spun {name} {wins}/10 times");
    }
}
