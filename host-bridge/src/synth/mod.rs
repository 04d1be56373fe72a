//! Synthetic D405-like mouth scenes with ground truth.
