//! Every kind of bad input gives its own error naming the file and the problem.

use std::path::{Path, PathBuf};

use audio::{MfccExtractor, Wav};

fn english() -> Vec<u8> {
    std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/english_8k_mono.wav"))
        .unwrap()
}

/// A canonical 44-byte-header WAV with a 16-byte fmt chunk.
fn wav_bytes(tag: u16, channels: u16, rate: u32, bits: u16, data: &[u8]) -> Vec<u8> {
    let block = channels * bits / 8;
    let mut b = Vec::new();
    b.extend_from_slice(b"RIFF");
    b.extend_from_slice(&(36 + data.len() as u32).to_le_bytes());
    b.extend_from_slice(b"WAVEfmt ");
    b.extend_from_slice(&16u32.to_le_bytes());
    b.extend_from_slice(&tag.to_le_bytes());
    b.extend_from_slice(&channels.to_le_bytes());
    b.extend_from_slice(&rate.to_le_bytes());
    b.extend_from_slice(&(rate * u32::from(block)).to_le_bytes());
    b.extend_from_slice(&block.to_le_bytes());
    b.extend_from_slice(&bits.to_le_bytes());
    b.extend_from_slice(b"data");
    b.extend_from_slice(&(data.len() as u32).to_le_bytes());
    b.extend_from_slice(data);
    b
}

/// Write `bytes` to a temporary file and return the error message of reading it.
fn read_error(bytes: &[u8]) -> (String, PathBuf, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.wav");
    std::fs::write(&path, bytes).unwrap();
    let msg = Wav::read(&path).unwrap_err().to_string();
    (msg, path, dir)
}

fn assert_message(bytes: &[u8], expected: &str) {
    let (msg, path, _dir) = read_error(bytes);
    assert_eq!(msg, format!("{}: {expected}", path.display()));
}

#[test]
fn a_text_file_is_not_a_wav() {
    assert_message(
        b"hello, this is plain text and not audio",
        "not a WAV file (it does not start with a RIFF/WAVE header)",
    );
}

#[test]
fn an_empty_file_is_a_truncated_header() {
    assert_message(
        b"",
        "truncated header: the file ends after 0 bytes, before the audio data starts",
    );
}

#[test]
fn a_file_cut_inside_the_header_is_a_truncated_header() {
    assert_message(
        &english()[..30],
        "truncated header: the file ends after 30 bytes, before the audio data starts",
    );
}

#[test]
fn a_file_cut_inside_the_data_is_a_short_data_chunk() {
    // 44-byte header + 1000 data bytes = 500 of the 34 122 declared 16-bit mono frames.
    assert_message(
        &english()[..1044],
        "data chunk is shorter than its header says: 34122 sample frames declared, only 500 present",
    );
}

#[test]
fn an_empty_data_chunk_has_no_samples() {
    assert_message(
        &wav_bytes(1, 1, 16000, 16, &[]),
        "the file contains no audio samples",
    );
}

#[test]
fn a_nan_float_sample_is_rejected_with_its_position() {
    let mut data = Vec::new();
    for v in [0.5f32, 0.25, -0.5, f32::NAN, 0.0, 0.0] {
        data.extend_from_slice(&v.to_le_bytes());
    }
    assert_message(
        &wav_bytes(3, 2, 16000, 32, &data),
        "sample frame 1 (channel 1, at 0.000 s) is not a finite number: NaN",
    );
}

#[test]
fn an_infinite_float_sample_is_rejected() {
    let data: Vec<u8> = f32::INFINITY.to_le_bytes().to_vec();
    assert_message(
        &wav_bytes(3, 1, 16000, 32, &data),
        "sample frame 0 (channel 0, at 0.000 s) is not a finite number: inf",
    );
}

#[test]
fn a_law_is_an_unsupported_encoding() {
    assert_message(
        &wav_bytes(6, 1, 8000, 8, &[1, 2, 3]),
        "unsupported encoding: A-law (format tag 0x0006), 8-bit (supported: PCM integer 8/16/24/32-bit, IEEE float 32-bit)",
    );
}

#[test]
fn float64_is_an_unsupported_encoding() {
    assert_message(
        &wav_bytes(3, 1, 16000, 64, &[0; 16]),
        "unsupported encoding: IEEE float (format tag 0x0003), 64-bit (supported: PCM integer 8/16/24/32-bit, IEEE float 32-bit)",
    );
}

#[test]
fn a_sample_rate_below_8k_is_unsupported() {
    assert_message(
        &wav_bytes(1, 1, 4000, 16, &[0; 8]),
        "unsupported sample rate 4000 Hz (supported: 8000 to 192000 Hz)",
    );
}

#[test]
fn a_missing_file_is_reported_with_its_name() {
    let err = Wav::read("/nonexistent/speech.wav")
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("/nonexistent/speech.wav: cannot read the file:"),
        "{err}"
    );
}

#[test]
fn audio_shorter_than_one_feature_frame_gives_zero_frames() {
    // 4 samples at 8 kHz: one zero-padded 100-fps frame, no complete group of 5.
    let data: Vec<u8> = [100i16, -100, 50, 7]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tiny.wav");
    std::fs::write(&path, wav_bytes(1, 1, 8000, 16, &data)).unwrap();
    let wav = Wav::read(&path).unwrap();
    let f = MfccExtractor::new(wav.sample_rate)
        .unwrap()
        .features_20fps(&wav.samples);
    assert_eq!(f.frames, 0);
    assert!(f.data.is_empty());
}
