//! Integration tests of mpn-sim (one binary, one module per area).

mod camera;
mod demo;
mod golden;
mod hostile;
mod kinematics;
mod scenes;
mod solvable;
mod world;
