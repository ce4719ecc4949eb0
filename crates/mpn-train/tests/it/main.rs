//! Integration tests of the public `mpn-train` API.
mod dataset;
mod eval;
mod fuzz_regressions;
mod instruct;
mod optim;
mod train;
