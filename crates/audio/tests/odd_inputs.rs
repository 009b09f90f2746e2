//! Unusual but valid WAV files decode: a single sample, extra chunks (LIST, bext, JUNK) with odd
//! sizes and their pad byte, WAVE_FORMAT_EXTENSIBLE, 8-bit unsigned, 24-bit packed, and 32-bit
//! float with values beyond ±1. The files are built byte by byte here.

use std::path::Path;

use audio::{Encoding, StereoMix, Wav};

/// A chunk: id, little-endian size, payload, and the pad byte RIFF adds after an odd payload.
fn chunk(id: &[u8; 4], payload: &[u8]) -> Vec<u8> {
    let mut c = id.to_vec();
    c.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    c.extend_from_slice(payload);
    if payload.len() % 2 == 1 {
        c.push(0);
    }
    c
}

fn fmt_payload(tag: u16, channels: u16, rate: u32, bits: u16) -> Vec<u8> {
    let block = channels * bits.div_ceil(8);
    let mut p = Vec::new();
    p.extend_from_slice(&tag.to_le_bytes());
    p.extend_from_slice(&channels.to_le_bytes());
    p.extend_from_slice(&rate.to_le_bytes());
    p.extend_from_slice(&(rate * u32::from(block)).to_le_bytes());
    p.extend_from_slice(&block.to_le_bytes());
    p.extend_from_slice(&bits.to_le_bytes());
    p
}

/// WAVE_FORMAT_EXTENSIBLE: the base fmt, cbSize 22, valid bits, channel mask, the sub-format GUID.
fn extensible_payload(channels: u16, rate: u32, bits: u16, float: bool) -> Vec<u8> {
    let mut p = fmt_payload(0xFFFE, channels, rate, bits);
    p.extend_from_slice(&22u16.to_le_bytes());
    p.extend_from_slice(&bits.to_le_bytes());
    p.extend_from_slice(&(if channels == 2 { 3u32 } else { 4u32 }).to_le_bytes());
    p.extend_from_slice(&(if float { 3u16 } else { 1u16 }).to_le_bytes());
    p.extend_from_slice(&[
        0x00, 0x00, 0x00, 0x00, 0x10, 0x00, 0x80, 0x00, 0x00, 0xAA, 0x00, 0x38, 0x9B, 0x71,
    ]);
    p
}

fn riff(chunks: &[Vec<u8>]) -> Vec<u8> {
    let body: Vec<u8> = chunks.concat();
    let mut f = b"RIFF".to_vec();
    f.extend_from_slice(&(4 + body.len() as u32).to_le_bytes());
    f.extend_from_slice(b"WAVE");
    f.extend_from_slice(&body);
    f
}

fn decode(bytes: &[u8]) -> Wav {
    Wav::decode(bytes, Path::new("odd.wav"), StereoMix::Average).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn a_single_sample_file_decodes() {
    let w = decode(&riff(&[
        chunk(b"fmt ", &fmt_payload(1, 1, 16_000, 16)),
        chunk(b"data", &1234i16.to_le_bytes()),
    ]));
    assert_eq!(w.samples, vec![1234.0]);
    assert_eq!(w.sample_rate, 16_000);
}

#[test]
fn extra_chunks_with_odd_sizes_are_skipped() {
    let samples: Vec<u8> = [100i16, -200, 300]
        .iter()
        .flat_map(|s| s.to_le_bytes())
        .collect();
    let w = decode(&riff(&[
        chunk(b"JUNK", &[0u8; 27]),
        chunk(b"bext", &[b'x'; 13]),
        chunk(b"fmt ", &fmt_payload(1, 1, 8000, 16)),
        chunk(b"LIST", b"INFOISFT\x05\x00\x00\x00test\x00"),
        chunk(b"data", &samples),
        chunk(b"LIST", b"INFOICMT\x03\x00\x00\x00ab\x00"),
    ]));
    assert_eq!(w.samples, vec![100.0, -200.0, 300.0]);
}

#[test]
fn wave_format_extensible_pcm_and_float_decode() {
    let pcm: Vec<u8> = [1000i16, 3000, -500, -1500]
        .iter()
        .flat_map(|s| s.to_le_bytes())
        .collect();
    let w = decode(&riff(&[
        chunk(b"fmt ", &extensible_payload(2, 44_100, 16, false)),
        chunk(b"data", &pcm),
    ]));
    assert_eq!(w.samples, vec![2000.0, -1000.0]);
    let float: Vec<u8> = [0.5f32, -0.25]
        .iter()
        .flat_map(|s| s.to_le_bytes())
        .collect();
    let w = decode(&riff(&[
        chunk(b"fmt ", &extensible_payload(1, 16_000, 32, true)),
        chunk(b"data", &float),
    ]));
    assert_eq!(w.samples, vec![16384.0, -8192.0]);
}

#[test]
fn eight_bit_unsigned_and_24_bit_packed_come_to_the_int16_scale() {
    // 8-bit: 128 is zero, 255 is +127 → 127·256; 0 is −128 → −32768.
    let w = decode(&riff(&[
        chunk(b"fmt ", &fmt_payload(1, 1, 8000, 8)),
        chunk(b"data", &[128, 255, 0]),
    ]));
    assert_eq!(w.encoding, Encoding::Pcm8);
    assert_eq!(w.samples, vec![0.0, 127.0 * 256.0, -32768.0]);
    // 24-bit packed little-endian: 0x123456 → 0x123456 / 256; 0xFFFFFF = −1 → −1/256.
    let w = decode(&riff(&[
        chunk(b"fmt ", &fmt_payload(1, 1, 8000, 24)),
        chunk(b"data", &[0x56, 0x34, 0x12, 0xFF, 0xFF, 0xFF]),
    ]));
    assert_eq!(w.encoding, Encoding::Pcm24);
    assert_eq!(w.samples, vec![f64::from(0x12_3456) / 256.0, -1.0 / 256.0]);
}

#[test]
fn float_samples_beyond_full_scale_are_kept() {
    let float: Vec<u8> = [1.5f32, -2.0, 0.0]
        .iter()
        .flat_map(|s| s.to_le_bytes())
        .collect();
    let w = decode(&riff(&[
        chunk(b"fmt ", &fmt_payload(3, 1, 16_000, 32)),
        chunk(b"data", &float),
    ]));
    assert_eq!(w.encoding, Encoding::Float32);
    assert_eq!(w.samples, vec![1.5 * 32768.0, -65536.0, 0.0]);
}

/// The blocks of a [`audio::WavStream`], concatenated.
fn streamed(path: &Path, mix: StereoMix, block: usize) -> audio::Result<Vec<f64>> {
    let mut s = audio::WavStream::open(path, mix)?.expect("a streamable file");
    let mut all = Vec::new();
    loop {
        let b = s.next_block(block)?;
        if b.is_empty() {
            return Ok(all);
        }
        all.extend(b);
    }
}

/// `n` samples of `bits` packed little-endian bytes each (`float`: IEEE 32-bit), full-scale
/// values of every sign, including the extremes of the integer formats.
fn packed(n: usize, bits: u16, float: bool) -> Vec<u8> {
    (0..n)
        .flat_map(|i| {
            let x = ((i * 7919) % 65536) as f64 / 32768.0 - 1.0; // [-1, 1)
            match (bits, float) {
                (32, true) => ((x * 1.25) as f32).to_le_bytes().to_vec(),
                (8, _) => vec![if i % 97 == 0 {
                    255
                } else {
                    ((x + 1.0) * 127.5) as u8
                }],
                (24, _) => {
                    let v = if i % 97 == 0 {
                        -(1 << 23)
                    } else {
                        (x * 8_388_607.0) as i32
                    };
                    v.to_le_bytes()[..3].to_vec()
                }
                (32, _) => {
                    let v = if i % 97 == 0 {
                        i32::MIN
                    } else {
                        (x * 2_147_483_647.0) as i32
                    };
                    v.to_le_bytes().to_vec()
                }
                _ => {
                    let v = if i % 97 == 0 {
                        i16::MIN
                    } else {
                        (x * 32767.0) as i16
                    };
                    v.to_le_bytes().to_vec()
                }
            }
        })
        .collect()
}

#[test]
fn streamed_files_give_the_samples_of_the_whole_file_reader_in_every_encoding() {
    let dir = tempfile::tempdir().unwrap();
    let formats = [
        (8, false, Encoding::Pcm8),
        (16, false, Encoding::Pcm16),
        (24, false, Encoding::Pcm24),
        (32, false, Encoding::Pcm32),
        (32, true, Encoding::Float32),
    ];
    for (bits, float, encoding) in formats {
        let width = usize::from(bits / 8);
        let data = packed(4001, bits, float);
        let tag = if float { 3 } else { 1 };
        let cases = [
            (
                "mono",
                riff(&[
                    chunk(b"fmt ", &fmt_payload(tag, 1, 16_000, bits)),
                    chunk(b"data", &data),
                ]),
            ),
            (
                "stereo-odd-chunks",
                riff(&[
                    chunk(b"JUNK", &[0u8; 27]),
                    chunk(b"fmt ", &fmt_payload(tag, 2, 44_100, bits)),
                    chunk(b"LIST", b"INFOISFT\x05\x00\x00\x00test\x00"),
                    chunk(b"data", &data[..4000 * width]),
                ]),
            ),
            (
                "extensible-stereo",
                riff(&[
                    chunk(b"fmt ", &extensible_payload(2, 48_000, bits, float)),
                    chunk(b"data", &data[..4000 * width]),
                ]),
            ),
            (
                "four-channels",
                riff(&[
                    chunk(b"fmt ", &fmt_payload(tag, 4, 16_000, bits)),
                    chunk(b"data", &data[..4000 * width]),
                ]),
            ),
        ];
        for (name, bytes) in cases {
            let path = dir.path().join(format!("{name}-{bits}-{float}.wav"));
            std::fs::write(&path, &bytes).unwrap();
            let stream = audio::WavStream::open(&path, StereoMix::Wrap).unwrap();
            assert_eq!(stream.map(|s| s.encoding), Some(encoding), "{name} {bits}");
            for mix in [StereoMix::Wrap, StereoMix::Average] {
                let whole = Wav::read_with(&path, mix).unwrap();
                assert_eq!(whole.encoding, encoding);
                for block in [1, 333, 100_000] {
                    assert_eq!(
                        streamed(&path, mix, block).unwrap(),
                        whole.samples,
                        "{name} {bits}-bit float {float} {mix:?} {block}"
                    );
                }
                // read whole through the stream: the same Wav, field by field
                let through = audio::WavStream::open(&path, mix)
                    .unwrap()
                    .expect("a streamable file")
                    .read_all()
                    .unwrap();
                assert_eq!(
                    (through.sample_rate, through.channels, through.encoding),
                    (whole.sample_rate, whole.channels, whole.encoding),
                    "{name} {bits}"
                );
                assert_eq!(through.wrapped_pairs, whole.wrapped_pairs, "{name} {bits}");
                assert_eq!(through.samples, whole.samples, "{name} {bits} {mix:?}");
            }
        }
        // A data chunk shorter than declared: the same error as the whole-file reader, at the
        // end.
        let mut short = riff(&[
            chunk(b"fmt ", &fmt_payload(tag, 2, 16_000, bits)),
            chunk(b"data", &data[..4000 * width]),
        ]);
        short.truncate(short.len() - 100 * width);
        let path = dir.path().join(format!("short-{bits}-{float}.wav"));
        std::fs::write(&path, &short).unwrap();
        let whole = Wav::read(&path).unwrap_err().to_string();
        assert_eq!(
            streamed(&path, StereoMix::Average, 512)
                .unwrap_err()
                .to_string(),
            whole,
            "{bits}-bit"
        );
    }
    // A non-finite float sample deep in the file: the error names the same frame and channel.
    let mut data = packed(6000, 32, true);
    data[4 * 5001..4 * 5002].copy_from_slice(&f32::NAN.to_le_bytes());
    let path = dir.path().join("nan.wav");
    std::fs::write(
        &path,
        riff(&[
            chunk(b"fmt ", &fmt_payload(3, 2, 16_000, 32)),
            chunk(b"data", &data),
        ]),
    )
    .unwrap();
    let whole = Wav::read(&path).unwrap_err().to_string();
    assert!(whole.contains("2500"), "{whole}");
    assert_eq!(
        streamed(&path, StereoMix::Average, 700)
            .unwrap_err()
            .to_string(),
        whole
    );
    // Not streamed, but read whole: 24 bits in 4-byte containers, and A-law.
    let mut in_32 = extensible_payload(1, 16_000, 32, false);
    in_32[18..20].copy_from_slice(&24u16.to_le_bytes());
    for (name, fmt) in [("24-in-32", in_32), ("a-law", fmt_payload(6, 1, 8000, 8))] {
        let path = dir.path().join(format!("{name}.wav"));
        std::fs::write(
            &path,
            riff(&[chunk(b"fmt ", &fmt), chunk(b"data", &[0u8; 8])]),
        )
        .unwrap();
        assert!(
            audio::WavStream::open(&path, StereoMix::Average)
                .unwrap()
                .is_none(),
            "{name}"
        );
    }
}

#[test]
fn streamed_features_equal_the_features_of_the_whole_signal() {
    let dir = tempfile::tempdir().unwrap();
    // 2.5 parallel blocks (30 s each; 15 streamed blocks of 5 s) of 8 kHz stereo and an odd tail,
    // with a LIST chunk before.
    let frames = 8000 * 75 + 321;
    let pcm: Vec<u8> = (0..frames)
        .flat_map(|i| {
            let x = ((i * 7919) % 20001) as f64 - 10000.0 + 8000.0 * (i as f64 * 0.01).sin();
            let l = x as i16;
            let r = (x * 0.5) as i16;
            [l.to_le_bytes(), r.to_le_bytes()].concat()
        })
        .collect();
    let path = dir.path().join("long.wav");
    std::fs::write(
        &path,
        riff(&[
            chunk(b"fmt ", &fmt_payload(1, 2, 8000, 16)),
            chunk(b"LIST", b"INFOISFT\x05\x00\x00\x00test\x00"),
            chunk(b"data", &pcm),
        ]),
    )
    .unwrap();
    let whole = Wav::read_with(&path, StereoMix::Average).unwrap();
    let mfcc = audio::MfccExtractor::new(8000).unwrap();
    let want = mfcc.features_20fps(&whole.samples);
    let mut stream = audio::WavStream::open(&path, StereoMix::Average)
        .unwrap()
        .unwrap();
    let (got, read) = mfcc.features_20fps_streamed(&mut stream).unwrap();
    assert_eq!(read, frames);
    assert_eq!(got, want);
    // From inside a rayon worker the blocks run one after the other: the same features.
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let mut stream = audio::WavStream::open(&path, StereoMix::Average)
        .unwrap()
        .unwrap();
    let (seq, _) = one
        .install(|| mfcc.features_20fps_streamed(&mut stream))
        .unwrap();
    assert_eq!(seq, want);
}
