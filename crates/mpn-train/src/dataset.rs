//! Dataset generation and reading (filled by the dataset work).
