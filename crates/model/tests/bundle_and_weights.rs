//! Model bundles (save → load round trip, conversion) and the weight-loading errors, by message.

mod common;

use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use common::parity;
use model::{
    ConvertOptions, Generator, Hparams, ModelBundle, ModelKind, Normalisation, Tail, Weights,
};

fn glove_words() -> Vec<String> {
    std::fs::read_to_string(parity("context_seq2seq", "glove_tiny.txt"))
        .unwrap()
        .lines()
        .map(|l| l.split_whitespace().next().unwrap().to_string())
        .collect()
}

fn convert(case: &str, vocabulary: Option<Vec<String>>) -> model::Result<ModelBundle> {
    ModelBundle::convert(ConvertOptions {
        checkpoint: &parity(case, "checkpoint.ckpt"),
        mean_pose: &parity(case, "mean_pose.npz"),
        kind: None,
        vocabulary,
        training_sample_rate: Some(48_000),
        skeleton_template: Some("HIERARCHY\nROOT Hips\n".into()),
        converted_by: "test".into(),
    })
}

/// Write `tensors` to a safetensors file in `dir` and return its path.
fn write_weights(dir: &Path, tensors: &std::collections::HashMap<String, Tensor>) -> PathBuf {
    let path = dir.join("w.safetensors");
    candle_core::safetensors::save(tensors, &path).unwrap();
    path
}

fn build(path: &Path, kind: ModelKind) -> model::Result<Generator> {
    let weights = Weights::load(path)?;
    Generator::from_weights(
        &Hparams::from_weights(kind, &weights),
        &weights,
        &Device::Cpu,
    )
}

#[test]
fn a_bundle_round_trips_with_weights_normalisation_and_metadata() {
    let dir = tempfile::tempdir().unwrap();
    for (case, vocab) in [
        ("context_seq2seq", Some(glove_words())),
        ("seq2seq_audio", None),
        ("words_seq2seq", Some(glove_words())),
    ] {
        let bundle = convert(case, vocab.clone()).unwrap();
        let path = dir.path().join(format!("{case}.safetensors"));
        bundle.save(&path).unwrap();
        let loaded = ModelBundle::load(&path).unwrap();
        assert_eq!(loaded.info, bundle.info, "{case}");
        assert_eq!(loaded.vocabulary, vocab, "{case}");
        assert_eq!(
            loaded.skeleton_template.as_deref(),
            Some("HIERARCHY\nROOT Hips\n")
        );
        assert_eq!(
            loaded.normalisation,
            model::read_mean_pose(&parity(case, "mean_pose.npz")).unwrap()
        );
        assert_eq!(loaded.info.training_sample_rate, Some(48_000));
        assert_eq!(loaded.info.fps, 20);
        assert_eq!(
            loaded.weights.tensors.len(),
            bundle.weights.tensors.len(),
            "{case}"
        );
        for (name, t) in &bundle.weights.tensors {
            let u = &loaded.weights.tensors[name];
            assert_eq!(u.dims(), t.dims(), "{case}: {name}");
            let diff = (t.to_dtype(DType::F64).unwrap() - u.to_dtype(DType::F64).unwrap())
                .unwrap()
                .abs()
                .unwrap();
            assert_eq!(
                diff.flatten_all()
                    .unwrap()
                    .max(0)
                    .unwrap()
                    .to_scalar::<f64>()
                    .unwrap(),
                0.0,
                "{case}: {name}"
            );
        }
        // the loaded generator predicts exactly as the one built from the checkpoint
        let windows = vec![0.5f32; 20 * 61 * 26];
        let words = match loaded.info.hparams.kind {
            ModelKind::Context => Some(model::ChunkWords::PerFrame(vec![vec![vec![2, 3]; 20]])),
            ModelKind::WordsContext => Some(model::ChunkWords::PerChunk(vec![vec![4, 5, 6]])),
            _ => None,
        };
        let a = bundle
            .generator(&Device::Cpu)
            .unwrap()
            .predict(&windows, words.as_ref(), Tail::Drop)
            .unwrap();
        let b = loaded
            .generator(&Device::Cpu)
            .unwrap()
            .predict(&windows, words.as_ref(), Tail::Drop)
            .unwrap();
        assert_eq!(a, b, "{case}");
    }
}

#[test]
fn a_text_model_needs_its_vocabulary_and_it_must_fit_the_embedding() {
    let err = convert("context_seq2seq", None).unwrap_err().to_string();
    assert!(
        err.contains("a context model needs its vocabulary: pass the GloVe file"),
        "{err}"
    );
    let mut short = glove_words();
    short.pop();
    let err = convert("context_seq2seq", Some(short))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(
            "the vocabulary has 61 words (+ <PAD>, <UNK>), but the embedding table has 64 rows"
        ),
        "{err}"
    );
}

#[test]
fn a_missing_tensor_is_named_with_its_expected_shape() {
    let dir = tempfile::tempdir().unwrap();
    let mut t = Weights::load(&parity("seq2seq_audio", "state_dict.safetensors"))
        .unwrap()
        .tensors;
    t.remove("decoder.attention.enc_to_dec.weight");
    let err = build(&write_weights(dir.path(), &t), ModelKind::Seq2Seq)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("w.safetensors: weights do not fit a seq2seq model"),
        "{err}"
    );
    assert!(
        err.contains(
            "missing tensor `decoder.attention.enc_to_dec.weight` (expected shape [150, 300])"
        ),
        "{err}"
    );
}

#[test]
fn an_unexpected_tensor_is_named_with_its_shape() {
    let dir = tempfile::tempdir().unwrap();
    let mut t = Weights::load(&parity("seq2seq_audio", "state_dict.safetensors"))
        .unwrap()
        .tensors;
    t.insert(
        "encoder.extra.weight".into(),
        Tensor::zeros((3, 4), DType::F32, &Device::Cpu).unwrap(),
    );
    let err = build(&write_weights(dir.path(), &t), ModelKind::Seq2Seq)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("unexpected tensor `encoder.extra.weight` (found shape [3, 4])"),
        "{err}"
    );
}

#[test]
fn a_mis_shaped_tensor_is_named_with_expected_and_found_shape() {
    let dir = tempfile::tempdir().unwrap();
    let mut t = Weights::load(&parity("context_seq2seq", "state_dict.safetensors"))
        .unwrap()
        .tensors;
    t.insert(
        "encoder.context_highway.1.batch_norm.running_var".into(),
        Tensor::ones(60, DType::F32, &Device::Cpu).unwrap(),
    );
    let err = build(&write_weights(dir.path(), &t), ModelKind::Context)
        .unwrap_err()
        .to_string();
    assert!(err.contains("tensor `encoder.context_highway.1.batch_norm.running_var` has shape [60], expected [61]"), "{err}");
}

#[test]
fn weights_of_another_kind_list_every_problem() {
    let weights = Weights::load(&parity("seq2seq_audio", "state_dict.safetensors")).unwrap();
    let hp = Hparams {
        kind: ModelKind::WordsContext,
        vocab_size: 62,
        predicted_poses: 20,
        previous_poses: 10,
    };
    let err = Generator::from_weights(&hp, &weights, &Device::Cpu)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("missing tensor `word_embedder.weight` (expected shape [62, 100])"),
        "{err}"
    );
    assert!(
        err.contains("missing tensor `encoder.context_gru.weight_ih_l0` (expected shape [78, 26])"),
        "{err}"
    );
    assert!(
        err.contains("missing tensor `encoder.rnn.weight_ih_l1` (expected shape [450, 300])"),
        "{err}"
    );
    assert!(
        err.contains("tensor `decoder.linear.weight` has shape [45, 300], expected [45, 450]"),
        "{err}"
    );
}

#[test]
fn a_legacy_torch_checkpoint_is_refused_with_the_resave_command() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("old.ckpt");
    // torch < 1.6: a bare pickle stream starting with the protocol-2 opcode
    std::fs::write(
        &path,
        [0x80, 0x02, 0x8a, 0x0a, 0x6c, 0xfc, 0x9c, 0x46, 0xf9, 0x20],
    )
    .unwrap();
    let err = Weights::load(&path).unwrap_err().to_string();
    assert!(
        err.contains("legacy (torch < 1.6, non-zip) checkpoint"),
        "{err}"
    );
    assert!(err.contains("torch.save(torch.load("), "{err}");
    assert!(err.contains("old.ckpt"), "{err}");
}

#[test]
fn a_file_that_is_no_weights_file_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notes.txt");
    std::fs::write(&path, "hello world, not tensors").unwrap();
    let err = Weights::load(&path).unwrap_err().to_string();
    assert!(
        err.contains("notes.txt: not a safetensors file nor a PyTorch (zip) checkpoint"),
        "{err}"
    );
    let err = Weights::load(&dir.path().join("absent.ckpt"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("absent.ckpt"), "{err}");
}

#[test]
fn an_unknown_tensor_set_asks_for_the_kind() {
    let dir = tempfile::tempdir().unwrap();
    let mut t = std::collections::HashMap::new();
    t.insert(
        "foo.weight".to_string(),
        Tensor::zeros(2, DType::F32, &Device::Cpu).unwrap(),
    );
    let weights = Weights::load(&write_weights(dir.path(), &t)).unwrap();
    let err = ModelKind::infer(&weights).unwrap_err().to_string();
    assert!(
        err.contains("cannot tell the model kind from the tensor names")
            && err.contains("pass --kind"),
        "{err}"
    );
}

#[test]
fn a_plain_safetensors_file_is_not_taken_for_a_bundle() {
    let err = ModelBundle::load(&parity("seq2seq_audio", "state_dict.safetensors"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("not a gesturegen model bundle") && err.contains("gesturegen convert"),
        "{err}"
    );
}

#[test]
fn mean_pose_npz_is_read_and_denormalises_as_the_original() {
    let n = model::read_mean_pose(&parity("seq2seq_audio", "mean_pose.npz")).unwrap();
    assert_eq!(n.mean_pose[4], -1.30582738e+00);
    let mut y = vec![0.5f64; 45];
    n.denormalise(&mut y).unwrap();
    assert!((y[4] - (0.5 * (n.max_val[4] + 1e-8) + n.mean_pose[4])).abs() < 1e-15);
    let err = model::read_mean_pose(&parity("seq2seq_audio", "mfcc20.npy"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("mfcc20.npy: not an .npz archive"), "{err}");
    // statistics of another motion representation: not the 45 features of the models
    let dir = tempfile::tempdir().unwrap();
    let short = dir.path().join("short.npz");
    let three = Normalisation {
        max_val: vec![1.0; 3],
        mean_pose: vec![0.0; 3],
    };
    std::fs::write(&short, three.to_npz_bytes().unwrap()).unwrap();
    let err = model::read_mean_pose(&short).unwrap_err().to_string();
    assert!(
        err.contains("short.npz") && err.contains("3 values, expected 45"),
        "{err}"
    );
}

#[test]
fn a_text_model_without_its_embedding_table_says_which_table() {
    let dir = tempfile::tempdir().unwrap();
    let mut t = Weights::load(&parity("context_seq2seq", "state_dict.safetensors"))
        .unwrap()
        .tensors;
    t.remove("embedder.weight");
    let err = build(&write_weights(dir.path(), &t), ModelKind::Context)
        .unwrap_err()
        .to_string();
    assert!(err.contains("missing tensor `embedder.weight` (the [vocabulary size, 100] embedding table of a context model)"), "{err}");
}
