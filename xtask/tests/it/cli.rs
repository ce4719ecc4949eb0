//! The command line's papercuts, against the real binary and the shipped checkpoint:
//! seed arguments, picture names and folders, closed pipes, `run --json`'s trajectory,
//! replaying evaluation episodes, and the README's examples.

use std::path::Path;
use std::process::{Output, Stdio};

use serde_json::Value;

use crate::xtask;

fn run(args: &[&str]) -> Output {
    xtask().args(args).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(o: &Output) -> Value {
    assert!(o.status.success(), "{}", stderr(o));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn is_png(p: &Path) -> bool {
    std::fs::read(p).is_ok_and(|b| b.starts_with(b"\x89PNG\r\n\x1a\n"))
}

#[test]
fn every_seed_argument_explains_its_range() {
    for cmd in ["gen-data", "eval", "scene", "run", "calibrate"] {
        for bad in ["-1", "18446744073709551616", "x"] {
            let o = run(&[cmd, "--seed", bad]);
            let e = stderr(&o);
            assert_eq!(o.status.code(), Some(2), "{cmd} --seed {bad}: {e}");
            assert!(e.contains("0…2^64−1"), "{cmd} --seed {bad}: {e}");
            assert!(!e.contains("unexpected argument"), "{cmd}: {e}");
        }
    }
    let o = run(&[
        "run",
        "--condition",
        "shape",
        "--index",
        "-1",
        "--seed",
        "0",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("not an episode index"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn scene_out_creates_its_folder_and_refuses_other_formats() {
    let tmp = tempfile::tempdir().unwrap();
    let png = tmp.path().join("new/deeper/scene.png");
    let o = xtask()
        .args(["scene", "--seed", "7", "--out"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(is_png(&png));
    for name in ["scene.jpg", "scene.JPEG", "scene"] {
        let p = tmp.path().join(name);
        let o = xtask()
            .args(["scene", "--seed", "7", "--out"])
            .arg(&p)
            .output()
            .unwrap();
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{name}: {e}");
        assert!(e.contains("--out") && e.contains(".png"), "{name}: {e}");
        assert!(!e.contains("panicked") && !p.exists(), "{name}: {e}");
    }
}

#[test]
fn run_out_is_a_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("picture.png");
    let o = xtask()
        .args([
            "run",
            "--seed",
            "7",
            "--sentence",
            "the green bowl",
            "--out",
        ])
        .arg(&p)
        .output()
        .unwrap();
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("--out") && e.contains("folder"), "{e}");
    assert!(!p.exists());
}

/// `… | head` closes stdout early: the writer must end quietly, not panic.
#[test]
fn a_closed_stdout_is_not_a_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let report = tmp.path().join("report");
    let report = report.to_str().unwrap();
    let commands: [&[&str]; 4] = [
        &["scene", "--seed", "7", "--json"],
        &["scene", "--seed", "7"],
        &[
            "run",
            "--seed",
            "7",
            "--sentence",
            "the green bowl",
            "--json",
            "--mc-samples",
            "0",
        ],
        &[
            "eval",
            "--episodes",
            "1",
            "--conditions",
            "color",
            "--mc-samples",
            "0",
            "--quiet",
            "--failure-gifs",
            "0",
            "--report",
            report,
        ],
    ];
    for args in commands {
        let mut child = xtask()
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let o = child.wait_with_output().unwrap();
        let e = stderr(&o);
        assert!(o.status.success(), "{args:?}: {e}");
        assert!(!e.contains("panicked"), "{args:?}: {e}");
    }
}

#[test]
fn run_json_holds_the_trajectory() {
    let v = json(&run(&[
        "run",
        "--seed",
        "7",
        "--sentence",
        "put the cube in the green bowl",
        "--json",
        "--mc-samples",
        "0",
    ]));
    let traj = v["trajectory"].as_array().unwrap();
    assert!(traj.len() > 10);
    assert!(traj
        .iter()
        .all(|r| r.as_array().is_some_and(|r| r.len() == 7)));
    assert!(v["dt"].as_f64().unwrap() > 0.0);
    assert_eq!(v["matching_bowls"], serde_json::json!([1]));
    assert!(v.get("replay").is_none());
}

#[test]
fn run_arguments_fit_together() {
    let fails = |args: &[&str], says: &str| {
        let o = run(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(says), "{args:?}: {}", stderr(&o));
    };
    fails(&["run", "--seed", "7"], "--sentence");
    fails(&["run", "--seed", "0", "--condition", "shape"], "--index");
    fails(
        &["run", "--seed", "0", "--index", "3", "--sentence", "red"],
        "--condition",
    );
    fails(
        &[
            "run",
            "--seed",
            "0",
            "--condition",
            "shape",
            "--index",
            "3",
            "--bowls",
            "4",
        ],
        "--bowls",
    );
    fails(
        &[
            "run",
            "--seed",
            "0",
            "--condition",
            "colour",
            "--index",
            "3",
        ],
        "color",
    );
}

/// Every episode of an evaluation replays with `run --condition C --index I --seed S`:
/// the same scene and command, the same bowl; failures are animated and listed.
#[test]
fn evaluation_episodes_replay_and_failures_are_animated() {
    let tmp = tempfile::tempdir().unwrap();
    let report = tmp.path().join("report");
    let o = xtask()
        .args([
            "eval",
            "--episodes",
            "4",
            "--conditions",
            "shape,heldout_words",
            "--seed",
            "3",
            "--mc-samples",
            "0",
            "--quiet",
            "--failure-gifs",
            "2",
            "--report",
        ])
        .arg(&report)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let eval: Value =
        serde_json::from_slice(&std::fs::read(report.join("eval.json")).unwrap()).unwrap();
    let episodes = eval["episodes"].as_array().unwrap();
    let failed = episodes.iter().filter(|e| e["success"] == false).count();
    let gifs = eval["failure_gifs"].as_array().unwrap();
    assert_eq!(gifs.len(), failed.min(2));
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    for g in gifs {
        let file = g["file"].as_str().unwrap();
        let bytes = std::fs::read(report.join(file)).unwrap();
        assert!(bytes.starts_with(b"GIF89a"), "{file}");
        assert!(md.contains(file), "{file} not in report.md");
    }
    for e in episodes {
        let (c, i) = (e["condition"].as_str().unwrap(), e["index"].to_string());
        let v = json(&run(&[
            "run",
            "--condition",
            c,
            "--index",
            &i,
            "--seed",
            "3",
            "--json",
            "--mc-samples",
            "0",
        ]));
        let replay = &v["replay"];
        assert_eq!(replay["scene_seed"], e["scene_seed"], "{c} #{i}");
        assert_eq!(replay["sentence"], e["sentence"], "{c} #{i}");
        assert_eq!(v["sentence"], e["sentence"], "{c} #{i}");
        assert_eq!(v["landed_in"], e["landed_in"], "{c} #{i}");
        assert_eq!(v["failure"], e["failure"], "{c} #{i}");
        assert!(
            md.contains(&format!("--condition {c} --index {i} --seed 3")) || e["success"] == true
        );
    }
}

/// The README's quick-start `scene` and `run` lines work as printed, and the command of
/// each `run` names a bowl its scene has.
#[test]
fn readme_examples_work() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../README.md")).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let mut n = 0;
    for line in readme.lines().map(str::trim) {
        let Some(rest) = line.strip_prefix("cargo xtask ") else {
            continue;
        };
        if !(rest.starts_with("scene ") || rest.starts_with("run ")) {
            continue;
        }
        let rest = rest.split(" #").next().unwrap();
        let mut args = Vec::new();
        let mut quoted = rest.split('"');
        for (k, part) in quoted.by_ref().enumerate() {
            if k % 2 == 1 {
                args.push(part.to_string());
            } else {
                args.extend(part.split_whitespace().map(str::to_string));
            }
        }
        // Pictures go to a scratch folder, not the working directory.
        for k in 0..args.len() {
            if args[k] == "--out" {
                args[k + 1] = tmp
                    .path()
                    .join(format!("{n}-{}", args[k + 1]))
                    .display()
                    .to_string();
            }
        }
        let o = xtask().args(&args).output().unwrap();
        let e = stderr(&o);
        assert!(o.status.success(), "`{line}`: {e}");
        assert!(!e.contains("no bowl in this scene fits"), "`{line}`: {e}");
        n += 1;
    }
    assert!(n >= 2, "the README shows {n} scene/run examples");
}
