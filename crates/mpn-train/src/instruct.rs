//! Task-specific instruction generator (filled by the dataset work).
