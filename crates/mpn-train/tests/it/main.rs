//! Integration tests of the public `mpn-train` API.
mod optim;
mod dataset;
mod instruct;
mod eval;
mod train;
