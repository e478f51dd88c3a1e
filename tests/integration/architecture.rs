//! The crate rules of ARCHITECTURE.md, checked on the real dependency graph
//! (`cargo metadata`): the recorder stays thin and holds no simulator, the real hand's crate
//! is as light, the offline analysis depends on neither the simulator nor rig code.

use std::collections::{BTreeMap, BTreeSet};

/// Package name -> names of its normal (not dev, not build) dependencies, from the resolve.
fn normal_dependency_graph() -> BTreeMap<String, BTreeSet<String>> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    // This machine's platform only: a fresh machine's registry cache holds the crates built
    // here, not those of other platforms' dependencies (android_system_properties, ...).
    let rustc = std::process::Command::new("rustc")
        .arg("-vV")
        .output()
        .unwrap();
    let host = String::from_utf8_lossy(&rustc.stdout)
        .lines()
        .find_map(|l| l.strip_prefix("host: ").map(str::to_owned))
        .expect("rustc -vV names the host");
    let o = std::process::Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--locked", "--offline"])
        .args(["--filter-platform", &host])
        .current_dir(crate::common::workspace_root())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let meta: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let name_of: BTreeMap<String, String> = meta["packages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                p["id"].as_str().unwrap().to_string(),
                p["name"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for node in meta["resolve"]["nodes"].as_array().unwrap() {
        let name = name_of[node["id"].as_str().unwrap()].clone();
        let deps = graph.entry(name).or_default();
        for d in node["deps"].as_array().unwrap() {
            let normal = d["dep_kinds"]
                .as_array()
                .unwrap()
                .iter()
                .any(|k| k["kind"].is_null());
            if normal {
                deps.insert(name_of[d["pkg"].as_str().unwrap()].clone());
            }
        }
    }
    graph
}

/// Every package `root` depends on, directly or not, through normal dependencies.
fn closure(graph: &BTreeMap<String, BTreeSet<String>>, root: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut todo = vec![root.to_string()];
    while let Some(p) = todo.pop() {
        for d in graph.get(&p).into_iter().flatten() {
            if seen.insert(d.clone()) {
                todo.push(d.clone());
            }
        }
    }
    seen
}

fn assert_none_of(graph: &BTreeMap<String, BTreeSet<String>>, root: &str, banned: &[&str]) {
    let deps = closure(graph, root);
    assert!(deps.contains("softspin-schemas"), "{root} not in the graph");
    let found: Vec<&&str> = banned.iter().filter(|b| deps.contains(**b)).collect();
    assert!(found.is_empty(), "{root} depends on {found:?}");
}

const HEAVY: [&str; 4] = ["polars", "opencv", "rerun", "ort"];

#[test]
fn the_recorder_holds_no_simulator_and_nothing_heavy() {
    let g = normal_dependency_graph();
    let mut banned = HEAVY.to_vec();
    banned.push("softspin-sim");
    banned.push("softspin-analysis");
    assert_none_of(&g, "softspin-recorder", &banned);
    // The binary a lab copies to the rig's computer links the simulator (a default feature)
    // but still nothing heavy.
    assert_none_of(&g, "softspin-record", &HEAVY);
}

#[test]
fn the_hand_crate_holds_no_simulator_and_nothing_heavy() {
    let g = normal_dependency_graph();
    let deps = closure(&g, "softspin-rig-moe");
    for wanted in ["softspin-recorder", "dynamixel2", "serial2", "signal-hook"] {
        assert!(deps.contains(wanted), "softspin-rig-moe lacks {wanted}");
    }
    let mut banned = HEAVY.to_vec();
    banned.extend([
        "ort-sys",
        "onnxruntime",
        "tract",
        "softspin-sim",
        "softspin-analysis",
        "softspin-lab",
    ]);
    // `softspin-trial` is allowed (the replay camera reads a trial with it): it is light, and
    // it holds nothing heavy itself (checked below).
    assert_none_of(&g, "softspin-rig-moe", &banned);
    // Nor any part of them (rerun's `re_*` crates, `polars-*`, `opencv-*`, `ort-*`).
    let parts: Vec<&String> = deps
        .iter()
        .filter(|d| d.starts_with("re_") || HEAVY.iter().any(|h| d.starts_with(&format!("{h}-"))))
        .collect();
    assert!(parts.is_empty(), "softspin-rig-moe depends on {parts:?}");
}

#[test]
fn the_analysis_depends_on_neither_the_simulator_nor_rig_code() {
    let g = normal_dependency_graph();
    assert_none_of(
        &g,
        "softspin-analysis",
        &[
            "softspin-sim",
            "softspin-recorder",
            "softspin-rig-moe",
            "softspin-lab",
        ],
    );
    assert_none_of(&g, "softspin-trial", &HEAVY);
}
