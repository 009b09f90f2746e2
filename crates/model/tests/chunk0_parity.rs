//! Chunk 0 of each parity case, layer by layer, against the original PyTorch code's intermediates
//! (`chunk0_debug/*.npy`) and output, from the stored chunk inputs.

mod common;

use candle_core::Device;
use common::{CASES, ids, max_abs_diff, npy, parity, tensor, values};
use model::trace::Trace;
use model::{Generator, Hparams, ModelKind, Weights};

fn check_chunk0(case: &str, weights_file: &str) {
    let weights = Weights::load(&parity(case, weights_file)).unwrap();
    let kind = ModelKind::infer(&weights).unwrap();
    let generator = Generator::from_weights(
        &Hparams::from_weights(kind, &weights),
        &weights,
        &Device::Cpu,
    )
    .unwrap();
    let x = tensor(&parity(case, "chunk0_x.npy"));
    let p = tensor(&parity(case, "chunk0_p.npy"));
    let w_path = parity(case, "chunk0_w.npy");
    let w = w_path.exists().then(|| ids(&w_path));
    let mut trace = Trace::new();
    let out = generator
        .forward(&x, &p, w.as_ref(), Some(&mut trace))
        .unwrap();

    let debug_dir = parity(case, "chunk0_debug");
    let mut checked = 0;
    for entry in std::fs::read_dir(&debug_dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_stem().unwrap().to_str().unwrap().to_string();
        let (shape, golden) = npy(&path);
        let ours = trace
            .get(&name)
            .unwrap_or_else(|| panic!("{case}: no intermediate `{name}` recorded"));
        let err = max_abs_diff(&values(ours), &golden);
        assert!(
            err <= 1e-5,
            "{case}/{weights_file}: `{name}` {shape:?} differs by {err:e}"
        );
        checked += 1;
    }
    assert!(
        checked >= 7,
        "{case}: only {checked} intermediates compared"
    );
    let (_, golden) = npy(&parity(case, "chunk0_out.npy"));
    let err = max_abs_diff(&values(&out), &golden);
    assert!(
        err <= 1e-5,
        "{case}/{weights_file}: chunk0_out differs by {err:e}"
    );
}

#[test]
fn chunk0_intermediates_and_output_match_the_original_from_safetensors() {
    for case in CASES {
        check_chunk0(case, "state_dict.safetensors");
    }
}

#[test]
fn chunk0_output_matches_the_original_from_the_lightning_checkpoint() {
    for case in CASES {
        check_chunk0(case, "checkpoint.ckpt");
    }
}

#[test]
fn the_model_kind_is_inferred_from_the_tensor_names() {
    let expect = [
        ("context_seq2seq", ModelKind::Context),
        ("seq2seq_audio", ModelKind::Seq2Seq),
        ("words_seq2seq", ModelKind::WordsContext),
    ];
    for (case, kind) in expect {
        let weights = Weights::load(&parity(case, "state_dict.safetensors")).unwrap();
        assert_eq!(ModelKind::infer(&weights).unwrap(), kind, "{case}");
    }
}
