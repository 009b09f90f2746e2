// What each fuzz target does with its input: the file readers of gesturegen, called as the tool
// calls them. Shared (through `include!`) by the fuzz targets in fuzz/fuzz_targets/ and by the
// regression test tests/fuzz_regressions.rs, which runs every kept input through the same code.

/// The BVH parser; what parses is also run through forward kinematics and written back.
pub fn read_bvh(data: &[u8]) {
    if let Ok(b) = bvh::Bvh::from_bytes(data) {
        let _ = b.world_positions();
        let mut out = Vec::new();
        let _ = b.write_to(&mut out);
    }
}

/// The WAV decoder, with both stereo mixes, and the streaming reader of 16-bit files (with the
/// block-parallel features of what it reads).
pub fn read_wav(data: &[u8]) {
    let path = std::path::Path::new("fuzz.wav");
    for mix in [audio::StereoMix::Average, audio::StereoMix::Wrap] {
        let _ = audio::Wav::decode(data, path, mix);
    }
    with_file(data, "wav", |p| {
        if let Ok(Some(mut stream)) = audio::WavStream::open(p, audio::StereoMix::Average)
            && let Ok(mfcc) = audio::MfccExtractor::new(stream.sample_rate)
        {
            let _ = mfcc.features_20fps_streamed(&mut stream);
        }
    });
}

/// The transcript JSON reader (Google STT and bare word lists).
pub fn read_transcript(data: &[u8]) {
    if let Ok(s) = std::str::from_utf8(data)
        && let Ok(t) = text::Transcript::from_json_str(s)
    {
        let _ = t.end_time();
    }
}

/// The GloVe text reader, with and without vectors.
pub fn read_glove(data: &[u8]) {
    for with_vectors in [false, true] {
        let _ = text::parse_glove(std::io::Cursor::new(data), "fuzz.txt", with_vectors);
    }
}

/// Model bundles (safetensors with a JSON header) read from memory.
pub fn read_bundle(data: &[u8]) {
    let _ = model::ModelBundle::from_bytes(data, std::path::Path::new("fuzz.safetensors"));
}

/// A temporary file holding `data`, for the readers that take a path.
fn with_file(data: &[u8], suffix: &str, read: impl FnOnce(&std::path::Path)) {
    let path = std::env::temp_dir().join(format!(
        "gesturegen-fuzz-{}-{:?}.{suffix}",
        std::process::id(),
        std::thread::current().id()
    ));
    if std::fs::write(&path, data).is_ok() {
        read(&path);
        let _ = std::fs::remove_file(&path);
    }
}

/// Weight files as `convert` reads them (PyTorch zip-pickle checkpoints, safetensors).
pub fn read_checkpoint(data: &[u8]) {
    with_file(data, "ckpt", |p| {
        let _ = model::Weights::load(p);
    });
}

/// The `mean_pose.npz` reader, from memory and from a file with the model's 45-feature check.
pub fn read_npz(data: &[u8]) {
    let _ = bvh::Normalisation::from_npz_reader(std::io::Cursor::new(data));
    with_file(data, "npz", |p| {
        let _ = model::read_mean_pose(p);
    });
}
