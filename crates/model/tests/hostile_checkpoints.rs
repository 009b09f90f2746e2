//! PyTorch checkpoints that must be refused before anything is built or allocated from them
//! (`tests/fixtures/hostile/`, written by its `make_hostile.py`), next to a valid one.

use std::path::{Path, PathBuf};

use model::Weights;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/hostile")
        .join(name)
}

fn refusal(name: &str) -> String {
    Weights::load(&fixture(name)).unwrap_err().to_string()
}

#[test]
fn a_valid_tiny_checkpoint_loads() {
    let w = Weights::load(&fixture("ok.ckpt")).unwrap();
    let t = &w.tensors["w"];
    assert_eq!(t.dims(), [2, 2]);
    assert_eq!(
        t.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        [1.0, 2.0, 3.0, 4.0]
    );
}

#[test]
fn a_global_outside_the_allow_list_is_named_and_refused() {
    let e = refusal("evil_global.ckpt");
    assert!(e.contains("evil_global.ckpt"), "{e}");
    assert!(e.contains("`posix.system`"), "{e}");
}

#[test]
fn a_tensor_larger_than_its_storage_is_refused_without_allocating_it() {
    // 10^12 float32 values (4 TB) declared over a 16-byte storage: refused, not an abort.
    let e = refusal("huge_tensor.ckpt");
    assert!(e.contains("needs more bytes than its storage"), "{e}");
}

#[test]
fn a_pickle_length_past_its_end_is_refused() {
    let e = refusal("huge_string.ckpt");
    assert!(e.contains("runs past the end of the pickle"), "{e}");
}

#[test]
fn the_parity_checkpoints_pass_the_checks() {
    for m in ["seq2seq_audio", "words_seq2seq", "context_seq2seq"] {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/parity")
            .join(m)
            .join("checkpoint.ckpt");
        let w = Weights::load(&p).unwrap_or_else(|e| panic!("{m}: {e}"));
        assert!(!w.tensors.is_empty());
    }
}
