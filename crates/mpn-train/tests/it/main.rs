//! Integration tests of the public `mpn-train` API.
mod language;
mod optim;
mod train;
