//! The landscape is the paper's problem: searches over the action space on ground truth find
//! reliable spins for every object, with grasp points that follow the centre of mass, the
//! screwdriver is the hardest, and a centre grasp cannot spin an unbalanced pen reliably.

use rayon::prelude::*;
use softspin_schemas::action::SearchSpace;
use softspin_sim::objects::{self, ObjectSpec};
use softspin_sim::search::{Grid, SearchConfig, grid_search, search, successes};

/// Successes out of 10 held-out trials of the best of `restarts` (1+1)-ES runs over `space`.
fn best_of_restarts(obj: &ObjectSpec, space: SearchSpace, restarts: u64) -> usize {
    (1..=restarts)
        .into_par_iter()
        .map(|rs| {
            let config = SearchConfig {
                rng_seed: rs,
                space,
                ..Default::default()
            };
            successes(obj, &search(obj, &config).unwrap().action, 0, 10).unwrap()
        })
        .max()
        .unwrap_or(0)
}

#[test]
fn searches_find_reliable_spins_and_grasps_follow_the_centre_of_mass() {
    let mut grasp = std::collections::BTreeMap::new();
    let mut reliable = std::collections::BTreeMap::new();
    for name in ["pen1", "pen2", "pen3", "brush", "screwdriver"] {
        let obj = objects::by_name(name).unwrap();
        let r = grid_search(&obj, &Grid::default(), 2, 30).unwrap();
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
    let best = best_of_restarts(&objects::screwdriver(), SearchSpace::Full, 8);
    assert!(best >= 5, "screwdriver: best action found spins {best}/10");
}

#[test]
fn centre_grasp_cannot_spin_an_unbalanced_pen_reliably() {
    // The (1+1)-ES over (s, d) with g = 0, best of four restarts, judged on held-out seeds;
    // the grid with a free grasp spins pen 3 9/10 or better (test above). Pen 3's centre of
    // mass sits 16 mm from the centre, so a centre grasp overhangs the pad and sags (the paper:
    // (s,d) 0/10 on pen 3, 10/10 with the grasp optimised).
    let best = best_of_restarts(&objects::pen3(), SearchSpace::Sd, 4);
    assert!(
        best <= 5,
        "pen3: a centre grasp spun {best}/10; the paper's ablation found it fails"
    );
    // Positive control in the same space with the same budget: on pen 1, whose centre of
    // mass is at its centre, the same search finds a reliable spin, so pen 3's failure is the
    // grasp's, not the search's.
    let control = best_of_restarts(&objects::pen1(), SearchSpace::Sd, 4);
    assert!(
        control >= 9,
        "pen1: the (s, d) search found only {control}/10, so it cannot tell the grasp apart"
    );
}
