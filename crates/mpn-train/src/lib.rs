//! Training and evaluation: the MPN assembly, datasets, training loop and metrics.
