//! Whole-file inference against the original `predict.py` output (`pred_normalised.npy`), from the
//! stored MFCCs, with the chunk loop of spec §8; and the predicted tail.

mod common;

use candle_core::Device;
use common::{CASES, max_abs_diff, npy, parity};
use model::{AVERAGE_POSE, ChunkWords, Generator, Hparams, ModelKind, Tail, Weights};

/// spec §1/§2: the silence frame = [ln(f64::EPSILON), 0 × 25].
fn silence() -> [f64; 26] {
    let mut s = [0.0; 26];
    s[0] = f64::EPSILON.ln();
    s
}

/// Context windows (N, 61, 26) of an (N, 26) MFCC matrix: 30 silence frames each side, stride 1.
fn context_windows(mfcc: &[f64], n: usize) -> Vec<f32> {
    let sil = silence();
    let frame = |k: isize| -> &[f64] {
        if k < 0 || k >= n as isize {
            &sil
        } else {
            &mfcc[k as usize * 26..(k as usize + 1) * 26]
        }
    };
    let mut out = Vec::with_capacity(n * 61 * 26);
    for i in 0..n as isize {
        for j in -30..=30 {
            out.extend(frame(i + j).iter().map(|&v| v as f32));
        }
    }
    out
}

fn load(case: &str, file: &str) -> Generator {
    let weights = Weights::load(&parity(case, file)).unwrap();
    let kind = ModelKind::infer(&weights).unwrap();
    Generator::from_weights(
        &Hparams::from_weights(kind, &weights),
        &weights,
        &Device::Cpu,
    )
    .unwrap()
}

fn words(case: &str) -> Option<ChunkWords> {
    let path = parity(case, "words_per_chunk.json");
    let text = std::fs::read_to_string(&path).ok()?;
    Some(if case == "context_seq2seq" {
        ChunkWords::PerFrame(serde_json::from_str(&text).unwrap())
    } else {
        ChunkWords::PerChunk(serde_json::from_str(&text).unwrap())
    })
}

fn windows(case: &str) -> (Vec<f32>, usize) {
    let (shape, mfcc) = npy(&parity(case, "mfcc20.npy"));
    (context_windows(&mfcc, shape[0]), shape[0])
}

#[test]
fn predictions_match_the_original_predict_py_for_both_weight_formats() {
    for case in CASES {
        let (w, n) = windows(case);
        let (shape, golden) = npy(&parity(case, "pred_normalised.npy"));
        for file in ["state_dict.safetensors", "checkpoint.ckpt"] {
            let prediction = load(case, file)
                .predict(&w, words(case).as_ref(), Tail::Drop)
                .unwrap();
            assert_eq!(prediction.frames, shape[0], "{case}: frames (n = {n})");
            let ours: Vec<f64> = prediction.poses.iter().map(|&v| f64::from(v)).collect();
            let err = max_abs_diff(&ours, &golden);
            eprintln!("{case}/{file}: pred_normalised max abs error {err:e}");
            assert!(
                err <= 1e-4,
                "{case}/{file}: pred_normalised differs by {err:e}"
            );
        }
    }
}

#[test]
fn predicting_the_tail_keeps_every_frame_of_the_original_and_covers_all_frames() {
    for case in CASES {
        let generator = load(case, "state_dict.safetensors");
        let (w, n) = windows(case);
        let mut with_tail = words(case);
        match &mut with_tail {
            Some(ChunkWords::PerFrame(c)) => {
                let last = c.last().unwrap().clone();
                c.push(last);
            }
            Some(ChunkWords::PerChunk(c)) => c.push(vec![]),
            None => {}
        }
        let dropped = generator
            .predict(&w, words(case).as_ref(), Tail::Drop)
            .unwrap();
        let full = generator
            .predict(&w, with_tail.as_ref(), Tail::Predict)
            .unwrap();
        assert_eq!((dropped.frames, full.frames), (80, n), "{case}");
        assert_eq!(
            &full.poses[..80 * 45],
            &dropped.poses[..],
            "{case}: original frames changed"
        );
        assert!(full.poses.iter().all(|v| v.is_finite()), "{case}");
        // the tail is a continuation, not a copy of the previous chunk
        assert_ne!(
            &full.poses[80 * 45..],
            &dropped.poses[60 * 45..65 * 45],
            "{case}"
        );
    }
}

#[test]
fn the_first_previous_poses_are_the_original_average_pose() {
    let (_, p) = npy(&parity("context_seq2seq", "chunk0_p.npy"));
    let ours: Vec<f64> = AVERAGE_POSE
        .repeat(10)
        .iter()
        .map(|&v| f64::from(v as f32))
        .collect();
    assert_eq!(max_abs_diff(&ours, &p), 0.0);
}

#[test]
fn bad_inputs_are_reported_not_panicked_on() {
    let generator = load("context_seq2seq", "state_dict.safetensors");
    let (w, _) = windows("context_seq2seq");
    let err = generator
        .predict(&w[..100], words("context_seq2seq").as_ref(), Tail::Drop)
        .unwrap_err();
    assert!(
        err.to_string()
            .contains("not a whole number of 61×26 context windows"),
        "{err}"
    );
    let err = generator.predict(&w, None, Tail::Drop).unwrap_err();
    assert!(err.to_string().contains("needs word ids"), "{err}");
    let err = generator
        .predict(&w, words("context_seq2seq").as_ref(), Tail::Predict)
        .unwrap_err();
    assert!(
        err.to_string()
            .contains("word ids for 4 chunks given, 85 frames need 5"),
        "{err}"
    );
    let mut bad = words("context_seq2seq").unwrap();
    if let ChunkWords::PerFrame(c) = &mut bad {
        c[2][3][0] = 64;
    }
    let err = generator.predict(&w, Some(&bad), Tail::Drop).unwrap_err();
    assert!(
        err.to_string()
            .contains("chunk 2: word id 64 is outside the vocabulary of 64"),
        "{err}"
    );
    let empty = generator
        .predict(&[], Some(&ChunkWords::PerFrame(vec![])), Tail::Predict)
        .unwrap();
    assert_eq!(empty.frames, 0);
}

#[test]
fn every_kind_predicts_with_random_weights_and_keeps_the_original_frames_when_predicting_the_tail()
{
    let frames = 45;
    let x: Vec<f32> = (0..frames * 61 * 26)
        .map(|i| ((i * 37 % 101) as f32) / 10.0 - 5.0)
        .collect();
    for kind in ModelKind::ALL {
        let hp = Hparams {
            kind,
            vocab_size: if kind.uses_words() { 30 } else { 0 },
            predicted_poses: 20,
            previous_poses: 10,
        };
        let weights = Generator::random_weights(&hp, 3).unwrap();
        let generator = Generator::from_weights(&hp, &weights, &Device::Cpu).unwrap();
        let words = match kind {
            ModelKind::Context => Some(ChunkWords::PerFrame(vec![
                vec![vec![2, 5, 0]; 20],
                vec![vec![7]; 20],
                vec![vec![1, 0]; 20],
            ])),
            ModelKind::Words | ModelKind::WordsContext => Some(ChunkWords::PerChunk(vec![
                vec![3, 4],
                vec![],
                vec![9, 8, 7, 6],
            ])),
            _ => None,
        };
        let dropped = generator.predict(&x, words.as_ref(), Tail::Drop).unwrap();
        let full = generator
            .predict(&x, words.as_ref(), Tail::Predict)
            .unwrap();
        assert_eq!((dropped.frames, full.frames), (40, 45), "{kind}");
        assert_eq!(&full.poses[..40 * 45], &dropped.poses[..], "{kind}");
        assert!(full.poses.iter().all(|v| v.is_finite()), "{kind}");
    }
}
