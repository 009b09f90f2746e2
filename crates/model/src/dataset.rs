//! Training samples as FineMotion's `Seq2SeqDataset` builds them (spec §7.1): windows of
//! `predicted_poses` frames every `stride` frames, the `previous_poses` ground-truth poses before
//! each window, and time-major batches.

use candle_core::{Device, Result, Tensor};

use crate::decoder::POSE_DIM;
use crate::encoder::{AUDIO_DIM, CONTEXT_LEN};
use crate::inference::AVERAGE_POSE;

/// Frames on each side of a context window's centre.
pub const CONTEXT_HALF: usize = CONTEXT_LEN / 2;

/// One aligned recording: MFCC frames padded with 30 silence frames on each side and the
/// normalised poses of the same frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// Name (file stem), for messages.
    pub name: String,
    /// (frames + 60, 26): `[silence × 30; MFCC; silence × 30]`, so that the context window of frame
    /// i is rows i … i + 60 (spec §2).
    pub padded_mfcc: Vec<f32>,
    /// (frames, 45) normalised poses.
    pub poses: Vec<f32>,
    /// Number of aligned frames.
    pub frames: usize,
    /// The word ids of the text models (spec §3.3).
    pub words: WordIds,
}

/// The word ids a recording carries, in the layout of the model that reads them (spec §3.3).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum WordIds {
    /// Audio-only models.
    None,
    /// ContextSeq2Seq: each frame's ids (the words within ±1.5 s), possibly empty.
    PerFrame(Vec<Vec<u32>>),
    /// WordsSeq2Seq: for every frame s, the flat ids of the chunk of 20 frames starting at s (the
    /// words within its ±2 s), so that a window at any stride finds its list.
    PerChunk(Vec<Vec<u32>>),
}

impl Recording {
    /// Check the array sizes against `frames`.
    pub fn new(name: String, padded_mfcc: Vec<f32>, poses: Vec<f32>) -> Result<Self> {
        let frames = poses.len() / POSE_DIM;
        if poses.len() != frames * POSE_DIM
            || padded_mfcc.len() != (frames + 2 * CONTEXT_HALF) * AUDIO_DIM
        {
            candle_core::bail!(
                "{name}: {} pose values and {} MFCC values do not make (N, 45) poses and (N + 60, 26) padded MFCCs",
                poses.len(),
                padded_mfcc.len()
            );
        }
        Ok(Self {
            name,
            padded_mfcc,
            poses,
            frames,
            words: WordIds::None,
        })
    }

    /// Attach per-frame word ids (one list per frame) for ContextSeq2Seq.
    pub fn with_words(mut self, frame_words: Vec<Vec<u32>>) -> Result<Self> {
        self.check_word_lists(frame_words.len())?;
        self.words = WordIds::PerFrame(frame_words);
        Ok(self)
    }

    /// Attach WordsSeq2Seq's per-chunk word ids (list s = the chunk starting at frame s).
    pub fn with_chunk_words(mut self, chunk_words: Vec<Vec<u32>>) -> Result<Self> {
        self.check_word_lists(chunk_words.len())?;
        self.words = WordIds::PerChunk(chunk_words);
        Ok(self)
    }

    fn check_word_lists(&self, lists: usize) -> Result<()> {
        if lists != self.frames {
            candle_core::bail!(
                "{}: word ids for {lists} frames, but the recording has {}",
                self.name,
                self.frames
            );
        }
        Ok(())
    }
}

/// What the decoder gets as previous poses for a window that starts before frame `previous_poses`,
/// and at inference for the first chunk. Bundles record it (`prev_pose`, `average` when absent).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PrevPose {
    /// spec §7.1/§12: the original's hard-coded AVERAGE_POSE, which is in *raw* exp-map space
    /// while every other pose is normalised (a scale mismatch kept for faithfulness; inference
    /// feeds the same vector to the first chunk).
    #[default]
    Average,
    /// The corrected choice: the training mean pose in normalised space, i.e. all zeros.
    NormalisedMean,
}

impl PrevPose {
    /// The pose vector it stands for, as the model reads it.
    pub fn pose(self) -> [f32; POSE_DIM] {
        match self {
            PrevPose::Average => AVERAGE_POSE.map(|v| v as f32),
            PrevPose::NormalisedMean => [0.0; POSE_DIM],
        }
    }
}

/// A window: recording index and first target frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// Index into the recordings.
    pub recording: usize,
    /// First predicted frame `a`.
    pub start: usize,
}

/// Every window of every recording, in order: floor((N − T)/s) + 1 per recording of N ≥ T frames,
/// starting at 0, s, 2s, … (spec §7.1; the last frames that do not fill a window are never a
/// target).
pub fn windows(recordings: &[Recording], predicted_poses: usize, stride: usize) -> Vec<Window> {
    let mut out = Vec::new();
    for (r, rec) in recordings.iter().enumerate() {
        if stride == 0 || rec.frames < predicted_poses {
            continue;
        }
        let count = (rec.frames - predicted_poses) / stride + 1;
        out.extend((0..count).map(|i| Window {
            recording: r,
            start: i * stride,
        }));
    }
    out
}

/// One time-major batch: x (T, B, 61, 26) or (T, B, 26), previous poses p (P, B, 45), targets
/// y (T, B, 45) and word ids w: (T, B, W) for ContextSeq2Seq, (L, B) for WordsSeq2Seq.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Word ids (u32) of the text models.
    pub w: Option<Tensor>,
    /// Audio input.
    pub x: Tensor,
    /// Previous poses.
    pub p: Tensor,
    /// Target poses.
    pub y: Tensor,
}

/// How batches are cut from the recordings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchShape {
    /// Frames per window (20).
    pub predicted_poses: usize,
    /// Previous poses (10).
    pub previous_poses: usize,
    /// Whether x holds the 61-frame context windows (otherwise the centre frames).
    pub context: bool,
    /// Previous poses of the first windows.
    pub prev_pose: PrevPose,
    /// Whether to add the word ids the recordings carry (per frame for ContextSeq2Seq, per chunk
    /// for WordsSeq2Seq).
    pub words: bool,
}

impl BatchShape {
    /// Stack `windows` into one batch (the original's collate: along dim 1).
    pub fn assemble(
        &self,
        recordings: &[Recording],
        windows: &[Window],
        device: &Device,
    ) -> Result<Batch> {
        let (t_len, p_len, b) = (self.predicted_poses, self.previous_poses, windows.len());
        let row = if self.context {
            CONTEXT_LEN * AUDIO_DIM
        } else {
            AUDIO_DIM
        };
        let mut x = vec![0f32; t_len * b * row];
        let mut y = vec![0f32; t_len * b * POSE_DIM];
        let mut p = vec![0f32; p_len * b * POSE_DIM];
        for (bi, w) in windows.iter().enumerate() {
            let rec = &recordings[w.recording];
            if w.start + t_len > rec.frames {
                candle_core::bail!(
                    "{}: a window at frame {} runs past the {} frames",
                    rec.name,
                    w.start,
                    rec.frames
                );
            }
            for t in 0..t_len {
                let f = w.start + t;
                // context window of frame f = padded rows f … f + 60; its centre is row f + 30
                let first = if self.context { f } else { f + CONTEXT_HALF };
                let src = &rec.padded_mfcc[first * AUDIO_DIM..first * AUDIO_DIM + row];
                x[(t * b + bi) * row..(t * b + bi + 1) * row].copy_from_slice(src);
                y[(t * b + bi) * POSE_DIM..(t * b + bi + 1) * POSE_DIM]
                    .copy_from_slice(&rec.poses[f * POSE_DIM..(f + 1) * POSE_DIM]);
            }
            for k in 0..p_len {
                let dst = &mut p[(k * b + bi) * POSE_DIM..(k * b + bi + 1) * POSE_DIM];
                if w.start >= p_len {
                    let f = w.start - p_len + k;
                    dst.copy_from_slice(&rec.poses[f * POSE_DIM..(f + 1) * POSE_DIM]);
                } else {
                    // spec §7.1: Y[a−10 : a] is an empty slice for a < 10, so the original uses
                    // AVERAGE_POSE ×10
                    dst.copy_from_slice(&self.prev_pose.pose());
                }
            }
        }
        let x = if self.context {
            Tensor::from_vec(x, (t_len, b, CONTEXT_LEN, AUDIO_DIM), device)?
        } else {
            Tensor::from_vec(x, (t_len, b, AUDIO_DIM), device)?
        };
        let w = if self.words {
            Some(word_ids(recordings, windows, t_len, device)?)
        } else {
            None
        };
        Ok(Batch {
            w,
            x,
            p: Tensor::from_vec(p, (p_len, b, POSE_DIM), device)?,
            y: Tensor::from_vec(y, (t_len, b, POSE_DIM), device)?,
        })
    }
}

/// The word ids of the windows in the layout of the recordings' [`WordIds`].
fn word_ids(
    recordings: &[Recording],
    windows: &[Window],
    t_len: usize,
    device: &Device,
) -> Result<Tensor> {
    let Some(first) = windows.first() else {
        candle_core::bail!("a batch needs at least one window");
    };
    match &recordings[first.recording].words {
        WordIds::PerFrame(_) => frame_word_ids(recordings, windows, t_len, device),
        WordIds::PerChunk(_) => chunk_word_ids(recordings, windows, device),
        WordIds::None => candle_core::bail!(
            "{}: the model reads words, but the recording has no word ids",
            recordings[first.recording].name
        ),
    }
}

/// (T, B, W) word ids of the windows: an empty frame is one PAD (0) and every list is right-padded
/// with PAD to the batch's longest, which is what the original's item padding followed by its
/// collate padding gives (spec §3.3).
fn frame_word_ids(
    recordings: &[Recording],
    windows: &[Window],
    t_len: usize,
    device: &Device,
) -> Result<Tensor> {
    let b = windows.len();
    let mut lists: Vec<&[u32]> = Vec::with_capacity(t_len * b);
    for t in 0..t_len {
        for w in windows {
            let rec = &recordings[w.recording];
            let WordIds::PerFrame(frame_words) = &rec.words else {
                candle_core::bail!("{}: no per-frame word ids", rec.name);
            };
            let Some(ids) = frame_words.get(w.start + t) else {
                candle_core::bail!("{}: no word ids for frame {}", rec.name, w.start + t);
            };
            lists.push(ids);
        }
    }
    let width = lists.iter().map(|l| l.len()).max().unwrap_or(0).max(1);
    let mut ids = vec![0u32; t_len * b * width];
    for (row, list) in lists.iter().enumerate() {
        ids[row * width..row * width + list.len()].copy_from_slice(list);
    }
    Tensor::from_vec(ids, (t_len, b, width), device)
}

/// (L, B) word ids of the windows, seq-first and right-padded with 0 ("the") to the batch's
/// longest list, as the original's `pad_sequence` collate (spec §3.3, §7.1).
fn chunk_word_ids(recordings: &[Recording], windows: &[Window], device: &Device) -> Result<Tensor> {
    let b = windows.len();
    let mut lists: Vec<&[u32]> = Vec::with_capacity(b);
    for w in windows {
        let rec = &recordings[w.recording];
        let WordIds::PerChunk(chunk_words) = &rec.words else {
            candle_core::bail!("{}: no per-chunk word ids", rec.name);
        };
        let Some(ids) = chunk_words.get(w.start) else {
            candle_core::bail!(
                "{}: no word ids for the chunk at frame {}",
                rec.name,
                w.start
            );
        };
        lists.push(ids);
    }
    let len = lists.iter().map(|l| l.len()).max().unwrap_or(0);
    let mut ids = vec![0u32; len * b];
    for (bi, list) in lists.iter().enumerate() {
        for (l, &id) in list.iter().enumerate() {
            ids[l * b + bi] = id;
        }
    }
    Tensor::from_vec(ids, (len, b), device)
}

#[cfg(test)]
mod tests {
    use candle_core::Device;

    use super::*;

    fn recording(frames: usize) -> Recording {
        let mfcc: Vec<f32> = (0..(frames + 60) * AUDIO_DIM).map(|i| i as f32).collect();
        let poses: Vec<f32> = (0..frames * POSE_DIM).map(|i| -(i as f32)).collect();
        Recording::new("r".into(), mfcc, poses).unwrap()
    }

    #[test]
    fn window_count_and_starts_follow_the_original_formula() {
        let recs = [recording(65), recording(19), recording(20)];
        let w = windows(&recs, 20, 20);
        // floor((65 − 20)/20) + 1 = 3 windows at 0, 20, 40; 19 frames give none; 20 give one
        assert_eq!(
            w.iter().map(|w| (w.recording, w.start)).collect::<Vec<_>>(),
            [(0, 0), (0, 20), (0, 40), (2, 0)]
        );
        assert_eq!(windows(&recs[..1], 20, 7).len(), (65 - 20) / 7 + 1);
    }

    #[test]
    fn batches_are_time_major_with_average_pose_before_frame_ten() {
        let recs = [recording(60)];
        let shape = BatchShape {
            predicted_poses: 20,
            previous_poses: 10,
            context: true,
            prev_pose: PrevPose::Average,
            words: false,
        };
        let ws = [
            Window {
                recording: 0,
                start: 0,
            },
            Window {
                recording: 0,
                start: 20,
            },
        ];
        let b = shape.assemble(&recs, &ws, &Device::Cpu).unwrap();
        assert_eq!(b.x.dims(), [20, 2, 61, 26]);
        let xv = b.x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        // t = 3, batch item 1 (start 20): frame 23, context position 0 = padded row 23
        let at = ((3 * 2 + 1) * 61) * 26;
        assert_eq!(xv[at], (23 * 26) as f32);
        let p = b.p.to_vec3::<f32>().unwrap();
        assert_eq!(p[0][0][4], AVERAGE_POSE[4] as f32);
        // item 1: previous poses are frames 10 … 19
        assert_eq!(p[0][1][0], -((10 * 45) as f32));
        assert_eq!(p[9][1][44], -((19 * 45 + 44) as f32));
        let y = b.y.to_vec3::<f32>().unwrap();
        assert_eq!(y[19][1][0], -((39 * 45) as f32));

        let centre = BatchShape {
            context: false,
            prev_pose: PrevPose::NormalisedMean,
            ..shape
        };
        let b = centre.assemble(&recs, &ws, &Device::Cpu).unwrap();
        assert_eq!(b.x.dims(), [20, 2, 26]);
        // centre frame of frame 0 = padded row 30
        assert_eq!(b.x.to_vec3::<f32>().unwrap()[0][0][0], (30 * 26) as f32);
        assert!(
            b.p.to_vec3::<f32>().unwrap()[5][0]
                .iter()
                .all(|&v| v == 0.0)
        );
        assert!(b.w.is_none());
    }

    #[test]
    fn word_ids_are_padded_to_the_batch_maximum_with_one_pad_for_empty_frames() {
        let mut words = vec![Vec::new(); 40];
        words[1] = vec![7, 8];
        words[25] = vec![5, 6, 9];
        let recs = [recording(40).with_words(words).unwrap()];
        let shape = BatchShape {
            predicted_poses: 20,
            previous_poses: 10,
            context: false,
            prev_pose: PrevPose::Average,
            words: true,
        };
        let ws = [
            Window {
                recording: 0,
                start: 0,
            },
            Window {
                recording: 0,
                start: 20,
            },
        ];
        let w = shape.assemble(&recs, &ws, &Device::Cpu).unwrap().w.unwrap();
        assert_eq!(w.dims(), [20, 2, 3]);
        let w = w.to_vec3::<u32>().unwrap();
        assert_eq!(w[1][0], [7, 8, 0]);
        assert_eq!(w[5][1], [5, 6, 9]);
        assert_eq!(w[0][0], [0, 0, 0]);
        assert!(recording(40).with_words(vec![Vec::new(); 3]).is_err());
    }

    #[test]
    fn chunk_word_ids_are_seq_first_and_padded_with_zero_to_the_batch_longest() {
        let mut lists = vec![vec![0u32]; 40];
        lists[0] = vec![3, 4];
        lists[5] = vec![9, 8, 7, 6];
        let recs = [recording(40).with_chunk_words(lists).unwrap()];
        let shape = BatchShape {
            predicted_poses: 20,
            previous_poses: 10,
            context: false,
            prev_pose: PrevPose::Average,
            words: true,
        };
        let ws = [0, 5, 20].map(|start| Window {
            recording: 0,
            start,
        });
        let w = shape.assemble(&recs, &ws, &Device::Cpu).unwrap().w.unwrap();
        // pad_sequence: (L = 4, B = 3), column b is window b's list followed by zeros
        assert_eq!(
            w.to_vec2::<u32>().unwrap(),
            [[3, 9, 0], [4, 8, 0], [0, 7, 0], [0, 6, 0]]
        );
        let err = shape
            .assemble(&[recording(40)], &ws, &Device::Cpu)
            .unwrap_err()
            .to_string();
        assert!(err.contains("r: the model reads words"), "{err}");
        assert!(
            recording(40)
                .with_chunk_words(vec![Vec::new(); 39])
                .is_err()
        );
    }
}
