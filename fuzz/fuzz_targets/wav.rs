//! Fuzz target `wav`: [`read_wav`] of fuzz/readers.rs on arbitrary bytes.
#![no_main]
include!("../readers.rs");

libfuzzer_sys::fuzz_target!(|data: &[u8]| read_wav(data));
