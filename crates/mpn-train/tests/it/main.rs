//! Integration tests of the public `mpn-train` API.
mod dataset;
mod eval;
mod instruct;
mod optim;
mod train;
