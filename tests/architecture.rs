//! The Architecture Invariants of `docs/architecture.md` that Cargo alone does not enforce:
//! which crates may (transitively) depend on which, that no crate's files import each
//! other in a cycle, and that source files stay small.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Package name → names of its normal (non-dev, non-build) dependencies, for the host.
fn dependency_graph() -> BTreeMap<String, BTreeSet<String>> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let vv = Command::new(&cargo).arg("-vV").output().expect("cargo -vV");
    let vv = String::from_utf8_lossy(&vv.stdout);
    let host = vv
        .lines()
        .find_map(|l| l.strip_prefix("host: "))
        .expect("host triple")
        .to_string();
    // `--filter-platform` keeps the graph to what this machine builds, so `--offline`
    // needs nothing beyond what the build already downloaded.
    let out = Command::new(&cargo)
        .current_dir(root())
        .args(["metadata", "--format-version", "1", "--offline", "--locked"])
        .args(["--filter-platform", &host])
        .output()
        .expect("cargo metadata");
    assert!(
        out.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m: Value = serde_json::from_slice(&out.stdout).expect("metadata JSON");
    let names: BTreeMap<&str, &str> = m["packages"]
        .as_array()
        .expect("packages")
        .iter()
        .map(|p| (p["id"].as_str().unwrap(), p["name"].as_str().unwrap()))
        .collect();
    let mut graph = BTreeMap::new();
    for node in m["resolve"]["nodes"].as_array().expect("resolve.nodes") {
        let deps = node["deps"]
            .as_array()
            .into_iter()
            .flatten()
            .filter(|d| {
                d["dep_kinds"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .any(|k| k["kind"].is_null())
            })
            .map(|d| names[d["pkg"].as_str().unwrap()].to_string())
            .collect();
        graph.insert(names[node["id"].as_str().unwrap()].to_string(), deps);
    }
    graph
}

fn transitive(graph: &BTreeMap<String, BTreeSet<String>>, krate: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut todo = vec![krate.to_string()];
    while let Some(k) = todo.pop() {
        for d in graph.get(&k).into_iter().flatten() {
            if seen.insert(d.clone()) {
                todo.push(d.clone());
            }
        }
    }
    seen
}

#[test]
fn crates_depend_only_on_what_their_layer_allows() {
    let g = dependency_graph();
    let forbidden: &[(&str, &[&str])] = &[
        // Data generation and evaluation know no model: no tensors at all.
        (
            "mpn-data",
            &[
                "candle-core",
                "candle-nn",
                "mpn-lang",
                "mpn-vision",
                "mpn-dmp",
                "mpn-eval",
                "mpn-train",
            ],
        ),
        (
            "mpn-eval",
            &[
                "candle-core",
                "candle-nn",
                "mpn-lang",
                "mpn-vision",
                "mpn-dmp",
                "mpn-train",
            ],
        ),
        // The simulator knows nothing of tensors or language.
        (
            "mpn-sim",
            &[
                "candle-core",
                "candle-nn",
                "mpn-lang",
                "mpn-vision",
                "mpn-dmp",
                "mpn-data",
            ],
        ),
        // The encoders know nothing of DMPs, the simulator or the task.
        (
            "mpn-lang",
            &[
                "mpn-dmp",
                "mpn-sim",
                "mpn-vision",
                "mpn-data",
                "mpn-eval",
                "rapier3d",
            ],
        ),
        (
            "mpn-vision",
            &[
                "mpn-dmp", "mpn-sim", "mpn-lang", "mpn-data", "mpn-eval", "rapier3d",
            ],
        ),
    ];
    for (krate, banned) in forbidden {
        let deps = transitive(&g, krate);
        for b in *banned {
            assert!(
                !deps.contains(*b),
                "{krate} depends on {b} (directly or through {:?})",
                g[*krate]
            );
        }
    }
    let dmp: BTreeSet<&str> = g["mpn-dmp"].iter().map(String::as_str).collect();
    assert_eq!(
        dmp,
        BTreeSet::from(["candle-core", "thiserror"]),
        "mpn-dmp may depend on candle-core and thiserror only"
    );
}

/// `crate::<module>` paths used on the non-comment lines of `text`.
fn crate_paths(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for line in text.lines() {
        let code = line.trim_start();
        if code.starts_with("//") {
            continue;
        }
        let code = code.split("//").next().unwrap_or("");
        let mut rest = code;
        while let Some(i) = rest.find("crate::") {
            rest = &rest[i + "crate::".len()..];
            let name: String = rest
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            if name.starts_with(|c: char| c.is_ascii_lowercase()) {
                out.insert(name);
            }
            // `use crate::{a::X, b::Y}`: every module named in the group.
            if let Some(inner) = rest.strip_prefix('{') {
                let group: String = inner.chars().take_while(|c| *c != '}').collect();
                for item in group.split(',') {
                    let m: String = item
                        .trim()
                        .chars()
                        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                        .collect();
                    if item.trim().contains("::") && !m.is_empty() {
                        out.insert(m);
                    }
                }
            }
        }
    }
    out
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn no_crate_has_an_import_cycle_between_its_modules() {
    for entry in std::fs::read_dir(root().join("crates")).unwrap() {
        let src = entry.unwrap().path().join("src");
        if !src.is_dir() {
            continue;
        }
        // Top-level module of each file: `src/a.rs` and `src/a/**` are module `a`.
        let mut files = Vec::new();
        rust_files(&src, &mut files);
        let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for f in &files {
            let rel = f.strip_prefix(&src).unwrap();
            let first = rel
                .components()
                .next()
                .unwrap()
                .as_os_str()
                .to_string_lossy();
            let module = first.trim_end_matches(".rs").to_string();
            if module == "lib" || module == "main" {
                continue;
            }
            let text = std::fs::read_to_string(f).unwrap();
            let text = text.split("#[cfg(test)]").next().unwrap_or("");
            for target in crate_paths(text) {
                let is_module = src.join(format!("{target}.rs")).exists()
                    || src.join(&target).join("mod.rs").exists();
                if is_module && target != module {
                    edges.entry(module.clone()).or_default().insert(target);
                }
            }
        }
        // Depth-first search for a back edge.
        fn visit(
            m: &str,
            edges: &BTreeMap<String, BTreeSet<String>>,
            stack: &mut Vec<String>,
            done: &mut BTreeSet<String>,
        ) -> Option<Vec<String>> {
            if let Some(i) = stack.iter().position(|s| s == m) {
                let mut cycle = stack[i..].to_vec();
                cycle.push(m.to_string());
                return Some(cycle);
            }
            if done.contains(m) {
                return None;
            }
            stack.push(m.to_string());
            for t in edges.get(m).into_iter().flatten() {
                if let Some(c) = visit(t, edges, stack, done) {
                    return Some(c);
                }
            }
            stack.pop();
            done.insert(m.to_string());
            None
        }
        let mut done = BTreeSet::new();
        for m in edges.keys() {
            if let Some(cycle) = visit(m, &edges, &mut Vec::new(), &mut done) {
                panic!(
                    "{}: modules import each other: {}",
                    src.display(),
                    cycle.join(" → ")
                );
            }
        }
    }
}

/// Files allowed past the size limit, with the reason.
const LONG_FILES: &[(&str, &str)] = &[];

#[test]
fn source_files_stay_small() {
    let mut files = Vec::new();
    rust_files(&root().join("crates"), &mut files);
    rust_files(&root().join("xtask"), &mut files);
    let mut long = Vec::new();
    for f in files {
        let lines = std::fs::read_to_string(&f).unwrap().lines().count();
        let rel = f.strip_prefix(root()).unwrap().display().to_string();
        if lines > 640 && !LONG_FILES.iter().any(|(p, _)| *p == rel) {
            long.push(format!("{rel} ({lines} lines)"));
        }
    }
    assert!(long.is_empty(), "split these by concern: {long:?}");
}
