//! Runs that survive their environment: a second writer on a run directory is refused
//! while the first finishes; SIGTERM mid-epoch writes a checkpoint that resumes to the
//! bytes of an uninterrupted run; a full disk (a file-size limit) names the file, leaves no
//! temporary behind, and the job resumes once there is room; every file of a run has the
//! same permissions.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use mpn_train::metrics::read_metrics;
use mpn_train::run::{read_json, TrainerState};

use crate::xtask;

/// The exit status `xtask` documents for a job stopped by SIGTERM/SIGINT.
const EXIT_INTERRUPTED: i32 = 75;

fn tiny_data(dir: &Path) {
    let out = xtask()
        .args(["gen-data", "--preset", "tiny", "--quiet", "--out"])
        .arg(dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
}

fn train_cmd(data: &Path, run: &Path, epochs: usize) -> Command {
    let mut c = xtask();
    c.args(["train", "--preset", "tiny", "--quiet", "--data"])
        .arg(data)
        .arg("--out")
        .arg(run)
        .args(["--epochs", &epochs.to_string()]);
    c
}

fn wait_for_epoch(run: &Path, epoch: usize) {
    let start = Instant::now();
    loop {
        if read_json::<TrainerState>(&run.join("state.json")).is_ok_and(|s| s.epoch >= epoch) {
            return;
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "training made no progress"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(files(&p));
        } else {
            out.push(p);
        }
    }
    out.sort();
    out
}

fn no_temporaries(dir: &Path) {
    let temps: Vec<PathBuf> = files(dir)
        .into_iter()
        .filter(|p| p.to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(temps.is_empty(), "temporary files left behind: {temps:?}");
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_second_writer_is_refused_while_the_first_finishes() {
    let tmp = tempfile::tempdir().unwrap();
    let (data, run) = (tmp.path().join("data"), tmp.path().join("run"));
    tiny_data(&data);
    let epochs = 30;
    let first = train_cmd(&data, &run, epochs)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_epoch(&run, 1);
    let second = train_cmd(&data, &run, epochs)
        .arg("--resume")
        .output()
        .unwrap();
    assert!(!second.status.success(), "the second writer ran");
    let msg = stderr(&second);
    assert!(
        msg.contains(&run.display().to_string()) && msg.contains(&format!("pid {}", first.id())),
        "the refusal names the directory and the holder: {msg}"
    );
    let done = first.wait_with_output().unwrap();
    assert!(done.status.success(), "{}", stderr(&done));
    let epochs_seen: Vec<usize> = read_metrics(&run.join("metrics.jsonl"))
        .unwrap()
        .iter()
        .map(|m| m.epoch)
        .collect();
    assert_eq!(epochs_seen, (1..=epochs).collect::<Vec<_>>());
}

#[test]
fn sigterm_mid_epoch_resumes_to_the_bytes_of_an_uninterrupted_run() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    tiny_data(&data);
    let epochs = 40;
    let whole = tmp.path().join("whole");
    let st = train_cmd(&data, &whole, epochs).output().unwrap();
    assert!(st.status.success(), "{}", stderr(&st));

    let run = tmp.path().join("run");
    let child = train_cmd(&data, &run, epochs)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_epoch(&run, 2);
    let kill = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(EXIT_INTERRUPTED),
        "stderr: {}",
        stderr(&out)
    );
    let msg = stderr(&out);
    assert!(
        msg.contains("interrupted at epoch") && msg.contains("--resume"),
        "one line saying how to continue: {msg}"
    );
    let state: TrainerState = read_json(&run.join("state.json")).unwrap();
    let progress = state.in_epoch.clone().expect("a mid-epoch checkpoint");
    assert!(progress.batches > 0);
    no_temporaries(&run);

    let resumed = train_cmd(&data, &run, epochs)
        .arg("--resume")
        .output()
        .unwrap();
    assert!(resumed.status.success(), "{}", stderr(&resumed));
    for f in [
        "model.safetensors",
        "optimizer.safetensors",
        "best/model.safetensors",
    ] {
        assert!(
            std::fs::read(whole.join(f)).unwrap() == std::fs::read(run.join(f)).unwrap(),
            "{f} differs from the uninterrupted run"
        );
    }
    let (a, b) = (
        read_metrics(&whole.join("metrics.jsonl")).unwrap(),
        read_metrics(&run.join("metrics.jsonl")).unwrap(),
    );
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(
            (x.epoch, x.step, x.train_loss, x.val_loss),
            (y.epoch, y.step, y.train_loss, y.val_loss)
        );
    }
    // Every file a run writes gets the same permissions (the umask's, 0644 by default).
    let modes: std::collections::BTreeSet<u32> = files(&run)
        .iter()
        .map(|p| std::fs::metadata(p).unwrap().permissions().mode() & 0o777)
        .collect();
    assert_eq!(modes.len(), 1, "permissions differ: {modes:?}");
}

/// Runs `xtask args…` with files limited to `limit_kb` KiB (what a full disk does to the
/// next write: it fails), ignoring the SIGXFSZ the kernel sends so the write returns an
/// error instead of killing the process.
fn with_file_size_limit(limit_kb: u64, args: &[&str], paths: &[&Path]) -> Output {
    let mut c = Command::new("bash");
    c.arg("-c")
        .arg(format!(
            "trap '' XFSZ; ulimit -f {}; exec \"$@\"",
            limit_kb * 2
        ))
        .arg("limited")
        .arg(env!("CARGO_BIN_EXE_xtask"))
        .args(args)
        .args(paths)
        .env("RAYON_NUM_THREADS", "2");
    c.output().unwrap()
}

#[test]
fn a_full_disk_names_the_file_leaves_no_temporary_and_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let out = with_file_size_limit(
        64,
        &["gen-data", "--preset", "tiny", "--quiet", "--out"],
        &[&data],
    );
    assert!(!out.status.success(), "generation cannot fit");
    let msg = stderr(&out);
    assert!(
        msg.contains("shard-00000.safetensors"),
        "names the file: {msg}"
    );
    no_temporaries(&data);
    tiny_data(&data);
    let fresh = tmp.path().join("fresh");
    tiny_data(&fresh);
    for f in files(&fresh) {
        let name = f.file_name().unwrap();
        if name == ".lock" {
            continue;
        }
        assert!(
            std::fs::read(&f).unwrap() == std::fs::read(data.join(name)).unwrap(),
            "{name:?} differs after resuming"
        );
    }

    // Training: the weights (hundreds of KiB) do not fit, the small JSON files do.
    let run = tmp.path().join("run");
    let out = with_file_size_limit(
        64,
        &[
            "train", "--preset", "tiny", "--quiet", "--epochs", "2", "--data",
        ],
        &[&data, Path::new("--out"), &run],
    );
    assert!(!out.status.success());
    let msg = stderr(&out);
    assert!(msg.contains("model.safetensors"), "names the file: {msg}");
    no_temporaries(&run);
    let resumed = train_cmd(&data, &run, 2).arg("--resume").output().unwrap();
    assert!(resumed.status.success(), "{}", stderr(&resumed));
    assert_eq!(read_metrics(&run.join("metrics.jsonl")).unwrap().len(), 2);
}
