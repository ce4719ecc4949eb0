//! Cross-crate pipeline tests.
