//! The landscape is the paper's problem: searches over the action space on ground truth find
//! reliable spins for every object, with grasp points that follow the centre of mass, the
//! screwdriver is the hardest, and a centre grasp cannot spin an unbalanced pen reliably.

use rayon::prelude::*;
use softspin_recorder::sim::objects;
use softspin_recorder::sim::search::{Grid, SearchConfig, grid_search, search, successes};

#[test]
fn searches_find_reliable_spins_and_grasps_follow_the_centre_of_mass() {
    let mut grasp = std::collections::BTreeMap::new();
    let mut reliable = std::collections::BTreeMap::new();
    for name in ["pen1", "pen2", "pen3", "brush", "screwdriver"] {
        let obj = objects::by_name(name).unwrap();
        let r = grid_search(&obj, &Grid::default(), 2, 30);
        let (action, wins) = r.best;
        if name != "screwdriver" {
            assert!(
                wins >= 9,
                "{name}: best grid action spins {wins}/10: {action:?}"
            );
        }
        grasp.insert(name, action.grasp_offset_mm);
        reliable.insert(name, r.checked.iter().filter(|(_, k)| *k >= 9).count());
    }
    assert!(
        grasp["pen2"] > 0.0 && grasp["pen3"] < 0.0,
        "best grasp offsets {grasp:?}"
    );
    let hardest = reliable.iter().min_by_key(|(_, n)| **n).unwrap();
    assert_eq!(
        *hardest.0, "screwdriver",
        "reliable grid actions per object: {reliable:?}"
    );

    // The screwdriver needs all eight parameters: the (1+1)-ES from the initial action,
    // best of eight restarts, judged on held-out seeds.
    let obj = objects::screwdriver();
    let best = (1..=8u64)
        .into_par_iter()
        .map(|rs| {
            let r = search(
                &obj,
                &SearchConfig {
                    rng_seed: rs,
                    ..Default::default()
                },
            );
            successes(&obj, &r.action, 0, 10)
        })
        .max()
        .unwrap();
    assert!(best >= 5, "screwdriver: best action found spins {best}/10");
}

#[test]
fn centre_grasp_cannot_spin_an_unbalanced_pen_reliably() {
    // The (1+1)-ES over (s, d) with g = 0, best of four restarts, judged on held-out seeds;
    // the grid with a free grasp spins pen 3 9/10 or better (test above). Pen 3's centre of
    // mass sits 16 mm from the centre, so a centre grasp overhangs the pad and sags (the paper:
    // (s,d) 0/10 on pen 3, 10/10 with the grasp optimised).
    let obj = objects::pen3();
    let best = (1..=4u64)
        .into_par_iter()
        .map(|rs| {
            let r = search(
                &obj,
                &SearchConfig {
                    rng_seed: rs,
                    space: softspin_recorder::action::SearchSpace::Sd,
                    ..Default::default()
                },
            );
            successes(&obj, &r.action, 0, 10)
        })
        .max()
        .unwrap();
    assert!(
        best <= 5,
        "pen3: a centre grasp spun {best}/10; the paper's ablation found it fails"
    );
}
