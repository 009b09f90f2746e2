//! Data preparation (spec §1, §2, §4, §5): a GENEA-layout dataset folder (`Audio/*.wav`,
//! `Motion/*.bvh`, matched by file stem) → per recording the 20-fps MFCCs (stereo averaged,
//! [`STEREO_MIX`]) and the 45 exp-map motion features truncated to the shorter of the two, cached
//! in a prepared-data folder so that a second run skips the work; then the normalisation over the
//! training recordings only and the model crate's [`model::dataset::Recording`]s.

use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};
use output::{Overwrite, write_atomic, write_bytes_atomic};

/// Version of the prepared-data layout; a different one is prepared again (2: stereo averaged).
const PREPARED_FORMAT: &str = "gesturegen-prepared/2";

/// How stereo training audio is mixed to mono: the true average, not the original's int16
/// wrap-around (spec §1.2), which only adds clicks where loud samples overflow. The bundles record
/// it, so `generate` mixes the same way.
pub const STEREO_MIX: audio::StereoMix = audio::StereoMix::Average;
const MANIFEST: &str = "manifest.json";
const TEMPLATE: &str = "template.bvh";

/// One recording of the dataset folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Source {
    /// File stem shared by the WAV and the BVH.
    pub stem: String,
    /// `Audio/<stem>.wav`.
    pub wav: PathBuf,
    /// `Motion/<stem>.bvh`.
    pub bvh: PathBuf,
}

/// The recordings of a GENEA-layout folder, sorted by stem (the original's `os.listdir` order on
/// the authors' NTFS, spec §2). Errors name the folder or the file that breaks the layout.
pub fn find_sources(dataset: &Path) -> Result<Vec<Source>> {
    if !dataset.is_dir() {
        return Err(Error::Data(format!("{}: not a folder", dataset.display())));
    }
    let audio_dir = dataset.join("Audio");
    let motion_dir = dataset.join("Motion");
    for dir in [&audio_dir, &motion_dir] {
        if !dir.is_dir() {
            return Err(Error::Data(format!(
                "{}: no such folder (a training dataset has the GENEA layout: Audio/*.wav and Motion/*.bvh, matched by file name)",
                dir.display()
            )));
        }
    }
    let cannot_list = |e| Error::file(format!("{}: cannot list", audio_dir.display()), e);
    let mut stems: Vec<String> = Vec::new();
    for entry in std::fs::read_dir(&audio_dir).map_err(cannot_list)? {
        let path = entry.map_err(cannot_list)?.path();
        let is_wav = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("wav"));
        if let (true, Some(stem)) = (is_wav, path.file_stem().and_then(|s| s.to_str())) {
            stems.push(stem.to_string());
        }
    }
    if stems.is_empty() {
        return Err(Error::Data(format!(
            "{}: no .wav files",
            audio_dir.display()
        )));
    }
    stems.sort();
    stems
        .into_iter()
        .map(|stem| {
            let bvh = motion_dir.join(format!("{stem}.bvh"));
            if !bvh.is_file() {
                return Err(Error::Data(format!(
                    "{}: no motion for this recording (expected {})",
                    audio_dir.join(format!("{stem}.wav")).display(),
                    bvh.display()
                )));
            }
            Ok(Source {
                wav: audio_dir.join(format!("{stem}.wav")),
                bvh,
                stem,
            })
        })
        .collect()
}

/// One aligned recording in raw (un-normalised) units.
#[derive(Debug, Clone, PartialEq)]
pub struct Prepared {
    /// File stem.
    pub stem: String,
    /// (frames, 26) MFCCs.
    pub mfcc: Vec<f64>,
    /// (frames, 45) exp-map features.
    pub motion: Vec<f64>,
    /// Aligned frames (the shorter of audio and motion).
    pub frames: usize,
}

/// What a BVH reader accepted anyway (extra motion lines…), with the file it was in.
#[derive(Debug, Clone, PartialEq)]
pub struct FileWarning {
    /// The BVH file.
    pub path: PathBuf,
    /// The reader's warning (`line 312: …`).
    pub message: String,
}

/// The prepared dataset: every recording aligned, the audio rate, and the fill-value template
/// fitted on the first motion file (spec §4.3 step 4).
#[derive(Debug, Clone)]
pub struct PreparedSet {
    /// Recordings in stem order.
    pub recordings: Vec<Prepared>,
    /// The common sample rate of the WAVs.
    pub sample_rate: u32,
    /// One-frame BVH of the first file's skeleton and fill values.
    pub template: bvh::Bvh,
    /// Whether the cache was used (nothing was computed).
    pub from_cache: bool,
    /// The warnings of the BVH files read, in the order of the files.
    pub warnings: Vec<FileWarning>,
}

/// Size and modification time of a dataset file: the cache is used while they stay the same.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
struct Fingerprint {
    bytes: u64,
    modified_ns: u64,
}

/// A recording's entry in the manifest.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
struct ManifestFile {
    stem: String,
    wav: Fingerprint,
    bvh: Fingerprint,
}

/// `manifest.json` of the prepared folder: what it was prepared from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
struct Manifest {
    format: String,
    files: Vec<ManifestFile>,
    /// Written with the arrays; absent in a manifest that is only being compared.
    #[serde(skip_serializing_if = "Option::is_none")]
    sample_rate: Option<u32>,
}

fn fingerprint(path: &Path) -> Result<Fingerprint> {
    let meta = std::fs::metadata(path)
        .map_err(|e| Error::file(format!("{}: cannot stat", path.display()), e))?;
    let modified = meta
        .modified()
        .ok()
        .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
        .map_or(0, |d| d.as_nanos() as u64);
    Ok(Fingerprint {
        bytes: meta.len(),
        modified_ns: modified,
    })
}

fn manifest_for(sources: &[Source]) -> Result<Manifest> {
    let files = sources
        .iter()
        .map(|s| {
            Ok(ManifestFile {
                stem: s.stem.clone(),
                wav: fingerprint(&s.wav)?,
                bvh: fingerprint(&s.bvh)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Manifest {
        format: PREPARED_FORMAT.to_string(),
        files,
        sample_rate: None,
    })
}

/// A BVH file and the warnings of its reader.
fn read_bvh(path: &Path) -> Result<(bvh::Bvh, Vec<FileWarning>)> {
    let bvh = bvh::Bvh::from_path(path)?;
    let warnings = bvh
        .warnings()
        .iter()
        .map(|w| FileWarning {
            path: path.to_path_buf(),
            message: w.to_string(),
        })
        .collect();
    Ok((bvh, warnings))
}

/// Prepare `sources` into `cache` (created if needed), or read it back when the cache was made
/// from the same files (same names, sizes and modification times).
pub fn prepare(sources: &[Source], cache: &Path) -> Result<PreparedSet> {
    let manifest = manifest_for(sources)?;
    if let Some(set) = read_cache(cache, &manifest)? {
        return Ok(set);
    }
    let prepared: Vec<(Prepared, u32, Vec<FileWarning>)> = sources
        .par_iter()
        .map(prepare_one)
        .collect::<Result<Vec<_>>>()?;
    let sample_rate = prepared[0].1;
    if let Some((p, rate, _)) = prepared.iter().find(|(_, r, _)| *r != sample_rate) {
        let path = |stem: &str| {
            sources
                .iter()
                .find(|s| s.stem == stem)
                .map(|s| s.wav.display().to_string())
        };
        return Err(Error::Data(format!(
            "{}: {rate} Hz, but {} is {sample_rate} Hz; all recordings must share one sample rate (resample them first)",
            path(&p.stem).unwrap_or_default(),
            path(&prepared[0].0.stem).unwrap_or_default()
        )));
    }
    let mut warnings: Vec<FileWarning> = Vec::new();
    let mut recordings = Vec::with_capacity(prepared.len());
    for (p, _, w) in prepared {
        recordings.push(p);
        warnings.extend(w);
    }
    let (first, first_warnings) = read_bvh(&sources[0].bvh)?;
    warnings.extend(first_warnings);
    let template = bvh::features::fit_template(&first).map_err(|e| {
        Error::file(
            format!("{}: cannot fit the template", sources[0].bvh.display()),
            e,
        )
    })?;
    write_cache(cache, manifest, &recordings, sample_rate, &template)?;
    Ok(PreparedSet {
        recordings,
        sample_rate,
        template,
        from_cache: false,
        warnings,
    })
}

fn prepare_one(source: &Source) -> Result<(Prepared, u32, Vec<FileWarning>)> {
    // Read a block at a time where `audio::WavStream` can: a file in flight holds its features, not
    // its samples.
    let audio::FileFeatures {
        features: mut mfcc,
        sample_rate,
        ..
    } = audio::file_features(&source.wav, STEREO_MIX)?;
    let mfcc_frames = mfcc.rows();
    let (motion, warnings) = read_bvh(&source.bvh)?;
    let features = bvh::features::encode(&motion)
        .map_err(|e| Error::file(source.bvh.display().to_string(), e))?;
    // spec §2: both truncated to the shorter, from the front
    let frames = mfcc_frames.min(features.num_frames());
    if frames == 0 {
        return Err(Error::Data(format!(
            "{} / {}: no aligned frame ({} audio frames, {} motion frames at 20 fps)",
            source.wav.display(),
            source.bvh.display(),
            mfcc_frames,
            features.num_frames()
        )));
    }
    let mut mfcc = mfcc.to_vec().map_err(|e| {
        Error::file(
            format!("{}: cannot read its features back", source.wav.display()),
            e,
        )
    })?;
    mfcc.truncate(frames * audio::NUM_COEFFS);
    Ok((
        Prepared {
            stem: source.stem.clone(),
            mfcc,
            motion: features.as_slice()[..frames * bvh::features::NUM_FEATURES].to_vec(),
            frames,
        },
        sample_rate,
        warnings,
    ))
}

fn write_cache(
    cache: &Path,
    mut manifest: Manifest,
    recordings: &[Prepared],
    sample_rate: u32,
    template: &bvh::Bvh,
) -> Result<()> {
    std::fs::create_dir_all(cache)
        .map_err(|e| Error::file(format!("{}: cannot create", cache.display()), e))?;
    for r in recordings {
        let mfcc = cache.join(format!("{}.mfcc.npy", r.stem));
        write_atomic(&mfcc, Overwrite::Allow, |w| {
            Ok(npy::write_to(w, &[r.frames, audio::NUM_COEFFS], &r.mfcc)?)
        })?;
        let motion = cache.join(format!("{}.motion.npy", r.stem));
        write_atomic(&motion, Overwrite::Allow, |w| {
            Ok(npy::write_to(
                w,
                &[r.frames, bvh::features::NUM_FEATURES],
                &r.motion,
            )?)
        })?;
    }
    write_atomic(&cache.join(TEMPLATE), Overwrite::Allow, |w| {
        Ok(template.write_to(w)?)
    })?;
    manifest.sample_rate = Some(sample_rate);
    let text = serde_json::to_string_pretty(&manifest).map_err(|e| {
        Error::file(
            format!("{}: cannot write", cache.join(MANIFEST).display()),
            e,
        )
    })?;
    // The manifest goes last: a cache without it is prepared again.
    Ok(write_bytes_atomic(
        &cache.join(MANIFEST),
        Overwrite::Allow,
        text.as_bytes(),
    )?)
}

fn read_cache(cache: &Path, manifest: &Manifest) -> Result<Option<PreparedSet>> {
    let Ok(text) = std::fs::read_to_string(cache.join(MANIFEST)) else {
        return Ok(None);
    };
    let Ok(stored) = serde_json::from_str::<Manifest>(&text) else {
        return Ok(None);
    };
    if stored.format != manifest.format || stored.files != manifest.files {
        return Ok(None);
    }
    let Some(sample_rate) = stored.sample_rate else {
        return Ok(None);
    };
    let mut recordings = Vec::new();
    for file in &manifest.files {
        let stem = file.stem.clone();
        let mfcc = npy::read(&cache.join(format!("{stem}.mfcc.npy")))?;
        let motion = npy::read(&cache.join(format!("{stem}.motion.npy")))?;
        let frames = motion.shape.first().copied().unwrap_or(0);
        if mfcc.shape != [frames, audio::NUM_COEFFS]
            || motion.shape != [frames, bvh::features::NUM_FEATURES]
        {
            return Ok(None);
        }
        recordings.push(Prepared {
            stem,
            mfcc: mfcc.data,
            motion: motion.data,
            frames,
        });
    }
    let (template, warnings) = read_bvh(&cache.join(TEMPLATE))?;
    Ok(Some(PreparedSet {
        recordings,
        sample_rate,
        template,
        from_cache: true,
        warnings,
    }))
}

/// The training/validation split: the recordings named in `val` (by stem or file name), or by
/// default the first recording, as the original (spec §5).
pub fn split(set: &PreparedSet, val: &[String]) -> Result<(Vec<usize>, Vec<usize>)> {
    let stems: Vec<&str> = set.recordings.iter().map(|r| r.stem.as_str()).collect();
    let val_idx: Vec<usize> = if val.is_empty() {
        vec![0]
    } else {
        val.iter()
            .map(|v| {
                let name = Path::new(v)
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .unwrap_or(v);
                stems.iter().position(|s| *s == name).ok_or_else(|| {
                    Error::Data(format!("--val {v}: no recording `{name}` in the dataset"))
                })
            })
            .collect::<Result<_>>()?
    };
    let train: Vec<usize> = (0..stems.len()).filter(|i| !val_idx.contains(i)).collect();
    if train.is_empty() {
        return Err(Error::Data(format!(
            "the dataset has {} recording(s) and all are used for validation; training needs at least one more",
            stems.len()
        )));
    }
    Ok((train, val_idx))
}

/// Normalisation statistics over the training recordings only (spec §5).
pub fn fit_normalisation(set: &PreparedSet, train: &[usize]) -> Result<bvh::Normalisation> {
    let slices: Vec<&[f64]> = train
        .iter()
        .map(|&i| set.recordings[i].motion.as_slice())
        .collect();
    Ok(bvh::Normalisation::fit(
        &slices,
        bvh::features::NUM_FEATURES,
    )?)
}

/// The model crate's recording: MFCCs (normalised as `cepstral` says) padded with 30 silence
/// frames on each side (spec §2), poses normalised with `norm`.
pub fn to_recording(
    p: &Prepared,
    norm: &bvh::Normalisation,
    cepstral: audio::CepstralNormalisation,
) -> Result<model::dataset::Recording> {
    let half = audio::CONTEXT_HALF_WIDTH;
    let mut mfcc = audio::Features {
        frames: p.frames,
        data: p.mfcc.clone(),
    };
    let silence = cepstral.apply(&mut mfcc).map(|v| v as f32);
    let mut padded = Vec::with_capacity((p.frames + 2 * half) * audio::NUM_COEFFS);
    for _ in 0..half {
        padded.extend_from_slice(&silence);
    }
    padded.extend(mfcc.data.iter().map(|&v| v as f32));
    for _ in 0..half {
        padded.extend_from_slice(&silence);
    }
    let mut poses = p.motion.clone();
    norm.normalise(&mut poses)?;
    let poses = poses.into_iter().map(|v| v as f32).collect();
    Ok(model::dataset::Recording::new(
        p.stem.clone(),
        padded,
        poses,
    )?)
}

/// `DATASET_DIR/Transcripts/<stem>.json`, the GENEA location of a recording's transcript.
pub fn transcript_path(dataset: &Path, stem: &str) -> PathBuf {
    dataset.join("Transcripts").join(format!("{stem}.json"))
}

/// The transcript of a recording, for a text model named `model` (in the error message).
fn read_transcript(dataset: &Path, stem: &str, model: &str) -> Result<text::Transcript> {
    let path = transcript_path(dataset, stem);
    if !path.is_file() {
        return Err(Error::Data(format!(
            "{}: no transcript for this recording (the {model} model reads the words; expected {})",
            dataset.join("Audio").join(format!("{stem}.wav")).display(),
            path.display()
        )));
    }
    Ok(text::Transcript::from_path(&path)?)
}

/// ContextSeq2Seq's word ids of every frame (spec §3.3: the words lying wholly within ±1.5 s),
/// read from the recording's transcript.
pub fn context_frame_words(
    dataset: &Path,
    stem: &str,
    vocab: &text::Vocab,
    frames: usize,
) -> Result<Vec<Vec<u32>>> {
    let transcript = read_transcript(dataset, stem, "context")?;
    let mut out = Vec::with_capacity(frames);
    for start in (0..frames).step_by(20) {
        for row in text::context_chunk_ids(&transcript, vocab, start, 20.min(frames - start)) {
            // the chunk's right padding is PAD (0), which no word maps to (UNK = 1, GloVe from 2)
            let end = row.iter().rposition(|&id| id != 0).map_or(0, |i| i + 1);
            out.push(row[..end].iter().map(|&id| id as u32).collect());
        }
    }
    Ok(out)
}

/// WordsSeq2Seq's word ids of the chunk of `predicted_poses` frames starting at every frame (spec
/// §3.3: the words lying wholly within the chunk ± 2 s, in the Words vocabulary), read from the
/// recording's transcript; `model` names the kind in the error message.
///
/// The inference alignment ([`text::words_chunk_ids`]) gives a chunk without words one padding id
/// where the original keeps the list empty; batched, both pad to the same zeros, and a batch
/// whose lists are all empty (which the original's GRU cannot take) becomes one row of "the".
pub fn words_chunk_words(
    dataset: &Path,
    stem: &str,
    model: &str,
    vocab: &text::Vocab,
    frames: usize,
    predicted_poses: usize,
) -> Result<Vec<Vec<u32>>> {
    let transcript = read_transcript(dataset, stem, model)?;
    Ok((0..frames)
        .map(|start| {
            text::words_chunk_ids(&transcript, vocab, start, predicted_poses)
                .into_iter()
                .map(|id| id as u32)
                .collect()
        })
        .collect())
}
