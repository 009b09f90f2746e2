//! End-to-end tests of `gesturegen evaluate` and `gesturegen evaluate fgd-train` on tiny BVH files
//! written by the tests, with expected values worked out by hand from the motions.

use std::path::{Path, PathBuf};

use serde_json::Value;

mod common;
use common::{gesturegen, s};

const FRAMES: usize = 61;
const FRAME_TIME: f64 = 0.05;

/// Four joints (Hips, Spine, RightHand, LeftHand) with end sites; the root translates by `step`
/// (cm per frame) along `axis` every frame and nothing rotates, so every point moves at
/// `|step| / FRAME_TIME` cm/s with zero acceleration and jerk.
fn bvh_text(step: f64, axis: usize) -> String {
    let mut s = String::from(
        "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n  \
         JOINT Spine\n  {\n    OFFSET 0 10 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n    \
         JOINT RightHand\n    {\n      OFFSET -20 0 0\n      CHANNELS 3 Zrotation Xrotation Yrotation\n      \
         End Site\n      {\n        OFFSET -5 0 0\n      }\n    }\n    \
         JOINT LeftHand\n    {\n      OFFSET 20 0 0\n      CHANNELS 3 Zrotation Xrotation Yrotation\n      \
         End Site\n      {\n        OFFSET 5 0 0\n      }\n    }\n  }\n}\nMOTION\n",
    );
    s.push_str(&format!("Frames: {FRAMES}\nFrame Time: {FRAME_TIME}\n"));
    for k in 0..FRAMES {
        let mut pos = [0.0, 90.0, 0.0];
        pos[axis] += step * k as f64;
        s.push_str(&format!(
            "{} {} {} 0 0 0 0 0 0 0 0 0 0 0 0\n",
            pos[0], pos[1], pos[2]
        ));
    }
    s
}

fn write_system(dir: &Path, step: f64, stems: &[&str]) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    for (i, stem) in stems.iter().enumerate() {
        std::fs::write(
            dir.join(format!("{stem}.bvh")),
            bvh_text(step, if i % 2 == 0 { 0 } else { 2 }),
        )
        .unwrap();
    }
    dir.to_path_buf()
}

fn close(v: &Value, want: f64, tol: f64) {
    let got = v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"));
    assert!((got - want).abs() <= tol, "{got} vs {want}");
}

#[test]
fn evaluate_compares_systems_with_hand_computed_values() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = write_system(&tmp.path().join("gt"), 0.5, &["a", "b"]);
    let same = write_system(&tmp.path().join("same"), 0.5, &["a", "b"]);
    let fast = write_system(&tmp.path().join("fast"), 0.75, &["a", "b"]);
    let json = tmp.path().join("m.json");
    let plot = tmp.path().join("speed.png");
    let out = gesturegen(&[
        "evaluate",
        "--gt",
        s(&gt),
        "--pred",
        s(&same),
        "--pred",
        s(&fast),
        "--name",
        "copy",
        "quick",
        "--json",
        s(&json),
        "--plot",
        s(&plot),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("ground truth") && stdout.contains("copy") && stdout.contains("quick"),
        "{stdout}"
    );
    assert!(stdout.contains("RightHand + LeftHand"), "{stdout}");

    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(
        v["joints"],
        serde_json::json!(["Hips", "Spine", "RightHand", "LeftHand"])
    );
    assert_eq!(v["wrists"], serde_json::json!(["RightHand", "LeftHand"]));
    let sys = v["systems"].as_array().unwrap();
    assert_eq!(sys.len(), 3);
    let (g, copy, quick) = (&sys[0], &sys[1], &sys[2]);
    assert_eq!(g["name"], "ground truth");
    for r in sys {
        close(&r["jerk"]["mean"], 0.0, 1e-6);
        close(&r["acceleration"]["mean"], 0.0, 1e-6);
        assert_eq!(r["sequences"], 2);
    }
    // 10 cm/s for the ground truth: all (T − 1) × 2 wrist speeds in bin [10, 11); 15 cm/s → [15, 16).
    assert_eq!(g["speed_histogram"][10], 2 * 2 * (FRAMES - 1));
    assert_eq!(quick["speed_histogram"][15], 2 * 2 * (FRAMES - 1));
    close(&copy["hellinger_wrist_speed"], 0.0, 1e-12);
    close(&quick["hellinger_wrist_speed"], 1.0, 1e-12);
    // Identical copy: APE 0, MAE 0, CCA 1.
    close(&copy["ape"]["mean"], 0.0, 1e-12);
    close(&copy["mae"]["mean"], 0.0, 1e-12);
    close(&copy["cca"]["mean"], 1.0, 1e-9);
    // 0.25 cm/frame apart along one axis: APE = 0.25 · mean(k) = 0.25 · 30; MAE = APE / 3.
    close(&quick["ape"]["mean"], 7.5, 1e-9);
    close(&quick["ape"]["std"], 0.0, 1e-9);
    close(&quick["mae"]["mean"], 2.5, 1e-9);
    close(&quick["cca"]["mean"], 1.0, 1e-9);
    assert!(g["ape"].is_null());
    // L1 diversity: 4 joints × mean_k |0.5 k − 15| = 4 · 0.5 · 930 / 61.
    close(&g["l1_diversity"], 4.0 * 0.5 * 930.0 / 61.0, 1e-9);
    close(&quick["l1_diversity"], 4.0 * 0.75 * 930.0 / 61.0, 1e-9);
    assert!(g["beat_consistency"].is_null());

    let png = std::fs::read(&plot).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");

    // Existing outputs are not replaced without --force.
    let again = gesturegen(&[
        "evaluate",
        "--gt",
        s(&gt),
        "--pred",
        s(&same),
        "--json",
        s(&json),
    ]);
    assert_eq!(again.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&again.stderr).contains("already exists"));
}

#[test]
fn unpaired_stems_are_listed_and_exit_1() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = write_system(&tmp.path().join("gt"), 0.5, &["a", "b"]);
    let pred = write_system(&tmp.path().join("model"), 0.5, &["a", "c"]);
    let out = gesturegen(&["evaluate", "--gt", s(&gt), "--pred", s(&pred)]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("files do not pair by stem: ground truth only: b; model only: c"),
        "{err}"
    );
}

#[test]
fn unknown_joints_name_the_file_and_suggest_joints_instead_of_listing_every_name() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = write_system(&tmp.path().join("gt"), 0.5, &["a"]);
    let out = gesturegen(&[
        "evaluate",
        "--gt",
        s(&gt),
        "--pred",
        s(&gt),
        "--joints",
        "Hips,Elbow,Wrist,Spine",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(
            "a.bvh: no joint named \"Elbow\" (and 1 more of the 4 evaluated); its skeleton differs"
        ),
        "{err}"
    );
    assert!(
        err.contains(
            "pass --joints J1,J2,… with joints every file has (these 2 are in both: Hips,Spine)"
        ),
        "{err}"
    );
    assert!(
        !err.contains("LeftHand_Nub"),
        "lists the file's names: {err}"
    );
}

#[test]
fn single_files_pair_by_position_and_take_a_single_wav() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = write_system(&tmp.path().join("gt"), 0.5, &["take"]).join("take.bvh");
    let pred = write_system(&tmp.path().join("out"), 0.75, &["generated"]).join("generated.bvh");
    let wav = tmp.path().join("speech.wav");
    std::fs::write(&wav, wav_bytes(3.0, &[0.5, 1.5])).unwrap();
    let json = tmp.path().join("one.json");
    let out = gesturegen(&[
        "evaluate",
        "--gt",
        s(&gt),
        "--pred",
        s(&pred),
        "--audio",
        s(&wav),
        "--json",
        s(&json),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let sys = v["systems"].as_array().unwrap();
    assert_eq!(sys[1]["name"], "generated");
    // 0.25 cm per frame apart, as in the two-system table: the files were paired.
    close(&sys[1]["ape"]["mean"], 7.5, 1e-9);
    close(&sys[1]["beat_consistency"], 0.0, 0.0);
    // Directories still pair by stem only.
    let out = gesturegen(&[
        "evaluate",
        "--gt",
        s(gt.parent().unwrap()),
        "--pred",
        s(pred.parent().unwrap()),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&out.stderr)
            .contains("ground truth only: take; out only: generated"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // One WAV cannot serve two ground-truth files.
    let two = write_system(&tmp.path().join("two"), 0.5, &["a", "b"]);
    let out = gesturegen(&[
        "evaluate",
        "--gt",
        s(&two),
        "--pred",
        s(&two),
        "--audio",
        s(&wav),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&out.stderr)
            .contains("speech.wav: one WAV for 2 ground-truth sequences"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_bvh_with_an_extra_motion_line_is_evaluated_with_a_warning() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("gt");
    std::fs::create_dir_all(&dir).unwrap();
    let mut text = bvh_text(0.5, 0);
    let last = text.lines().last().unwrap().to_string();
    text.push_str(&last);
    text.push('\n');
    std::fs::write(dir.join("a.bvh"), text).unwrap();
    let out = gesturegen(&["evaluate", "--gt", s(&dir), "--pred", s(&dir)]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("warning: ")
            && err.contains(
                "a.bvh: line 94: 1 motion line after the 61 frames declared by Frames: on line 31 ignored"
            ),
        "{err}"
    );
}

#[test]
fn more_names_than_systems_is_a_usage_error() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = write_system(&tmp.path().join("gt"), 0.5, &["a"]);
    let out = gesturegen(&[
        "evaluate",
        "--gt",
        s(&gt),
        "--pred",
        s(&gt),
        "--name",
        "one",
        "--name",
        "two",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("2 names given for 1 --pred systems"), "{err}");
}

/// A 16 kHz 16-bit mono WAV of `seconds` with short noise bursts at `bursts` (s).
fn wav_bytes(seconds: f64, bursts: &[f64]) -> Vec<u8> {
    let sr = 16000u32;
    let n = (seconds * sr as f64) as usize;
    let mut samples = vec![0i16; n];
    let mut seed = 7u32;
    for &b in bursts {
        let start = (b * sr as f64) as usize;
        for v in &mut samples[start..(start + 800).min(n)] {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            *v = ((seed >> 16) as i16) / 2;
        }
    }
    let data_len = (n * 2) as u32;
    let mut out = Vec::new();
    out.extend_from_slice(b"RIFF");
    out.extend_from_slice(&(36 + data_len).to_le_bytes());
    out.extend_from_slice(b"WAVEfmt ");
    out.extend_from_slice(&16u32.to_le_bytes());
    out.extend_from_slice(&1u16.to_le_bytes()); // PCM
    out.extend_from_slice(&1u16.to_le_bytes()); // mono
    out.extend_from_slice(&sr.to_le_bytes());
    out.extend_from_slice(&(sr * 2).to_le_bytes());
    out.extend_from_slice(&2u16.to_le_bytes());
    out.extend_from_slice(&16u16.to_le_bytes());
    out.extend_from_slice(b"data");
    out.extend_from_slice(&data_len.to_le_bytes());
    for v in samples {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

#[test]
fn audio_adds_beat_consistency_and_missing_wavs_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = write_system(&tmp.path().join("gt"), 0.5, &["a", "b"]);
    let audio = tmp.path().join("wav");
    std::fs::create_dir_all(&audio).unwrap();
    std::fs::write(audio.join("a.wav"), wav_bytes(3.0, &[0.5, 1.5])).unwrap();
    let out = gesturegen(&[
        "evaluate",
        "--gt",
        s(&gt),
        "--pred",
        s(&gt),
        "--audio",
        s(&audio),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no <stem>.wav for: b"), "{err}");

    std::fs::write(audio.join("b.wav"), wav_bytes(3.0, &[1.0])).unwrap();
    let json = tmp.path().join("bc.json");
    let out = gesturegen(&[
        "evaluate",
        "--gt",
        s(&gt),
        "--pred",
        s(&gt),
        "--audio",
        s(&audio),
        "--json",
        s(&json),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // Constant speed has no local minimum, so no motion beat: every onset scores 0.
    for r in v["systems"].as_array().unwrap() {
        close(&r["beat_consistency"], 0.0, 0.0);
    }
    assert!(String::from_utf8_lossy(&out.stdout).contains("BC"));
}

#[test]
fn fgd_train_then_fgd_is_zero_for_a_copy_and_positive_for_another_motion() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = write_system(&tmp.path().join("gt"), 0.5, &["a", "b"]);
    let fast = write_system(&tmp.path().join("fast"), 0.75, &["a", "b"]);
    let model = tmp.path().join("fgd.safetensors");
    let out = gesturegen(&[
        "evaluate",
        "fgd-train",
        "--data",
        s(&gt),
        "-o",
        s(&model),
        "--epochs",
        "2",
        "--batch-size",
        "4",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("epoch 2/2"));
    let json = tmp.path().join("fgd.json");
    let out = gesturegen(&[
        "evaluate",
        "--gt",
        s(&gt),
        "--pred",
        s(&gt),
        "--pred",
        s(&fast),
        "--fgd",
        s(&model),
        "--json",
        s(&json),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("depends on the autoencoder's training data"),
        "{stdout}"
    );
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let sys = v["systems"].as_array().unwrap();
    assert!(sys[0]["fgd"].is_null());
    // 61 frames at 20 fps: windows at 0, 15 and 30 (range(0, 61 − 30, 15)), 3 per file.
    assert_eq!(sys[1]["fgd"]["gt_windows"], 6);
    close(&sys[1]["fgd"]["latent"], 0.0, 1e-6);
    close(&sys[1]["fgd"]["raw"], 0.0, 1e-6);
    assert!(
        sys[2]["fgd"]["raw"].as_f64().unwrap() > 1.0,
        "{}",
        sys[2]["fgd"]
    );
    assert!(
        v["fgd_model"]["training_data"]
            .as_str()
            .unwrap()
            .contains("2 BVH files (122 frames)")
    );

    // Refuses to overwrite the model without --force.
    let out = gesturegen(&["evaluate", "fgd-train", "--data", s(&gt), "-o", s(&model)]);
    assert_eq!(out.status.code(), Some(1));
}

#[test]
fn a_still_system_has_no_cca_but_all_other_metrics() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = write_system(&tmp.path().join("gt"), 0.5, &["a"]);
    let still = write_system(&tmp.path().join("still"), 0.0, &["a"]);
    let json = tmp.path().join("still.json");
    let out = gesturegen(&[
        "evaluate",
        "--gt",
        s(&gt),
        "--pred",
        s(&still),
        "--json",
        s(&json),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let r = &v["systems"][1];
    assert!(
        r["cca"].is_null() && r["per_sequence"][0]["cca"].is_null(),
        "{r}"
    );
    // Still at the first frame: APE = 0.5 · mean(k) = 0.5 · 30; every wrist speed in bin 0.
    close(&r["ape"]["mean"], 15.0, 1e-9);
    assert_eq!(r["speed_histogram"][0], 2 * (FRAMES - 1));
    close(&r["l1_diversity"], 0.0, 0.0);
}

#[test]
fn compat_genea2020_gives_the_scripts_numbers_and_rejects_what_they_lack() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = write_system(&tmp.path().join("gt"), 0.5, &["a", "b"]);
    let quick = write_system(&tmp.path().join("quick"), 0.75, &["a", "b"]);
    let json = tmp.path().join("m.json");
    let out = gesturegen(&[
        "evaluate",
        "--compat",
        "genea2020",
        "--gt",
        s(&gt),
        "--pred",
        s(&quick),
        "--json",
        s(&json),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("GENEA 2020 scripts' numbers"), "{stdout}");
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["compat"], "genea2020");
    // Two histogram points: the CSV has 4 columns (edge, RightHand, LeftHand, Total), and the
    // scripts' column −5 does not exist.
    assert_eq!(
        v["speed_histogram_columns"],
        serde_json::json!(["RightHand", "LeftHand", "Total"])
    );
    assert_eq!(
        v["acceleration_histogram_columns"],
        serde_json::json!(["Total"])
    );
    let (g, q) = (&v["systems"][0], &v["systems"][1]);
    for sys in [g, q] {
        assert_eq!(
            sys["hellinger"]["raises"],
            "IndexError: index -5 is out of bounds for axis 1 with size 4"
        );
    }
    assert!(stdout.contains("Hellinger raises IndexError"), "{stdout}");
    // 10 cm/s at the scripts' 20 fps: every (T − 1) × 2 speeds of both files in bin [10, 11).
    assert_eq!(g["speed_histogram"]["total"][10], 2 * 2 * (FRAMES - 1));
    assert_eq!(
        g["speed_histogram"]["counts"][10],
        serde_json::json!([120, 120, 240])
    );
    // 0.25 cm/frame apart: APE 0.25 · mean(k) = 7.5 for every (file, joint).
    assert_eq!(q["ape"]["printed"], "APE: 7.50 +- 0.00");
    close(&q["mae"]["mean"], 2.5, 1e-9);
    close(&q["cca"]["per_sequence"]["a"], 1.0, 1e-9);
    close(&q["jerk"]["per_joint"]["b"][3], 0.0, 1e-9);

    // What the scripts do not have is refused, naming it.
    let refused = gesturegen(&[
        "evaluate",
        "--compat",
        "genea2020",
        "--gt",
        s(&gt),
        "--pred",
        s(&quick),
        "--fps",
        "30",
    ]);
    assert_eq!(refused.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("remove --fps"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );

    // A file at another frame rate is evaluated as if at 20 fps, with a warning naming it.
    let thirty = tmp.path().join("thirty");
    std::fs::create_dir_all(&thirty).unwrap();
    for stem in ["a", "b"] {
        let text = bvh_text(0.5, 0).replace("Frame Time: 0.05", "Frame Time: 0.0333333");
        std::fs::write(thirty.join(format!("{stem}.bvh")), text).unwrap();
    }
    let warned = gesturegen(&[
        "evaluate",
        "--compat",
        "genea2020",
        "--gt",
        s(&gt),
        "--pred",
        s(&thirty),
    ]);
    assert!(warned.status.success());
    let stderr = String::from_utf8_lossy(&warned.stderr);
    assert!(
        stderr.contains("a.bvh: 30") && stderr.contains("assume 20 fps"),
        "{stderr}"
    );
}
