//! The crate rules of ARCHITECTURE.md, checked on the real dependency graph (`cargo
//! metadata`): nothing under `recorder/` depends on anything under `analysis/`, the recorder's
//! crates hold nothing heavy, the rig's drivers do not link their emulators, the offline
//! analysis holds no simulator, recorder or rig code; and the optimiser's modules import each
//! other without a cycle.

use std::collections::{BTreeMap, BTreeSet};

/// Package name -> names of its normal (not dev, not build) dependencies, from the resolve.
fn normal_dependency_graph() -> BTreeMap<String, BTreeSet<String>> {
    dependency_graph_and_folders().0
}

/// The workspace's crates by the folder of their manifest, relative to the workspace root.
fn workspace_folders() -> BTreeMap<String, String> {
    dependency_graph_and_folders().1
}

fn dependency_graph_and_folders() -> (BTreeMap<String, BTreeSet<String>>, BTreeMap<String, String>)
{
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
    let root = crate::common::workspace_root();
    let folders: BTreeMap<String, String> = meta["workspace_members"]
        .as_array()
        .unwrap()
        .iter()
        .map(|id| {
            let p = meta["packages"]
                .as_array()
                .unwrap()
                .iter()
                .find(|p| p["id"] == *id)
                .unwrap();
            let manifest = std::path::Path::new(p["manifest_path"].as_str().unwrap());
            let folder = manifest.parent().unwrap().strip_prefix(&root).unwrap();
            (
                p["name"].as_str().unwrap().to_string(),
                folder.to_string_lossy().into_owned(),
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
    (graph, folders)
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

/// Whether `folder` is `top` or inside it.
fn under(folder: &str, top: &str) -> bool {
    folder == top || folder.starts_with(&format!("{top}/"))
}

#[test]
fn no_crate_under_recorder_depends_on_one_under_analysis() {
    let g = normal_dependency_graph();
    let folders = workspace_folders();
    let recorder: Vec<&String> = folders
        .iter()
        .filter(|(_, f)| under(f, "recorder"))
        .map(|(n, _)| n)
        .collect();
    let analysis: BTreeSet<&String> = folders
        .iter()
        .filter(|(_, f)| under(f, "analysis"))
        .map(|(n, _)| n)
        .collect();
    assert!(recorder.len() >= 5, "recorder crates: {recorder:?}");
    assert!(analysis.len() >= 2, "analysis crates: {analysis:?}");
    for r in recorder {
        let deps = closure(&g, r);
        let up: Vec<&&String> = analysis
            .iter()
            .filter(|a| deps.contains(a.as_str()))
            .collect();
        assert!(
            up.is_empty(),
            "{r} (under recorder/) depends on {up:?} (under analysis/)"
        );
    }
    // The trial format sits beside the messages it writes, under schemas/.
    assert_eq!(folders["softspin-trial"], "schemas/trial");
}

#[test]
fn the_recorder_holds_no_simulator_and_nothing_heavy() {
    let g = normal_dependency_graph();
    let mut banned = HEAVY.to_vec();
    banned.push("softspin-sim");
    banned.push("softspin-analysis");
    assert_none_of(&g, "softspin-recorder", &banned);
    // The binary a lab copies to the rig's computer links the simulator (a default feature)
    // but still nothing heavy; nor does any other crate under recorder/.
    for krate in [
        "softspin-record",
        "softspin-sim",
        "softspin-emulators",
        "softspin-trial",
    ] {
        assert_none_of(&g, krate, &HEAVY);
    }
}

#[test]
fn the_rig_crate_holds_no_simulator_no_emulator_and_nothing_heavy() {
    let g = normal_dependency_graph();
    let deps = closure(&g, "softspin-rig");
    for wanted in [
        "softspin-recorder",
        "softspin-trial",
        "dynamixel2",
        "serial2",
        "signal-hook",
    ] {
        assert!(deps.contains(wanted), "softspin-rig lacks {wanted}");
    }
    let mut banned = HEAVY.to_vec();
    banned.extend([
        "ort-sys",
        "onnxruntime",
        "tract",
        "softspin-sim",
        "softspin-emulators",
        "softspin-analysis",
        "softspin-lab",
    ]);
    assert_none_of(&g, "softspin-rig", &banned);
    // Nor any part of them (rerun's `re_*` crates, `polars-*`, `opencv-*`, `ort-*`).
    let parts: Vec<&String> = deps
        .iter()
        .filter(|d| d.starts_with("re_") || HEAVY.iter().any(|h| d.starts_with(&format!("{h}-"))))
        .collect();
    assert!(parts.is_empty(), "softspin-rig depends on {parts:?}");
    // The emulators speak the drivers' wire format from the other side: they use the rig's
    // framing, never the reverse.
    assert!(closure(&g, "softspin-emulators").contains("softspin-rig"));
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
            "softspin-rig",
            "softspin-emulators",
            "softspin-lab",
        ],
    );
    assert_none_of(&g, "softspin-trial", &HEAVY);
}

/// Module -> the sibling modules of `folder` it names (`crate::optimize::M`, `super::M`).
fn sibling_imports(folder: &std::path::Path, parent: &str) -> BTreeMap<String, BTreeSet<String>> {
    let modules: Vec<String> = std::fs::read_dir(folder)
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            let stem = p.file_stem()?.to_str()?.to_owned();
            (p.extension()? == "rs" && stem != "mod").then_some(stem)
        })
        .collect();
    let mut graph = BTreeMap::new();
    for m in &modules {
        let text = std::fs::read_to_string(folder.join(format!("{m}.rs"))).unwrap();
        // Only the module's own code: its unit tests may use anything.
        let code = text.split("#[cfg(test)]").next().unwrap_or("");
        let named: BTreeSet<String> = modules
            .iter()
            .filter(|other| *other != m)
            .filter(|other| {
                code.contains(&format!("crate::{parent}::{other}"))
                    || code.contains(&format!("super::{other}"))
            })
            .cloned()
            .collect();
        graph.insert(m.clone(), named);
    }
    graph
}

#[test]
fn the_optimisers_modules_import_each_other_without_a_cycle() {
    let folder = crate::common::workspace_root().join("analysis/src/optimize");
    let graph = sibling_imports(&folder, "optimize");
    assert!(graph.len() >= 3, "{graph:?}");
    // Depth-first search for a back edge.
    fn visit<'a>(
        m: &'a str,
        graph: &'a BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<&'a str>,
        done: &mut BTreeSet<&'a str>,
    ) {
        if done.contains(m) {
            return;
        }
        if let Some(start) = path.iter().position(|p| *p == m) {
            panic!(
                "import cycle in analysis/src/optimize: {}",
                path[start..].join(" -> ")
            );
        }
        path.push(m);
        for next in &graph[m] {
            visit(next, graph, path, done);
        }
        path.pop();
        done.insert(m);
    }
    let mut done = BTreeSet::new();
    for m in graph.keys() {
        visit(m, &graph, &mut Vec::new(), &mut done);
    }
}
