//! Progress reporting and cooperative interruption without a terminal type in the library
//! API: long jobs (data generation, evaluation, training) count their work through
//! [`Progress`] and ask it, at their safe points, whether to stop; the binary decides how
//! to show the counts and when to ask for a stop (e.g. on SIGTERM).

/// A sink for progress counts and the source of stop requests. Implementations must be
/// cheap and thread-safe: workers call [`Progress::inc`] from rayon threads.
pub trait Progress: Sync {
    /// The total amount of work (replaces any previous total).
    fn set_length(&self, _total: u64) {}
    /// `n` more units done.
    fn inc(&self, _n: u64) {}
    /// The position, for jobs that resume part-way.
    fn set_position(&self, _pos: u64) {}
    /// A short status message next to the counts.
    fn set_message(&self, _msg: String) {}
    /// A line printed above the progress display (or to stderr).
    fn println(&self, _line: &str) {}
    /// Whether the job should stop at its next safe point (after the current shard, batch
    /// or optimizer step), leaving everything it wrote complete and resumable.
    fn stop_requested(&self) -> bool {
        false
    }
}

/// Progress that shows nothing and never asks to stop.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoProgress;

impl Progress for NoProgress {}
