//! The shared synthetic input stream (in progress).
#![no_std]
