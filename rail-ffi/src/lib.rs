//! C ABI for rail-core (in progress).
#![no_std]
