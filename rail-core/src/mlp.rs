//! Fixed-size MLP inference for a trained actor (filled in by the training work).
