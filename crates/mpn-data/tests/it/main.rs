//! Integration tests of the public `mpn-data` API.
mod dataset;
mod fuzz_regressions;
mod instruct;
