//! What every subcommand shares: the workspace root, the worker-thread setting, the seed
//! parser, stdout that survives a closed pipe, and the progress bar (an `indicatif` bar
//! behind the libraries' `Progress` trait).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

use anyhow::Result;
use indicatif::{ProgressBar, ProgressState, ProgressStyle};
use mpn_data::Progress;

/// Exit status of a job stopped at a safe point by SIGTERM or SIGINT, with everything it
/// wrote complete and resumable (`EX_TEMPFAIL`: "try again").
pub const EXIT_INTERRUPTED: u8 = 75;

/// The flag SIGTERM and SIGINT set (handlers installed on first use). A second signal
/// while the job is still stopping exits at once with 128 + the signal number; every file
/// is still either its old or its new complete version (atomic renames).
pub fn stop_flag() -> Arc<AtomicBool> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
            // Order matters: the shutdown hook must see the flag as the previous signal
            // left it, so it is registered before the hook that sets it.
            let _ =
                signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, Arc::clone(&flag));
            let _ = signal_hook::flag::register(sig, Arc::clone(&flag));
        }
        flag
    })
    .clone()
}

/// The workspace root (default asset, data, checkpoint and run paths are relative to it).
pub fn workspace_root() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    root.canonicalize().unwrap_or(root)
}

/// Sets the worker-thread count for candle, gemm and rayon (call before any tensor work).
pub fn set_threads(threads: Option<usize>) -> Result<()> {
    if let Some(n) = threads {
        anyhow::ensure!(n > 0, "--threads must be at least 1");
        // candle and gemm read RAYON_NUM_THREADS; rayon's global pool is built from it too.
        std::env::set_var("RAYON_NUM_THREADS", n.to_string());
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global();
    }
    Ok(())
}

/// Makes candle's CPU matmuls run on one thread each (`gemm`'s threading threshold out of
/// reach). The model's parallel work then runs on candle's own pool alone (its element-wise
/// ops and mpn-vision's convolutions) instead of also on rayon's threads, which would share
/// the cores with candle's spinning pool workers. Results do not change: `gemm`'s sums do
/// not depend on its threading. Process-wide; `main` calls it once.
pub fn matmuls_on_one_thread() {
    gemm::set_threading_threshold(usize::MAX);
}

/// The value parser of every seed argument: a whole number 0…2^64−1. Declare the argument
/// with `allow_negative_numbers = true` too, so `--seed -1` reaches this parser instead of
/// being read as an unknown flag.
pub fn parse_seed(s: &str) -> std::result::Result<u64, String> {
    s.trim().parse::<u64>().map_err(|_| {
        format!(
            "`{s}` is not a seed: seeds are whole numbers 0…2^64−1 (0 to {})",
            u64::MAX
        )
    })
}

/// The value parser of `--shard I/N` (gen-data, eval): part I of N, 0 <= I < N.
pub fn parse_shard(s: &str) -> std::result::Result<(usize, usize), String> {
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| format!("`{s}`: expected I/N, e.g. 0/4"))?;
    let i: usize = i.trim().parse().map_err(|e| format!("`{s}`: I: {e}"))?;
    let n: usize = n.trim().parse().map_err(|e| format!("`{s}`: N: {e}"))?;
    if n == 0 || i >= n {
        return Err(format!("`{s}`: need 0 <= I < N"));
    }
    Ok((i, n))
}

/// Creates the folder `file` is about to be written into (the atomic write's temporary
/// file lives beside it), with an error naming `flag` and the folder.
pub fn create_parent(file: &Path, flag: &str) -> Result<()> {
    if let Some(parent) = file.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| {
            anyhow::anyhow!(
                "{flag} {}: cannot create the folder {}: {e}",
                file.display(),
                parent.display()
            )
        })?;
    }
    Ok(())
}

/// Prints `line` to stdout; a closed pipe (`… | head`) ends the process quietly with
/// status 0 instead of a panic, as command-line tools do.
pub fn print_line(line: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    if let Err(e) = writeln!(out, "{line}").and_then(|_| out.flush()) {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        eprintln!("cannot write to stdout: {e}");
        std::process::exit(1);
    }
}

/// A terminal progress bar counting `unit`s (or nothing with `quiet`) that asks the job
/// to stop once SIGTERM or SIGINT arrived. Its lines (`println`) go to stderr even when
/// stderr is not a terminal (a Slurm log), where the bar itself is not drawn; `quiet`
/// silences them too.
pub struct Bar(ProgressBar, Arc<AtomicBool>, bool);

impl Bar {
    /// A bar for `unit`s (e.g. "episodes", "steps"); hidden when `quiet`.
    pub fn new(quiet: bool, unit: &str) -> Bar {
        if quiet {
            return Bar(ProgressBar::hidden(), stop_flag(), true);
        }
        let template = format!(
            "{{elapsed_precise}} [{{bar:40}}] {{pos}}/{{len}} {unit} {{rate}} eta {{eta}} {{msg}}"
        );
        let style = ProgressStyle::with_template(&template)
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .with_key("rate", |s: &ProgressState, w: &mut dyn std::fmt::Write| {
                let _ = write!(w, "{}/s", rate(s.per_sec()));
            })
            .progress_chars("=> ");
        let bar = ProgressBar::new(0);
        bar.set_style(style);
        Bar(bar, stop_flag(), false)
    }

    /// Removes the bar from the terminal.
    pub fn finish(&self) {
        self.0.finish_and_clear();
    }
}

/// A rate with as many digits as it deserves: `1234`, `96.3`, `0.42`.
fn rate(per_sec: f64) -> String {
    if !per_sec.is_finite() {
        "-".into()
    } else if per_sec >= 100.0 {
        format!("{per_sec:.0}")
    } else if per_sec >= 1.0 {
        format!("{per_sec:.1}")
    } else {
        format!("{per_sec:.2}")
    }
}

impl Progress for Bar {
    fn set_length(&self, total: u64) {
        self.0.set_length(total);
    }
    fn inc(&self, n: u64) {
        self.0.inc(n);
    }
    fn set_position(&self, pos: u64) {
        self.0.set_position(pos);
    }
    fn set_message(&self, msg: String) {
        self.0.set_message(msg);
    }
    fn println(&self, line: &str) {
        if self.2 {
            return;
        }
        if self.0.is_hidden() {
            eprintln!("{line}");
        } else {
            self.0.println(line);
        }
    }
    fn stop_requested(&self) -> bool {
        self.1.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::{parse_seed, rate};

    #[test]
    fn seeds_are_u64() {
        assert_eq!(parse_seed("7"), Ok(7));
        assert_eq!(parse_seed("18446744073709551615"), Ok(u64::MAX));
        for bad in ["-1", "18446744073709551616", "1.5", "seven", ""] {
            let e = parse_seed(bad).unwrap_err();
            assert!(e.contains("0…2^64−1"), "{e}");
        }
    }

    #[test]
    fn rates_print_with_few_digits() {
        assert_eq!(rate(96.313_5), "96.3");
        assert_eq!(rate(1234.56), "1235");
        assert_eq!(rate(0.4234), "0.42");
        assert_eq!(rate(f64::NAN), "-");
    }
}
