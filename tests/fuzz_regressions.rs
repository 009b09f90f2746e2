//! Every input the fuzzers found a problem with (`tests/fixtures/regressions/<target>/`, see its
//! SOURCES.md) goes through the same reader calls as the fuzz target (`fuzz/readers.rs`), in a
//! process whose address space is limited to 1 GiB, so that an allocation sized by a file's header
//! instead of its contents aborts this test instead of passing unnoticed. One test per binary: the
//! limit applies to the whole process.

include!("../fuzz/readers.rs");

/// A reader of fuzz/readers.rs.
type Reader = fn(&[u8]);

#[test]
fn every_fuzz_regression_input_is_read_or_refused_in_bounded_memory() {
    #[cfg(unix)]
    {
        let limit = libc::rlimit {
            rlim_cur: 1 << 30,
            rlim_max: libc::RLIM_INFINITY,
        };
        // SAFETY: setrlimit reads the struct it is given.
        assert_eq!(unsafe { libc::setrlimit(libc::RLIMIT_AS, &limit) }, 0);
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/regressions");
    let readers: [(&str, Reader); 7] = [
        ("bvh", read_bvh),
        ("wav", read_wav),
        ("transcript", read_transcript),
        ("glove", read_glove),
        ("bundle", read_bundle),
        ("checkpoint", read_checkpoint),
        ("npz", read_npz),
    ];
    let mut n = 0;
    for (target, read) in readers {
        let Ok(dir) = std::fs::read_dir(root.join(target)) else {
            continue;
        };
        for entry in dir.flatten() {
            let bytes = std::fs::read(entry.path()).unwrap();
            let path = entry.path();
            let result = std::panic::catch_unwind(|| read(&bytes));
            assert!(
                result.is_ok(),
                "{}: the {target} reader panicked",
                path.display()
            );
            n += 1;
        }
    }
    assert!(n > 0, "no regression inputs found under {}", root.display());
}
