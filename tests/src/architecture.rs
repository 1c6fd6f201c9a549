//! The dependency rules of `docs/ARCHITECTURE.md`, checked on the
//! workspace's own `cargo metadata`: a rule broken by a new `Cargo.toml`
//! line fails here, not in a review.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Each workspace member's normal (not dev or build) dependencies, and the
/// folder it lives in relative to the workspace root.
struct Workspace {
    deps: BTreeMap<String, BTreeSet<String>>,
    folders: BTreeMap<String, String>,
}

fn workspace() -> Workspace {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = std::process::Command::new(env!("CARGO"))
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(&root)
        .output()
        .expect("running cargo metadata");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let root = std::fs::canonicalize(&root).unwrap();
    let mut ws = Workspace {
        deps: BTreeMap::new(),
        folders: BTreeMap::new(),
    };
    for p in meta["packages"].as_array().unwrap() {
        let name = p["name"].as_str().unwrap().to_owned();
        let deps = p["dependencies"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|d| d["kind"].is_null())
            .map(|d| d["name"].as_str().unwrap().to_owned())
            .collect();
        let manifest = Path::new(p["manifest_path"].as_str().unwrap());
        let folder = manifest.parent().unwrap().strip_prefix(&root).unwrap();
        ws.folders
            .insert(name.clone(), folder.to_string_lossy().into_owned());
        ws.deps.insert(name, deps);
    }
    ws
}

impl Workspace {
    /// Everything `crate_name` links, through workspace crates.
    fn closure(&self, crate_name: &str) -> BTreeSet<String> {
        let mut seen = BTreeSet::new();
        let mut todo = vec![crate_name.to_owned()];
        while let Some(c) = todo.pop() {
            for d in self.deps.get(&c).into_iter().flatten() {
                if seen.insert(d.clone()) {
                    todo.push(d.clone());
                }
            }
        }
        seen
    }

    fn assert_never(&self, crates: &[&str], forbidden: &[&str], why: &str) {
        for c in crates {
            assert!(self.deps.contains_key(*c), "{c} is not a workspace member");
            let links = self.closure(c);
            for f in forbidden {
                assert!(!links.contains(*f), "{c} links {f}: {why}");
            }
        }
    }
}

const STAGES: [&str; 4] = ["pcs-acquire", "pcs-transform", "pcs-filter", "pcs-publish"];
/// What iceoryx2 plumbing brings in.
const SHARED_MEMORY: [&str; 3] = ["pcs-frame", "iceoryx2", "nix"];

#[test]
fn no_stage_depends_on_another_stage() {
    let ws = workspace();
    for stage in STAGES {
        let others: Vec<&str> = STAGES.iter().copied().filter(|s| *s != stage).collect();
        ws.assert_never(
            &[stage],
            &others,
            "a stage depends on the frame contract only",
        );
        assert!(
            ws.deps[stage].contains("pcs-frame"),
            "{stage} without the frame contract"
        );
    }
}

#[test]
fn clients_never_link_a_stage_or_shared_memory() {
    let ws = workspace();
    let clients = [
        "pcs-wire",
        "pcs-client",
        "pcs-viewer",
        "pcs-ssl",
        "pcs-vision",
    ];
    ws.assert_never(&clients, &STAGES, "a team takes the client crates alone");
    ws.assert_never(
        &clients,
        &SHARED_MEMORY,
        "clients run on PCs without the pipeline",
    );
    let wire_deps: Vec<&String> = ws.deps["pcs-wire"]
        .iter()
        .filter(|d| ws.deps.contains_key(*d))
        .collect();
    assert!(wire_deps.is_empty(), "pcs-wire depends on {wire_deps:?}");
}

#[test]
fn geometry_simulator_calibration_and_formats_link_no_shared_memory_and_no_stage() {
    let ws = workspace();
    let light = ["pcs-geometry", "pcs-sim", "pcs-calibrate", "pcs-formats"];
    ws.assert_never(&light, &SHARED_MEMORY, "they are used without the pipeline");
    ws.assert_never(&light, &STAGES, "they are used without the pipeline");
}

/// The Kinect v2 decoder is plain computation on buffers: a future
/// acquire source and any offline tool take it without the rest of pcs.
#[test]
fn the_kinect2_decoder_depends_on_nothing_of_pcs() {
    let ws = workspace();
    let decoder = "pcs-kinect2-decode";
    assert!(
        ws.deps.contains_key(decoder),
        "{decoder} is not a workspace member"
    );
    let of_pcs: Vec<String> = ws
        .closure(decoder)
        .into_iter()
        .filter(|d| ws.deps.contains_key(d))
        .collect();
    assert!(of_pcs.is_empty(), "{decoder} depends on {of_pcs:?}");
}

#[test]
fn the_code_map_names_every_crate_folder_and_the_stages_stand_at_the_top() {
    let ws = workspace();
    let doc = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/ARCHITECTURE.md"),
    )
    .unwrap();
    for (name, folder) in &ws.folders {
        let row = format!("| `{folder}/` | `{name}`");
        assert!(
            doc.contains(&row),
            "ARCHITECTURE.md's code map has no row {row}"
        );
        let top = !folder.contains('/');
        let pipeline = STAGES.contains(&name.as_str()) || name == "pcs-tests";
        assert_eq!(
            top, pipeline,
            "{name} in {folder}/: the top level shows the pipeline"
        );
    }
}
