//! Files whose headers declare absurd sizes are refused with an error naming the file, and the
//! process that reads them stays small: peak RSS ≤ 2 × the file size + 50 MB (measured over every
//! child of this test with `getrusage(RUSAGE_CHILDREN)`, so this file holds a single test).

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::s;

fn gesturegen(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .args(args)
        .output()
        .expect("run gesturegen");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Peak resident set size of the largest child waited for so far, in bytes.
fn children_max_rss() -> u64 {
    // SAFETY: getrusage only writes the struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) };
    assert_eq!(rc, 0);
    usage.ru_maxrss as u64 * 1024 // kilobytes on Linux
}

/// A Trinity BVH whose `Frames:` line says 10^12 and which has two motion lines.
fn huge_frames_bvh(dir: &Path) -> PathBuf {
    let template = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/trinity_template.bvh"),
    )
    .unwrap();
    let motion = template.find("MOTION").unwrap();
    let frame = template[motion..]
        .lines()
        .find(|l| l.starts_with(|c: char| c == '-' || c.is_ascii_digit()))
        .unwrap();
    let text = format!(
        "{}MOTION\nFrames: 1000000000000\nFrame Time: 0.05\n{frame}\n{frame}\n",
        &template[..motion]
    );
    let p = dir.join("huge_frames.bvh");
    std::fs::write(&p, text).unwrap();
    p
}

/// A 1 kB WAV whose RIFF and data chunk sizes say 4 GB.
fn huge_data_wav(dir: &Path) -> PathBuf {
    let mut b = Vec::new();
    b.extend_from_slice(b"RIFF");
    b.extend_from_slice(&u32::MAX.to_le_bytes());
    b.extend_from_slice(b"WAVEfmt ");
    b.extend_from_slice(&16u32.to_le_bytes());
    for v in [1u16, 1] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b.extend_from_slice(&16000u32.to_le_bytes());
    b.extend_from_slice(&32000u32.to_le_bytes());
    for v in [2u16, 16] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b.extend_from_slice(b"data");
    b.extend_from_slice(&0xffff_fff0u32.to_le_bytes());
    b.extend_from_slice(&[0u8; 1000]);
    let p = dir.join("huge_data.wav");
    std::fs::write(&p, b).unwrap();
    p
}

/// An .npy whose header says (10^12, 45) float64, with 1 kB of data.
fn huge_npy(dir: &Path) -> PathBuf {
    let mut header =
        "{'descr': '<f8', 'fortran_order': False, 'shape': (1000000000000, 45), }".to_string();
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    b.extend_from_slice(&(header.len() as u16).to_le_bytes());
    b.extend_from_slice(header.as_bytes());
    b.extend_from_slice(&[0u8; 1024]);
    let p = dir.join("huge.npy");
    std::fs::write(&p, b).unwrap();
    p
}

/// The default bundle with its first tensor's shape and data offsets rewritten to 10^12 values.
fn huge_shape_bundle(dir: &Path) -> PathBuf {
    let bytes =
        std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/default.safetensors"))
            .unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let (_, tensor) = header
        .as_object_mut()
        .unwrap()
        .iter_mut()
        .find(|(k, _)| k.as_str() != "__metadata__")
        .unwrap();
    tensor["shape"] = serde_json::json!([1_000_000, 1_000_000]);
    tensor["data_offsets"] = serde_json::json!([0u64, 4_000_000_000_000u64]);
    let text = serde_json::to_vec(&header).unwrap();
    let mut out = (text.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[8 + n..]);
    let p = dir.join("huge_shape.safetensors");
    std::fs::write(&p, out).unwrap();
    p
}

#[test]
fn absurd_declared_sizes_are_refused_in_bounded_memory() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let hostile = Path::new(env!("CARGO_MANIFEST_DIR")).join("crates/model/tests/fixtures/hostile");
    let mean_pose = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("crates/model/tests/fixtures/parity/seq2seq_audio/mean_pose.npz");
    let speech = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/real-speech/cmusphinx_goforward_male_16k.wav");
    let bvh = huge_frames_bvh(d);
    let wav = huge_data_wav(d);
    let npy = huge_npy(d);
    let bundle = huge_shape_bundle(d);
    let out = |name: &str| d.join(name).to_str().unwrap().to_string();
    let cases: Vec<(PathBuf, Vec<String>, &str)> = vec![
        (
            bvh.clone(),
            vec!["bvh".into(), "info".into(), s(&bvh).into()],
            "declares 1000000000000 frames",
        ),
        (
            wav.clone(),
            vec!["features".into(), s(&wav).into(), "-o".into(), out("f.npy")],
            "shorter than its header says",
        ),
        (
            npy.clone(),
            vec![
                "motion".into(),
                "decode".into(),
                s(&npy).into(),
                "-o".into(),
                out("d.bvh"),
            ],
            "cannot read the array data",
        ),
        (
            hostile.join("huge_tensor.ckpt"),
            vec![
                "convert".into(),
                "--checkpoint".into(),
                s(&hostile.join("huge_tensor.ckpt")).into(),
                "--mean-pose".into(),
                s(&mean_pose).into(),
                "-o".into(),
                out("c1.safetensors"),
            ],
            "needs more bytes than its storage",
        ),
        (
            hostile.join("huge_string.ckpt"),
            vec![
                "convert".into(),
                "--checkpoint".into(),
                s(&hostile.join("huge_string.ckpt")).into(),
                "--mean-pose".into(),
                s(&mean_pose).into(),
                "-o".into(),
                out("c2.safetensors"),
            ],
            "runs past the end of the pickle",
        ),
        (
            bundle.clone(),
            vec![
                "generate".into(),
                s(&speech).into(),
                "--model".into(),
                s(&bundle).into(),
                "-o".into(),
                out("g.bvh"),
            ],
            "huge_shape.safetensors",
        ),
    ];
    let mut largest = 0u64;
    for (file, args, needle) in &cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, stderr) = gesturegen(&args);
        assert_eq!(code, Some(1), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(
            stderr.contains(file.file_name().unwrap().to_str().unwrap()),
            "{stderr}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
        largest = largest.max(std::fs::metadata(file).unwrap().len());
    }
    // Nothing was written for any of them.
    for name in [
        "f.npy",
        "d.bvh",
        "c1.safetensors",
        "c2.safetensors",
        "g.bvh",
    ] {
        assert!(!d.join(name).exists(), "{name} was written");
    }
    // `generate` streams the file (resampled as it is read) and names it once in its error.
    let (code, stderr) = gesturegen(&["generate", s(&wav), "-o", &out("g2.bvh")]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("shorter than its header says"), "{stderr}");
    assert_eq!(stderr.matches("huge_data.wav").count(), 1, "{stderr}");
    assert!(!d.join("g2.bvh").exists(), "g2.bvh was written");
    let rss = children_max_rss();
    let limit = 2 * largest + 50 * 1024 * 1024;
    assert!(
        rss <= limit,
        "peak RSS {} MB over the limit {} MB",
        rss >> 20,
        limit >> 20
    );
    eprintln!(
        "peak RSS of the refusing processes: {:.1} MB",
        rss as f64 / 1048576.0
    );
}
