//! Integration tests of the public `mpn-train` API.
mod optim;
mod train;
