//! Integration tests of the public `mpn-eval` API.
mod eval;
mod figures;
