//! Integration tests of mpn-sim.
