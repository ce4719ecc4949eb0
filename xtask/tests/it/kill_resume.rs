//! Crash safety of `cargo xtask train`: SIGKILL mid-run, every file in the run directory is
//! absent or valid, and `--resume` finishes with a loadable checkpoint whose step count
//! continues the killed run.

use std::path::Path;
use std::time::{Duration, Instant};

use mpn_train::checkpoint::MpnPolicy;
use mpn_train::metrics::read_metrics;
use mpn_train::run::{read_json, TrainerState};
use mpn_train::RunConfig;

use crate::xtask;

fn check_run_dir(run: &Path) -> Option<TrainerState> {
    let state_path = run.join("state.json");
    if run.join("config.json").exists() {
        read_json::<RunConfig>(&run.join("config.json")).expect("config.json is valid");
    }
    if run.join("metrics.jsonl").exists() {
        read_metrics(&run.join("metrics.jsonl")).expect("metrics.jsonl is valid");
    }
    if !state_path.exists() {
        return None;
    }
    let state: TrainerState = read_json(&state_path).expect("state.json is valid");
    MpnPolicy::load(run).expect("model.safetensors + config.json load");
    Some(state)
}

#[test]
fn sigkill_mid_epoch_then_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let run = tmp.path().join("run");
    let st = xtask()
        .args([
            "gen-data",
            "--preset",
            "tiny",
            "--episodes",
            "24",
            "--validation",
            "4",
            "--quiet",
            "--out",
        ])
        .arg(&data)
        .status()
        .unwrap();
    assert!(st.success());
    let mut child = xtask()
        .args([
            "train", "--preset", "tiny", "--epochs", "1000", "--quiet", "--data",
        ])
        .arg(&data)
        .arg("--out")
        .arg(&run)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait for two finished epochs, then kill at an arbitrary point of a later one.
    let start = Instant::now();
    loop {
        if let Ok(s) = read_json::<TrainerState>(&run.join("state.json")) {
            if s.epoch >= 2 {
                break;
            }
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "training made no progress"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(137));
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();

    let killed = check_run_dir(&run).expect("a checkpoint survived the kill");
    assert!(killed.epoch >= 2);
    let target_epochs = killed.epoch + 2;
    let out = xtask()
        .args(["train", "--preset", "tiny", "--resume", "--quiet", "--data"])
        .arg(&data)
        .arg("--out")
        .arg(&run)
        .args(["--epochs", &target_epochs.to_string()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "resume failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let done = check_run_dir(&run).expect("a checkpoint after the resume");
    assert_eq!(done.epoch, target_epochs);
    let steps_per_epoch = killed.step / killed.epoch as u64;
    assert_eq!(
        done.step,
        killed.step + 2 * steps_per_epoch,
        "the step count continues the killed run"
    );
    assert_eq!(
        read_metrics(&run.join("metrics.jsonl")).unwrap().len(),
        target_epochs
    );
}
