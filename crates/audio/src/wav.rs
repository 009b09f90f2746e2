//! WAV decoding to the mono, int16-scale f64 signal the original feeds to python_speech_features.

use std::fmt;
use std::io::{Cursor, Read};
use std::path::Path;

use crate::error::{AudioError, Result};
use crate::{MAX_SAMPLE_RATE, MIN_SAMPLE_RATE};

/// How two channels are mixed down to mono (named `wrap` / `average` in model bundles).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StereoMix {
    /// As the original (spec §1.2): for 16-bit stereo, `ch0 + ch1` is summed in int16 and wraps
    /// around on overflow before the division by 2. Other formats mix as [`StereoMix::Average`].
    #[default]
    Wrap,
    /// The true average `(ch0 + ch1) / 2` in f64, without the int16 overflow.
    Average,
}

impl fmt::Display for StereoMix {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            StereoMix::Wrap => "wrap",
            StereoMix::Average => "average",
        })
    }
}

/// How the samples are stored in the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// Unsigned 8-bit PCM.
    Pcm8,
    /// Signed 16-bit PCM (what the original models were trained on).
    Pcm16,
    /// Signed 24-bit PCM.
    Pcm24,
    /// Signed 32-bit PCM.
    Pcm32,
    /// IEEE float 32-bit, nominally in [-1, 1].
    Float32,
}

impl Encoding {
    /// Bytes per sample, packed.
    fn width(self) -> usize {
        match self {
            Encoding::Pcm8 => 1,
            Encoding::Pcm16 => 2,
            Encoding::Pcm24 => 3,
            Encoding::Pcm32 | Encoding::Float32 => 4,
        }
    }

    /// Factor that brings a decoded sample to the int16 scale (all are exact powers of two).
    ///
    /// hound yields 8-bit samples already re-centred (`u8 - 128`), so 8-bit is multiplied by 256;
    /// 24-bit is divided by 2⁸, 32-bit by 2¹⁶, and float is multiplied by 32768, so a full-scale
    /// signal has the same amplitude in every format and the features stay comparable to a model
    /// trained on 16-bit audio.
    fn int16_scale(self) -> f64 {
        match self {
            Encoding::Pcm8 => 256.0,
            Encoding::Pcm16 => 1.0,
            Encoding::Pcm24 => 1.0 / 256.0,
            Encoding::Pcm32 => 1.0 / 65536.0,
            Encoding::Float32 => 32768.0,
        }
    }
}

impl fmt::Display for Encoding {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Encoding::Pcm8 => "PCM 8-bit",
            Encoding::Pcm16 => "PCM 16-bit",
            Encoding::Pcm24 => "PCM 24-bit",
            Encoding::Pcm32 => "PCM 32-bit",
            Encoding::Float32 => "IEEE float 32-bit",
        })
    }
}

/// A decoded WAV file: one mono channel of f64 samples on the int16 scale (±32768, not ±1).
///
/// Mono files pass through unchanged. Stereo is mixed as [`StereoMix`] says. Files with more than
/// two channels (which the original never met; its code would read only channels 0 and 1) are
/// mixed to the plain f64 mean of *all* channels, so that a centre speech channel is not lost.
#[derive(Debug, Clone, PartialEq)]
pub struct Wav {
    /// Mono samples on the int16 scale.
    pub samples: Vec<f64>,
    /// Samples per second.
    pub sample_rate: u32,
    /// Channel count of the file before mixing.
    pub channels: u16,
    /// Sample encoding of the file.
    pub encoding: Encoding,
    /// Sample pairs whose int16 sum wrapped around in the mix ([`StereoMix::Wrap`] on 16-bit
    /// stereo; 0 otherwise): where the original's features differ from those of the true average.
    pub wrapped_pairs: u64,
}

impl Wav {
    /// Mono 16-bit audio made in memory (samples on the int16 scale).
    pub fn mono(samples: Vec<f64>, sample_rate: u32) -> Wav {
        Wav {
            samples,
            sample_rate,
            channels: 1,
            encoding: Encoding::Pcm16,
            wrapped_pairs: 0,
        }
    }

    /// Read and decode a WAV file, mixing stereo as the original does ([`StereoMix::Wrap`]).
    pub fn read(path: impl AsRef<Path>) -> Result<Wav> {
        Wav::read_with(path, StereoMix::Wrap)
    }

    /// Read and decode a WAV file with the given stereo mix.
    pub fn read_with(path: impl AsRef<Path>, mix: StereoMix) -> Result<Wav> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| AudioError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Wav::decode(&bytes, path, mix)
    }

    /// Decode a WAV held in memory; `path` only names it in error messages.
    pub fn decode(bytes: &[u8], path: &Path, mix: StereoMix) -> Result<Wav> {
        let err_path = || path.to_path_buf();
        if !looks_like_riff_wave(bytes) {
            return Err(AudioError::NotWav { path: err_path() });
        }
        // hound does not skip the pad byte after an odd-sized chunk (RIFF pads every chunk to an
        // even size), so when one comes before the data, hound reads a canonical header — the
        // RIFF header, the fmt chunk and the data chunk's header — followed by the data in place.
        let layout = chunk_layout(bytes);
        let canonical = layout.as_ref().filter(|l| l.odd_before_data).map(|l| {
            let fmt = &bytes[l.fmt.clone()];
            let data_header = &bytes[l.data_body - 8..l.data_body];
            let riff_len = 4 + fmt.len() + 8 + (bytes.len() - l.data_body);
            let mut h = b"RIFF".to_vec();
            h.extend_from_slice(&u32::try_from(riff_len).unwrap_or(u32::MAX).to_le_bytes());
            h.extend_from_slice(b"WAVE");
            h.extend_from_slice(fmt);
            h.extend_from_slice(data_header);
            h
        });
        let source: Box<dyn Read + '_> = match (&canonical, &layout) {
            (Some(header), Some(l)) => {
                Box::new(Cursor::new(header.as_slice()).chain(&bytes[l.data_body..]))
            }
            _ => Box::new(Cursor::new(bytes)),
        };
        // The bytes are in memory, so an I/O error from hound can only mean it ran out of them.
        let reader = hound::WavReader::new(source).map_err(|e| match e {
            hound::Error::IoError(_) => AudioError::TruncatedHeader {
                path: err_path(),
                len: bytes.len(),
            },
            hound::Error::Unsupported => AudioError::UnsupportedEncoding {
                path: err_path(),
                encoding: describe_format(bytes),
            },
            hound::Error::FormatError("bits per sample is not 32") => {
                AudioError::UnsupportedEncoding {
                    path: err_path(),
                    encoding: describe_format(bytes),
                }
            }
            other => AudioError::InvalidHeader {
                path: err_path(),
                reason: other.to_string(),
            },
        })?;
        let spec = reader.spec();
        let encoding = match (spec.sample_format, spec.bits_per_sample) {
            (hound::SampleFormat::Int, 8) => Encoding::Pcm8,
            (hound::SampleFormat::Int, 16) => Encoding::Pcm16,
            (hound::SampleFormat::Int, 24) => Encoding::Pcm24,
            (hound::SampleFormat::Int, 32) => Encoding::Pcm32,
            (hound::SampleFormat::Float, 32) => Encoding::Float32,
            (format, bits) => {
                let kind = if format == hound::SampleFormat::Int {
                    "PCM integer"
                } else {
                    "IEEE float"
                };
                return Err(AudioError::UnsupportedEncoding {
                    path: err_path(),
                    encoding: format!("{kind} {bits}-bit"),
                });
            }
        };
        if !(MIN_SAMPLE_RATE..=MAX_SAMPLE_RATE).contains(&spec.sample_rate) {
            return Err(AudioError::UnsupportedSampleRate {
                path: err_path(),
                rate: spec.sample_rate,
            });
        }
        let channels = spec.channels;
        let declared = u64::from(reader.len()) / u64::from(channels);
        if declared == 0 {
            return Err(AudioError::NoSamples { path: err_path() });
        }
        // Room for what the file can hold, not for what its header declares (a 1 kB file may
        // declare gigabytes; found by fuzzing).
        let frame_bytes = u64::from(channels) * u64::from(spec.bits_per_sample.div_ceil(8));
        let capacity = declared.min(bytes.len() as u64 / frame_bytes.max(1));
        let mut mixer = Mixer::new(path, encoding, channels, mix, spec.sample_rate, declared);
        mixer
            .mono
            .reserve_exact(usize::try_from(capacity).unwrap_or(0));
        let packed16 = fmt_chunk(bytes)
            .is_some_and(|f| f.bits == 16 && u32::from(f.block_align) == 2 * u32::from(channels));
        match encoding {
            // The common case, decoded straight from the data chunk: about 10× faster than hound's
            // per-sample reads, with the same values (tests compare both paths).
            Encoding::Pcm16 if packed16 => {
                // hound read the header, so the chunk walk found the data chunk.
                let start = layout.as_ref().map_or(bytes.len(), |l| l.data_body);
                let data = &bytes[start.min(bytes.len())..];
                let want = declared as usize * 2 * usize::from(channels);
                let whole =
                    want.min(data.len() / (2 * usize::from(channels)) * 2 * usize::from(channels));
                mixer.push_packed16(&data[..whole]);
                if whole < want {
                    return Err(mixer.read_error(hound::Error::IoError(
                        std::io::ErrorKind::UnexpectedEof.into(),
                    )));
                }
            }
            Encoding::Float32 => {
                for s in reader.into_samples::<f32>() {
                    let s = s.map_err(|e| mixer.read_error(e))?;
                    mixer.push_float(s)?;
                }
            }
            _ => {
                for s in reader.into_samples::<i32>() {
                    let s = s.map_err(|e| mixer.read_error(e))?;
                    mixer.push_int(s);
                }
            }
        }
        Ok(Wav {
            samples: mixer.mono,
            sample_rate: spec.sample_rate,
            channels,
            encoding,
            wrapped_pairs: mixer.wrapped,
        })
    }

    /// Length of the audio in seconds.
    pub fn duration_seconds(&self) -> f64 {
        self.samples.len() as f64 / f64::from(self.sample_rate)
    }
}

/// A PCM or float WAV read from its file a block at a time, without holding the file or the whole
/// signal in memory: the mono samples, and the errors, are exactly those of [`Wav::read_with`]
/// (the same header checks and mixing code). Every [`Encoding`] streams when its samples are
/// packed (each one as wide as its bits); [`WavStream::open`] returns `None` for other files.
pub struct WavStream {
    path: std::path::PathBuf,
    file: std::io::BufReader<std::fs::File>,
    /// The sample rate.
    pub sample_rate: u32,
    /// Channels mixed to mono.
    pub channels: u16,
    /// How the samples are stored.
    pub encoding: Encoding,
    mix: StereoMix,
    declared: u64,
    available: u64,
    read: u64,
    wrapped: u64,
}

impl WavStream {
    /// Open `path` for streaming if it is integer PCM of 8, 16, 24 or 32 bits or 32-bit float
    /// (plain or WAVE_FORMAT_EXTENSIBLE, packed) with a header [`Wav::read_with`] accepts;
    /// `Ok(None)` for every other file, which [`Wav::read_with`] reads whole (and reports the
    /// problems of).
    pub fn open(path: &Path, mix: StereoMix) -> Result<Option<WavStream>> {
        use std::io::{Read, Seek, SeekFrom};
        let io = |e: std::io::Error| AudioError::Io {
            path: path.to_path_buf(),
            source: e,
        };
        let mut file = std::io::BufReader::new(std::fs::File::open(path).map_err(io)?);
        let mut riff = [0u8; 12];
        if file.read_exact(&mut riff).is_err() || &riff[..4] != b"RIFF" || &riff[8..] != b"WAVE" {
            return Ok(None);
        }
        let mut fmt: Option<Vec<u8>> = None;
        loop {
            let mut header = [0u8; 8];
            if file.read_exact(&mut header).is_err() {
                return Ok(None);
            }
            let len = u64::from(u32::from_le_bytes([
                header[4], header[5], header[6], header[7],
            ]));
            match &header[..4] {
                b"data" => break,
                b"fmt " if fmt.is_none() && len <= 1024 => {
                    let mut body = vec![0u8; len as usize];
                    if file.read_exact(&mut body).is_err() {
                        return Ok(None);
                    }
                    fmt = Some(body);
                    if len % 2 == 1 {
                        file.seek(SeekFrom::Current(1)).map_err(io)?;
                    }
                }
                _ => {
                    file.seek(SeekFrom::Current((len + len % 2) as i64))
                        .map_err(io)?;
                }
            }
        }
        let Some(fmt) = fmt.filter(|f| f.len() >= 16) else {
            return Ok(None);
        };
        // The data chunk's declared size, as hound reads it (the 4 bytes before the data).
        file.seek(SeekFrom::Current(-4)).map_err(io)?;
        let mut data_len = [0u8; 4];
        file.read_exact(&mut data_len).map_err(io)?;
        // hound checks the header as `Wav::read_with` has it checked: a RIFF header, this fmt
        // chunk and the data chunk's header (hound reads no data before it is asked to).
        let mut header = b"RIFF\0\0\0\0WAVEfmt ".to_vec();
        header.extend_from_slice(&(fmt.len() as u32).to_le_bytes());
        header.extend_from_slice(&fmt);
        if fmt.len() % 2 == 1 {
            header.push(0);
        }
        header.extend_from_slice(b"data");
        header.extend_from_slice(&data_len);
        let Ok(reader) = hound::WavReader::new(Cursor::new(header)) else {
            return Ok(None);
        };
        let spec = reader.spec();
        let channels = spec.channels;
        let sample_rate = spec.sample_rate;
        let block_align = u16::from_le_bytes([fmt[12], fmt[13]]);
        let width = block_align / channels.max(1);
        let encoding = match (spec.sample_format, spec.bits_per_sample, width) {
            (hound::SampleFormat::Int, 8, 1) => Encoding::Pcm8,
            (hound::SampleFormat::Int, 16, 2) => Encoding::Pcm16,
            (hound::SampleFormat::Int, 24, 3) => Encoding::Pcm24,
            (hound::SampleFormat::Int, 32, 4) => Encoding::Pcm32,
            (hound::SampleFormat::Float, 32, 4) => Encoding::Float32,
            _ => return Ok(None),
        };
        if u32::from(block_align) != u32::from(width) * u32::from(channels)
            || !(MIN_SAMPLE_RATE..=MAX_SAMPLE_RATE).contains(&sample_rate)
        {
            return Ok(None);
        }
        let declared = u64::from(u32::from_le_bytes(data_len)) / u64::from(block_align);
        let data_start = file.stream_position().map_err(io)?;
        let file_len = std::fs::metadata(path).map_err(io)?.len();
        let available = declared.min(file_len.saturating_sub(data_start) / u64::from(block_align));
        if declared == 0 {
            return Err(AudioError::NoSamples {
                path: path.to_path_buf(),
            });
        }
        Ok(Some(WavStream {
            path: path.to_path_buf(),
            file,
            sample_rate,
            channels,
            encoding,
            mix,
            declared,
            available,
            read: 0,
            wrapped: 0,
        }))
    }

    /// Sample frames the file can hold: the declared ones, or fewer if the file is shorter (what
    /// to reserve room for; a header may declare gigabytes in a small file).
    pub fn available_frames(&self) -> u64 {
        self.available
    }

    /// Sample frames the data chunk declares.
    pub fn declared_frames(&self) -> u64 {
        self.declared
    }

    /// Stereo pairs whose int16 sum wrapped so far (the `wrap` mix).
    pub fn wrapped_pairs(&self) -> u64 {
        self.wrapped
    }

    /// The rest of the file as a [`Wav`]: what [`Wav::read_with`] gives, without holding the
    /// file's bytes beside the samples.
    pub fn read_all(mut self) -> Result<Wav> {
        let mut samples = Vec::with_capacity(usize::try_from(self.available).unwrap_or(0));
        loop {
            let block = self.next_block(1 << 16)?;
            if block.is_empty() {
                break;
            }
            samples.extend_from_slice(&block);
        }
        Ok(Wav {
            samples,
            sample_rate: self.sample_rate,
            channels: self.channels,
            encoding: self.encoding,
            wrapped_pairs: self.wrapped,
        })
    }

    /// The next at most `frames` mono samples (fewer for blocks over 1 MB); empty at the end of
    /// the data. A data chunk shorter than declared is the error [`Wav::read_with`] gives.
    pub fn next_block(&mut self, frames: usize) -> Result<Vec<f64>> {
        use std::io::Read;
        let frame_bytes = self.encoding.width() * usize::from(self.channels);
        // At most 1 MB per block, whatever is asked (a header may declare 65535 channels).
        let cap = ((1 << 20) / frame_bytes).max(1) as u64;
        let want = (self.declared - self.read).min(frames as u64).min(cap) as usize;
        if want == 0 {
            return Ok(Vec::new());
        }
        let mut bytes = vec![0u8; want * frame_bytes];
        let mut got = 0;
        while got < bytes.len() {
            match self.file.read(&mut bytes[got..]) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => {
                    return Err(AudioError::Io {
                        path: self.path.clone(),
                        source: e,
                    });
                }
            }
        }
        let whole = got / frame_bytes * frame_bytes;
        let mut mixer = Mixer::new(
            &self.path,
            self.encoding,
            self.channels,
            self.mix,
            self.sample_rate,
            self.declared,
        );
        mixer.first_frame = self.read;
        mixer.mono.reserve_exact(whole / frame_bytes);
        mixer.push_packed(&bytes[..whole])?;
        let (mono, wrapped) = (mixer.mono, mixer.wrapped);
        self.read += (whole / frame_bytes) as u64;
        self.wrapped += wrapped;
        if whole < bytes.len() {
            return Err(AudioError::ShortData {
                path: self.path.clone(),
                declared: self.declared,
                found: self.read,
            });
        }
        Ok(mono)
    }
}

impl crate::SampleSource for WavStream {
    fn declared_frames(&self) -> u64 {
        self.declared
    }
    fn available_frames(&self) -> u64 {
        self.available
    }
    fn next_block(&mut self, frames: usize) -> Result<Vec<f64>> {
        WavStream::next_block(self, frames)
    }
}

/// Interleaved little-endian 16-bit sample frames (whole frames of `channels` samples) mixed to
/// mono on the int16 scale exactly as [`Wav::read_with`] mixes them with `mix`; also the number
/// of stereo pairs whose int16 sum wrapped (the `wrap` mix). For raw PCM from other programs.
pub fn mix_s16le(data: &[u8], channels: u16, mix: StereoMix) -> (Vec<f64>, u64) {
    let mut mixer = Mixer::new(Path::new(""), Encoding::Pcm16, channels, mix, 0, 0);
    mixer.push_packed16(data);
    (mixer.mono, mixer.wrapped)
}

/// Accumulates interleaved samples into mono frames.
struct Mixer<'a> {
    path: &'a Path,
    encoding: Encoding,
    scale: f64,
    channels: u16,
    wrap16: bool,
    sample_rate: u32,
    declared: u64,
    /// The file's frame index of the first frame pushed (for error messages).
    first_frame: u64,
    channel: u16,
    sum: f64,
    first16: i16,
    wrapped: u64,
    mono: Vec<f64>,
}

impl<'a> Mixer<'a> {
    fn new(
        path: &'a Path,
        encoding: Encoding,
        channels: u16,
        mix: StereoMix,
        sample_rate: u32,
        declared: u64,
    ) -> Self {
        Mixer {
            path,
            encoding,
            scale: encoding.int16_scale(),
            channels,
            wrap16: mix == StereoMix::Wrap && encoding == Encoding::Pcm16 && channels == 2,
            sample_rate,
            declared,
            first_frame: 0,
            channel: 0,
            sum: 0.0,
            first16: 0,
            wrapped: 0,
            mono: Vec::new(),
        }
    }

    fn push_int(&mut self, s: i32) {
        if self.wrap16 {
            // hound yields 16-bit samples in an i32, so the truncation is lossless.
            let v = s as i16;
            if self.channel == 0 {
                self.first16 = v;
                self.channel = 1;
            } else {
                // spec §1.2: the int16 sum wraps around on overflow, as in the original; then / 2.
                let (sum, wrapped) = self.first16.overflowing_add(v);
                self.wrapped += u64::from(wrapped);
                self.mono.push(f64::from(sum) / 2.0);
                self.channel = 0;
            }
        } else {
            self.push_value(f64::from(s) * self.scale);
        }
    }

    /// Push whole sample frames of packed little-endian 16-bit samples. Mono and stereo get
    /// loops of their own, which the compiler vectorises (the per-sample path took longer than
    /// the whole MFCC); they give the same values as [`Mixer::push_int`].
    fn push_packed16(&mut self, data: &[u8]) {
        let sample = |b: &[u8]| i16::from_le_bytes([b[0], b[1]]);
        match (self.channels, self.wrap16) {
            (1, _) => self
                .mono
                .extend(data.chunks_exact(2).map(|b| f64::from(sample(b)))),
            // spec §1.2: the int16 sum wraps around on overflow, as in the original; then / 2.
            (2, true) => {
                let wrapped = &mut self.wrapped;
                self.mono.extend(data.chunks_exact(4).map(|b| {
                    let (sum, w) = sample(&b[..2]).overflowing_add(sample(&b[2..]));
                    *wrapped += u64::from(w);
                    f64::from(sum) / 2.0
                }));
            }
            // `push_value`'s sum for two channels: (0 + l) + r = l + r exactly, then / 2.
            (2, false) => self.mono.extend(
                data.chunks_exact(4)
                    .map(|b| (f64::from(sample(&b[..2])) + f64::from(sample(&b[2..]))) / 2.0),
            ),
            _ => {
                for b in data.chunks_exact(2) {
                    self.push_int(i32::from(sample(b)));
                }
            }
        }
    }

    /// Push whole sample frames of packed little-endian samples of the mixer's encoding, as
    /// hound decodes them (8-bit re-centred, 24-bit sign-extended) into [`Mixer::push_int`] and
    /// [`Mixer::push_float`].
    fn push_packed(&mut self, data: &[u8]) -> Result<()> {
        match self.encoding {
            Encoding::Pcm16 => self.push_packed16(data),
            Encoding::Pcm8 => data.iter().for_each(|&b| self.push_int(i32::from(b) - 128)),
            Encoding::Pcm24 => data
                .chunks_exact(3)
                .for_each(|b| self.push_int(i32::from_le_bytes([0, b[0], b[1], b[2]]) >> 8)),
            Encoding::Pcm32 => data
                .chunks_exact(4)
                .for_each(|b| self.push_int(i32::from_le_bytes([b[0], b[1], b[2], b[3]]))),
            Encoding::Float32 => {
                for b in data.chunks_exact(4) {
                    self.push_float(f32::from_le_bytes([b[0], b[1], b[2], b[3]]))?;
                }
            }
        }
        Ok(())
    }

    fn push_float(&mut self, s: f32) -> Result<()> {
        if !s.is_finite() {
            let frame = self.first_frame + self.mono.len() as u64;
            return Err(AudioError::NonFiniteSample {
                path: self.path.to_path_buf(),
                frame,
                channel: self.channel,
                seconds: frame as f64 / f64::from(self.sample_rate),
                value: s,
            });
        }
        self.push_value(f64::from(s) * self.scale);
        Ok(())
    }

    fn push_value(&mut self, v: f64) {
        if self.channels == 1 {
            self.mono.push(v);
            return;
        }
        self.sum += v;
        self.channel += 1;
        if self.channel == self.channels {
            self.mono.push(self.sum / f64::from(self.channels));
            self.sum = 0.0;
            self.channel = 0;
        }
    }

    fn read_error(&self, e: hound::Error) -> AudioError {
        match e {
            // In-memory data: an I/O error means the data chunk ended early.
            hound::Error::IoError(_) => AudioError::ShortData {
                path: self.path.to_path_buf(),
                declared: self.declared,
                found: self.mono.len() as u64,
            },
            hound::Error::Unsupported
            | hound::Error::TooWide
            | hound::Error::InvalidSampleFormat => AudioError::UnsupportedEncoding {
                path: self.path.to_path_buf(),
                encoding: self.encoding.to_string(),
            },
            other => AudioError::InvalidHeader {
                path: self.path.to_path_buf(),
                reason: other.to_string(),
            },
        }
    }
}

/// True if `bytes` start with `RIFF····WAVE` (or with a prefix of it, so that a file cut inside
/// those 12 bytes is reported as truncated rather than as "not a WAV").
fn looks_like_riff_wave(bytes: &[u8]) -> bool {
    let riff_len = bytes.len().min(4);
    if bytes[..riff_len] != b"RIFF"[..riff_len] {
        return false;
    }
    bytes.len() <= 8 || bytes[8..bytes.len().min(12)] == b"WAVE"[..bytes.len().min(12) - 8]
}

/// Name the encoding declared by the fmt chunk, for the "unsupported encoding" message.
fn describe_format(bytes: &[u8]) -> String {
    let Some(FmtChunk { tag, bits, .. }) = fmt_chunk(bytes) else {
        return "unknown".to_string();
    };
    let name = match tag {
        0x0001 => "PCM integer",
        0x0002 => "Microsoft ADPCM",
        0x0003 => "IEEE float",
        0x0006 => "A-law",
        0x0007 => "mu-law",
        0x0011 => "IMA ADPCM",
        0x0055 => "MPEG layer 3",
        0xFFFE => "WAVE_FORMAT_EXTENSIBLE with a non-PCM sub-format",
        _ => "format",
    };
    format!("{name} (format tag 0x{tag:04X}), {bits}-bit")
}

/// Where the chunks that matter lie, walking the chunk list as RIFF defines it.
struct ChunkLayout {
    /// The whole `fmt ` chunk (id, size, payload and pad byte).
    fmt: std::ops::Range<usize>,
    /// Where the `data` chunk's payload starts.
    data_body: usize,
    /// Whether a chunk before `data` has an odd size (see [`Wav::decode`]).
    odd_before_data: bool,
}

fn chunk_layout(bytes: &[u8]) -> Option<ChunkLayout> {
    let mut fmt = None;
    let mut odd = false;
    for (id, pos, len) in chunks(bytes) {
        let body = pos + 8;
        if id == b"data" {
            return Some(ChunkLayout {
                fmt: fmt?,
                data_body: body,
                odd_before_data: odd,
            });
        }
        if id == b"fmt " && fmt.is_none() {
            fmt = Some(pos..(body + len + len % 2).min(bytes.len()));
        }
        odd |= len % 2 == 1;
    }
    None
}

/// The chunks after the 12-byte RIFF header as `(id, position, payload size)`, each padded to an
/// even size as RIFF defines; the walk stops where a chunk header no longer fits.
fn chunks(bytes: &[u8]) -> impl Iterator<Item = (&[u8], usize, usize)> {
    let mut pos = Some(12usize);
    std::iter::from_fn(move || {
        let at = pos?;
        let header = bytes.get(at..at.checked_add(8)?)?;
        let len = u32::from_le_bytes(header[4..8].try_into().ok()?) as usize;
        pos = (at + 8)
            .checked_add(len)
            .and_then(|e| e.checked_add(len % 2));
        Some((&header[..4], at, len))
    })
}

/// The fields of the `fmt ` chunk this module looks at.
struct FmtChunk {
    tag: u16,
    block_align: u16,
    bits: u16,
}

/// The first `fmt ` chunk, if the chunk list is readable up to it.
fn fmt_chunk(bytes: &[u8]) -> Option<FmtChunk> {
    let u16_at = |at: usize| Some(u16::from_le_bytes(bytes.get(at..at + 2)?.try_into().ok()?));
    let (_, pos, _) = chunks(bytes).find(|(id, _, _)| *id == b"fmt ")?;
    let body = pos + 8;
    Some(FmtChunk {
        tag: u16_at(body)?,
        block_align: u16_at(body + 12)?,
        bits: u16_at(body + 14)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_wav(
        spec: hound::WavSpec,
        write: impl FnOnce(&mut hound::WavWriter<Cursor<&mut Vec<u8>>>),
    ) -> Vec<u8> {
        let mut bytes = Vec::new();
        let mut w = hound::WavWriter::new(Cursor::new(&mut bytes), spec).unwrap();
        write(&mut w);
        w.finalize().unwrap();
        bytes
    }

    fn spec(channels: u16, bits: u16, float: bool) -> hound::WavSpec {
        hound::WavSpec {
            channels,
            sample_rate: 16000,
            bits_per_sample: bits,
            sample_format: if float {
                hound::SampleFormat::Float
            } else {
                hound::SampleFormat::Int
            },
        }
    }

    fn decode(bytes: &[u8], mix: StereoMix) -> Result<Wav> {
        Wav::decode(bytes, Path::new("x.wav"), mix)
    }

    #[test]
    fn int16_stereo_sum_wraps_by_default_and_averages_on_request() {
        let bytes = write_wav(spec(2, 16, false), |w| {
            for s in [30000i16, 10000, -4, 2] {
                w.write_sample(s).unwrap();
            }
        });
        let wrapped = decode(&bytes, StereoMix::Wrap).unwrap();
        // 30000 + 10000 = 40000 wraps to 40000 - 65536 = -25536.
        assert_eq!(wrapped.samples, vec![-12768.0, -1.0]);
        assert_eq!(wrapped.wrapped_pairs, 1);
        let averaged = decode(&bytes, StereoMix::Average).unwrap();
        assert_eq!(averaged.samples, vec![20000.0, -1.0]);
        assert_eq!(
            (averaged.channels, averaged.encoding, averaged.sample_rate),
            (2, Encoding::Pcm16, 16000)
        );
    }

    #[test]
    fn packed_16_bit_data_matches_hounds_sample_reader() {
        let bytes = write_wav(spec(2, 16, false), |w| {
            for i in 0..1000i32 {
                w.write_sample(((i * 7919) % 65536 - 32768) as i16).unwrap();
            }
        });
        let reference: Vec<i16> = hound::WavReader::new(Cursor::new(&bytes))
            .unwrap()
            .into_samples::<i16>()
            .map(|s| s.unwrap())
            .collect();
        let expected: Vec<f64> = reference
            .chunks(2)
            .map(|p| f64::from(p[0].wrapping_add(p[1])) / 2.0)
            .collect();
        assert_eq!(decode(&bytes, StereoMix::Wrap).unwrap().samples, expected);
        // Cut inside the 11th sample frame: 10 complete frames remain.
        let err = decode(&bytes[..44 + 4 * 10 + 3], StereoMix::Wrap).unwrap_err();
        assert_eq!(
            err.to_string(),
            "x.wav: data chunk is shorter than its header says: 500 sample frames declared, only 10 present"
        );
    }

    #[test]
    fn every_format_is_brought_to_the_int16_scale() {
        let b8 = write_wav(spec(1, 8, false), |w| {
            for s in [-128i8, 0, 127] {
                w.write_sample(s).unwrap();
            }
        });
        assert_eq!(
            decode(&b8, StereoMix::Wrap).unwrap().samples,
            vec![-32768.0, 0.0, 32512.0]
        );
        let b24 = write_wav(spec(1, 24, false), |w| {
            for s in [-8_388_608i32, 256, 8_388_607] {
                w.write_sample(s).unwrap();
            }
        });
        assert_eq!(
            decode(&b24, StereoMix::Wrap).unwrap().samples,
            vec![-32768.0, 1.0, 8_388_607.0 / 256.0]
        );
        let b32 = write_wav(spec(1, 32, false), |w| {
            for s in [i32::MIN, 65536 * 3] {
                w.write_sample(s).unwrap();
            }
        });
        assert_eq!(
            decode(&b32, StereoMix::Wrap).unwrap().samples,
            vec![-32768.0, 3.0]
        );
        let bf = write_wav(spec(1, 32, true), |w| {
            for s in [-1.0f32, 0.5, 0.25] {
                w.write_sample(s).unwrap();
            }
        });
        let wav = decode(&bf, StereoMix::Wrap).unwrap();
        assert_eq!(wav.samples, vec![-32768.0, 16384.0, 8192.0]);
        assert_eq!(wav.encoding, Encoding::Float32);
    }

    #[test]
    fn more_than_two_channels_are_averaged_over_all_channels() {
        let bytes = write_wav(spec(3, 16, false), |w| {
            for s in [30000i16, 30000, 3] {
                w.write_sample(s).unwrap();
            }
        });
        assert_eq!(
            decode(&bytes, StereoMix::Wrap).unwrap().samples,
            vec![20001.0]
        );
    }

    #[test]
    fn a_short_file_is_valid() {
        let bytes = write_wav(spec(1, 16, false), |w| w.write_sample(7i16).unwrap());
        let wav = decode(&bytes, StereoMix::Wrap).unwrap();
        assert_eq!(wav.samples, vec![7.0]);
        assert!((wav.duration_seconds() - 1.0 / 16000.0).abs() < 1e-15);
    }

    #[test]
    fn fmt_chunk_is_described_for_unknown_encodings() {
        let mut bytes = write_wav(spec(1, 16, false), |w| w.write_sample(1i16).unwrap());
        bytes[20..22].copy_from_slice(&6u16.to_le_bytes());
        assert_eq!(describe_format(&bytes), "A-law (format tag 0x0006), 16-bit");
    }
}
