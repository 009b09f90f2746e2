//! Fuzz target `checkpoint`: [`read_checkpoint`] of fuzz/readers.rs on arbitrary bytes.
#![no_main]
include!("../readers.rs");

libfuzzer_sys::fuzz_target!(|data: &[u8]| read_checkpoint(data));
