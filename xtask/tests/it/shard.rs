//! Sharded evaluation as a batch scheduler runs it: N `eval --shard I/N` processes side by
//! side, then `eval --merge`, whose JSON must be the unsharded run's (timings aside).

use std::path::Path;

use serde_json::Value;

use crate::xtask;

const EVAL: [&str; 12] = [
    "eval",
    "--episodes",
    "5",
    "--conditions",
    "color,typos",
    "--seed",
    "9",
    "--mc-samples",
    "3",
    "--uncertainty-scenes",
    "5",
    "--quiet",
];
const SAME: [&str; 6] = ["--batch-size", "2", "--threads", "2", "--failure-gifs", "0"];

fn read(p: &Path) -> Value {
    let mut v: Value = serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap();
    let o = v.as_object_mut().unwrap();
    o.remove("wall_s");
    o.remove("timing");
    v
}

#[test]
fn shards_run_as_processes_merge_into_the_unsharded_report() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let o = xtask()
        .args(EVAL)
        .args(SAME)
        .arg("--report")
        .arg(t.join("whole"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let n = 3;
    let children: Vec<_> = (0..n)
        .map(|i| {
            xtask()
                .args(EVAL)
                .args(SAME)
                .args(["--shard", &format!("{i}/{n}"), "--json"])
                .arg(t.join(format!("parts/{i}.json")))
                .spawn()
                .unwrap()
        })
        .collect();
    for mut c in children {
        assert!(c.wait().unwrap().success());
    }
    let part = read(&t.join("parts/1.json"));
    assert_eq!(part["shard"], serde_json::json!([1, n]));

    // Any order of the parts; the merge writes the whole report's files.
    let parts: Vec<_> = [2, 0, 1].map(|i| t.join(format!("parts/{i}.json"))).into();
    let o = xtask()
        .args(["eval", "--failure-gifs", "0", "--merge"])
        .args(&parts)
        .arg("--report")
        .arg(t.join("merged"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let merged = read(&t.join("merged/eval.json"));
    assert_eq!(merged, read(&t.join("whole/eval.json")));
    assert!(t.join("merged/report.md").is_file());

    // A part missing, or a file that is no report: a clear error and a non-zero exit.
    let o = xtask()
        .args(["eval", "--merge"])
        .args(&parts[..2])
        .arg("--report")
        .arg(t.join("bad"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("part 1/3 is missing"),
        "{err}"
    );
    std::fs::write(t.join("junk.json"), "{\"not\": 1}").unwrap();
    let o = xtask()
        .args(["eval", "--merge"])
        .arg(t.join("junk.json"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("junk.json"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}
