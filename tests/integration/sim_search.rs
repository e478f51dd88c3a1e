//! The landscape is the paper's problem: a grid search over the action space on ground truth
//! finds reliable spins for every object, with grasp points that follow the centre of mass, and
//! the screwdriver is the hardest.

use softspin_recorder::sim::objects;
use softspin_recorder::sim::search::{Grid, grid_search};

#[test]
fn grid_search_finds_reliable_spins_and_grasps_follow_the_centre_of_mass() {
    let mut grasp = std::collections::BTreeMap::new();
    let mut reliable = std::collections::BTreeMap::new();
    for (name, need) in [
        ("pen1", 9),
        ("pen2", 9),
        ("pen3", 9),
        ("brush", 9),
        ("screwdriver", 5),
    ] {
        let obj = objects::by_name(name).unwrap();
        let r = grid_search(&obj, &Grid::default(), 2, 30);
        let (action, wins) = r.best;
        assert!(
            wins >= need,
            "{name}: best grid action spins {wins}/10: {action:?}"
        );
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
        "reliable actions per object: {reliable:?}"
    );
}
