//! Integration tests of the public `mpn-train` API.
mod language;
mod mc;
mod optim;
mod train;
