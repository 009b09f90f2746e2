//! Fuzz target `bvh`: [`read_bvh`] of fuzz/readers.rs on arbitrary bytes.
#![no_main]
include!("../readers.rs");

libfuzzer_sys::fuzz_target!(|data: &[u8]| read_bvh(data));
