//! Integration tests of the `cargo xtask` binary: crash safety, preemption, exclusive
//! directories, full disks and the command line's papercuts, each against the real binary.

use std::process::Command;

mod cli;
mod kill_resume;
mod preemption;
mod shard;

/// The built `xtask` binary, on two threads.
pub fn xtask() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_xtask"));
    c.env("RAYON_NUM_THREADS", "2");
    c
}
