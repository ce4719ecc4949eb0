//! Batched, differentiable discrete DMPs (placeholder, filled by the DMP work).
