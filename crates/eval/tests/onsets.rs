//! The onset detector against librosa 0.11 (`onset_detect(sr=16000, hop_length=512)`) on a 4-s
//! speech-like recording (see `fixtures/onsets/make_golden.py`). The detectors differ on purpose in
//! one respect (dB power spectrum instead of 128 mel bands), so most frames must agree exactly and
//! every one within a frame.

use std::path::Path;

use serde_json::Value;

#[test]
fn onsets_agree_with_librosa_within_one_frame() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/onsets");
    let golden: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("librosa_onsets.json")).unwrap())
            .unwrap();
    let want: Vec<i64> = golden["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_i64().unwrap())
        .collect();
    let (samples, sr) = eval::beat::read_wav(&dir.join("speechlike.wav")).unwrap();
    assert_eq!(sr, 16000);
    let got: Vec<i64> = eval::beat::onset_times(&samples, sr)
        .iter()
        .map(|t| (t * 16000.0 / 512.0).round() as i64)
        .collect();
    let near = |a: &[i64], b: &[i64], d: i64| {
        a.iter()
            .filter(|x| b.iter().any(|y| (*x - y).abs() <= d))
            .count()
    };
    assert_eq!(
        near(&want, &got, 1),
        want.len(),
        "librosa {want:?}, ours {got:?}"
    );
    assert_eq!(
        near(&got, &want, 1),
        got.len(),
        "librosa {want:?}, ours {got:?}"
    );
    assert!(
        near(&want, &got, 0) * 10 >= want.len() * 8,
        "librosa {want:?}, ours {got:?}"
    );
}
