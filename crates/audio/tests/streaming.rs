//! The streaming extractor yields exactly the batch features, whatever the block sizes.

use audio::{FeatureFrame, MfccExtractor, StreamingExtractor};
use proptest::prelude::*;

fn signal(len: usize, seed: u64) -> Vec<f64> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..len)
        .map(|i| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let noise = ((s >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 2000.0;
            noise + 8000.0 * (i as f64 * 0.031).sin()
        })
        .collect()
}

fn stream(rate: u32, x: &[f64], blocks: &[usize]) -> (Vec<FeatureFrame>, usize) {
    let mut s = StreamingExtractor::new(rate).unwrap();
    let mut frames = Vec::new();
    let mut pos = 0;
    let mut b = 0;
    while pos < x.len() {
        let n = blocks[b % blocks.len()].min(x.len() - pos);
        let before = frames.len();
        let emitted = s.push(&x[pos..pos + n], &mut frames);
        assert_eq!(emitted, frames.len() - before);
        pos += n;
        b += 1;
    }
    let live = frames.len();
    s.finish(&mut frames);
    (frames, live)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn streaming_equals_batch_for_random_block_sizes(
        rate in prop::sample::select(vec![8000u32, 16000, 22050, 44100, 96000]),
        len in 0usize..30000,
        blocks in prop::collection::vec(1usize..3000, 1..8),
        seed in any::<u64>(),
    ) {
        let x = signal(len, seed);
        let batch = MfccExtractor::new(rate).unwrap().features_20fps(&x);
        let (frames, live) = stream(rate, &x, &blocks);
        prop_assert_eq!(frames.len(), batch.frames);
        for (i, f) in frames.iter().enumerate() {
            prop_assert_eq!(&f[..], batch.frame(i), "frame {}", i);
        }
        // At most the frames that reach into the end padding wait for finish().
        prop_assert!(batch.frames - live <= 2);
    }
}

#[test]
fn a_frame_is_emitted_as_soon_as_its_samples_are_in() {
    // 16 kHz: frame 0 needs 100-fps windows 0..=4, i.e. samples up to 4·160 + 320 = 960.
    let x = signal(2000, 1);
    let mut s = StreamingExtractor::new(16000).unwrap();
    let mut frames = Vec::new();
    assert_eq!(s.push(&x[..959], &mut frames), 0);
    assert_eq!(s.push(&x[959..960], &mut frames), 1);
    assert_eq!(s.samples_seen(), 960);
}

/// The speech analysis of a file read in blocks equals that of the whole signal, bit for bit.
#[test]
fn the_speech_analyser_equals_the_whole_analysis_however_cut() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    for name in [
        "english_8k_mono.wav",
        "pydub_test1_32k_stereo.wav",
        "silence_44k_stereo.wav",
    ] {
        let wav = audio::Wav::read_with(dir.join(name), audio::StereoMix::Average).unwrap();
        let whole = audio::SpeechAnalysis::analyse(&wav.samples, wav.sample_rate).unwrap();
        for block in [1usize, 77, 1000, 4410, 100_000] {
            let mut a = audio::SpeechAnalyser::new(wav.sample_rate).unwrap();
            for piece in wav.samples.chunks(block) {
                a.push(piece).unwrap();
            }
            let streamed = a.finish().unwrap();
            assert_eq!(streamed, whole, "{name}, blocks of {block}");
        }
    }
    // a speech recording is analysed as speech somewhere, so the comparison means something
    let wav =
        audio::Wav::read_with(dir.join("english_8k_mono.wav"), audio::StereoMix::Average).unwrap();
    let a = audio::SpeechAnalysis::analyse(&wav.samples, wav.sample_rate).unwrap();
    assert!(a.speech.iter().any(|&s| s) && a.speech.iter().any(|&s| !s));
}

/// Where the speech is, found in passes over the spilled frames (memory flat in the length),
/// equals the segments of the whole analysis: on the fixtures, and on 100 s of speech with pauses
/// and changes of level, whose noise floor has many anchors and whose frames outlast the floor's
/// window, with every frame in memory or in the temporary file.
#[test]
fn the_speech_segments_found_in_passes_equal_those_of_the_whole_analysis() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let speech =
        audio::Wav::read_with(dir.join("english_8k_mono.wav"), audio::StereoMix::Average).unwrap();
    let mut long = Vec::new();
    let mut state = 7u64;
    let mut noise = |amp: f64| {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        amp * ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5)
    };
    for k in 0..24 {
        let gain = [1.0, 0.3, 2.0, 0.7][k % 4];
        long.extend(speech.samples.iter().map(|&s| gain * s + noise(40.0)));
        let pause = [0.3, 1.5, 0.1, 4.0][k % 4];
        let hum = if k > 12 { 400.0 } else { 40.0 };
        long.extend((0..(pause * f64::from(speech.sample_rate)) as usize).map(|_| noise(hum)));
    }
    let mut recordings = vec![(String::from("100 s"), long, speech.sample_rate)];
    for name in [
        "english_8k_mono.wav",
        "pydub_test1_32k_stereo.wav",
        "silence_44k_stereo.wav",
    ] {
        let wav = audio::Wav::read_with(dir.join(name), audio::StereoMix::Average).unwrap();
        recordings.push((name.into(), wav.samples, wav.sample_rate));
    }
    for (name, samples, rate) in &recordings {
        let whole = audio::SpeechAnalysis::analyse(samples, *rate).unwrap();
        let want = whole.speech_segments();
        assert_eq!(want.frames, whole.len());
        for (block, spill_after) in [(4410, usize::MAX), (1000, 0), (100_000, 3 * 1500)] {
            let analyser = || {
                let mut a = audio::SpeechAnalyser::new(*rate)
                    .unwrap()
                    .spill_after(spill_after);
                for piece in samples.chunks(block) {
                    a.push(piece).unwrap();
                }
                a
            };
            let got = analyser().finish_speech().unwrap();
            assert_eq!(
                got, want,
                "{name}, blocks of {block}, spill after {spill_after}"
            );
            assert_eq!(
                analyser().finish().unwrap(),
                whole,
                "{name}, spill after {spill_after}"
            );
        }
        // the 20-fps flags of the pause hold, from either
        assert_eq!(
            want.speech_at(20.0, whole.len() / 5),
            whole.speech_at(20.0, whole.len() / 5)
        );
    }
    let long = audio::SpeechAnalysis::analyse(&recordings[0].1, recordings[0].2).unwrap();
    let segments = long.segments().len();
    assert!(
        long.len() > 9000 && segments >= 10,
        "{} frames, {segments} segments",
        long.len()
    );
}
