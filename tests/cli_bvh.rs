//! `gesturegen bvh …` and `gesturegen motion …` end to end with the built binary.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use bvh::Bvh;
use gesturegen::npy;

mod common;
use common::{s, stderr};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("crates/bvh/tests/fixtures")
        .join(name)
}

fn run(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .args(args)
        .output()
        .unwrap()
}

fn run_str(args: &[&str]) -> Output {
    run(&args.iter().map(|a| a.as_ref()).collect::<Vec<_>>())
}

/// A 60-fps Trinity BVH: the shipped skeleton with `frames` frames of varied angles.
fn trinity_file(dir: &Path, frames: usize) -> PathBuf {
    let t = bvh::features::trinity_template();
    let c = t.num_channels();
    let motion: Vec<f64> = (0..frames * c)
        .map(|i| ((i * 37 % 701) as f64 - 350.0) / 2.0)
        .collect();
    let b = t.with_motion(1.0 / 60.0, motion).unwrap();
    let p = dir.join("trinity.bvh");
    std::fs::write(&p, b.to_string()).unwrap();
    p
}

#[test]
fn info_json_lists_the_hierarchy_and_the_fk_point_order() {
    let out = run_str(&[
        "bvh",
        "info",
        "--json",
        s(&fixture("pymo_AV_8Walk_Meredith_120fps.bvh")),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["frames"], 1064);
    assert_eq!(v["channels"], 72);
    assert_eq!(v["frame_time"], 0.008333);
    assert_eq!(v["joints"].as_array().unwrap().len(), 23);
    assert_eq!(v["joints"][0]["name"], "Hips");
    assert_eq!(v["joints"][0]["parent"], serde_json::Value::Null);
    assert_eq!(
        v["joints"][1]["channels"],
        serde_json::json!(["Xrotation", "Yrotation", "Zrotation"])
    );
    assert_eq!(
        v["joints"][0]["offset"],
        serde_json::json!([11.2666, 35.419, -54.3259])
    );
    let points = v["points"].as_array().unwrap();
    assert_eq!(points.len(), 30);
    assert_eq!(points[23]["name"], "Head_Nub");
    assert_eq!(points[23]["parent"], "Head");
}

#[test]
fn info_prints_a_readable_summary() {
    let out = run_str(&[
        "bvh",
        "info",
        s(&fixture("pymo_AV_8Walk_Meredith_120fps.bvh")),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("frames:     1064"), "{text}");
    assert!(text.contains("(120.005 fps)"), "{text}");
    assert!(text.contains("Head_Nub"), "{text}");
}

#[test]
fn resave_round_trips_and_downsamples_the_pymo_way() {
    let dir = tempfile::tempdir().unwrap();
    let input = fixture("pymo_AV_8Walk_Meredith_120fps.bvh");
    let out_path = dir.path().join("same.bvh");
    let out = run_str(&["bvh", "resave", s(&input), "-o", s(&out_path)]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(
        Bvh::from_path(&out_path).unwrap(),
        Bvh::from_path(&input).unwrap()
    );

    let again = run_str(&["bvh", "resave", s(&input), "-o", s(&out_path)]);
    assert_eq!(again.status.code(), Some(1));
    assert!(
        stderr(&again).contains("already exists (pass --force to overwrite)"),
        "{}",
        stderr(&again)
    );

    let down = dir.path().join("20fps.bvh");
    let out = run_str(&["bvh", "resave", s(&input), "-o", s(&down), "--fps", "20"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let d = Bvh::from_path(&down).unwrap();
    assert_eq!((d.num_frames(), d.frame_time()), (178, 0.05));

    let bad = run_str(&[
        "bvh",
        "resave",
        s(&input),
        "-o",
        s(&dir.path().join("x.bvh")),
        "--fps",
        "50",
    ]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(
        stderr(&bad).contains("cannot down-sample 120 fps to 50 fps"),
        "{}",
        stderr(&bad)
    );
    assert!(!dir.path().join("x.bvh").exists());
}

#[test]
fn positions_writes_t_j_3_in_point_order() {
    let dir = tempfile::tempdir().unwrap();
    let input = fixture("pymo_AV_8Walk_Meredith_120fps.bvh");
    let out_path = dir.path().join("pos.npy");
    let out = run_str(&["bvh", "positions", s(&input), "-o", s(&out_path)]);
    assert!(out.status.success(), "{}", stderr(&out));
    let a = npy::read(&out_path).unwrap();
    assert_eq!(a.shape, vec![1064, 30, 3]);
    let expected = Bvh::from_path(&input).unwrap().world_positions();
    assert_eq!(a.data, expected.flat());
}

#[test]
fn a_broken_bvh_is_one_line_naming_the_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("broken.bvh");
    std::fs::write(
        &p,
        "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Qrotation\n",
    )
    .unwrap();
    let out = run_str(&["bvh", "info", s(&p)]);
    assert_eq!(out.status.code(), Some(1));
    let e = stderr(&out);
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(
        e.contains(&format!(
            "{}: line 5: unknown channel name 'Qrotation'",
            p.display()
        )),
        "{e}"
    );
}

#[test]
fn encode_and_decode_match_the_library_and_honour_the_template() {
    let dir = tempfile::tempdir().unwrap();
    let input = trinity_file(dir.path(), 64);
    let feats = dir.path().join("feats.npy");
    let out = run_str(&["motion", "encode", s(&input), "-o", s(&feats)]);
    assert!(out.status.success(), "{}", stderr(&out));
    let a = npy::read(&feats).unwrap();
    assert_eq!(a.shape, vec![21, 45]);
    let lib = bvh::features::encode(&Bvh::from_path(&input).unwrap()).unwrap();
    assert_eq!(a.data, lib.as_slice());

    let decoded = dir.path().join("out.bvh");
    let out = run_str(&["motion", "decode", s(&feats), "-o", s(&decoded)]);
    assert!(out.status.success(), "{}", stderr(&out));
    let d = Bvh::from_path(&decoded).unwrap();
    assert_eq!(
        d,
        bvh::features::decode(&lib, &bvh::features::trinity_template()).unwrap()
    );
    assert_eq!((d.num_frames(), d.frame_time()), (21, 0.05));

    // A template of the same skeleton with other fill values: unselected channels come from it.
    let t = bvh::features::trinity_template();
    let template = t.with_motion(0.05, vec![7.5; t.num_channels()]).unwrap();
    let tpath = dir.path().join("template.bvh");
    std::fs::write(&tpath, template.to_string()).unwrap();
    let with_t = dir.path().join("with_t.bvh");
    let out = run_str(&[
        "motion",
        "decode",
        s(&feats),
        "-o",
        s(&with_t),
        "--template",
        s(&tpath),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let d = Bvh::from_path(&with_t).unwrap();
    let leg = d
        .channel_names()
        .iter()
        .position(|c| c == "LeftLeg_Xrotation")
        .unwrap();
    assert_eq!(d.frame(3)[leg], 7.5);
    assert_eq!(&d.frame(3)[..6], &[0.0; 6]);
}

#[test]
fn decode_rejects_arrays_of_the_wrong_shape() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("wide.npy");
    npy::write(&p, &[2, 46], &[0.0; 92], output::Overwrite::Refuse).unwrap();
    let out = run_str(&[
        "motion",
        "decode",
        s(&p),
        "-o",
        s(&dir.path().join("o.bvh")),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("expected an (N, 45) array of motion features, found shape [2, 46]"),
        "{}",
        stderr(&out)
    );
}

/// a.npy (2, 45): values −40 … 49 row-major; b.npy (1, 45): 0, −3, −6, …
fn two_feature_files(dir: &Path) -> (PathBuf, PathBuf) {
    let a = dir.join("a.npy");
    let b = dir.join("b.npy");
    let va: Vec<f64> = (0..90).map(|i| i as f64 - 40.0).collect();
    let vb: Vec<f64> = (0..45).map(|i| -(i as f64) * 3.0).collect();
    npy::write(&a, &[2, 45], &va, output::Overwrite::Refuse).unwrap();
    npy::write(&b, &[1, 45], &vb, output::Overwrite::Refuse).unwrap();
    (a, b)
}

#[test]
fn stats_writes_mean_pose_npz_over_all_frames() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = two_feature_files(dir.path());
    let out_path = dir.path().join("mean_pose.npz");
    let out = run_str(&["motion", "stats", s(&a), s(&b), "-o", s(&out_path)]);
    assert!(out.status.success(), "{}", stderr(&out));
    let n = bvh::Normalisation::read_npz(&out_path).unwrap();
    assert_eq!(n.max_val[0], 40.0);
    assert_eq!(n.max_val[44], 132.0);
    assert_eq!(n.mean_pose[1], (-39.0 + 6.0 - 3.0) / 3.0);
}

#[test]
fn mean_pose_holds_the_mean_of_all_frames_for_each_input_length() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = two_feature_files(dir.path());
    let out_dir = dir.path().join("mean");
    let out = run_str(&["motion", "mean-pose", s(&a), s(&b), "-o", s(&out_dir)]);
    assert!(out.status.success(), "{}", stderr(&out));
    let ma = npy::read(&out_dir.join("a.npy")).unwrap();
    let mb = npy::read(&out_dir.join("b.npy")).unwrap();
    assert_eq!(ma.shape, vec![2, 45]);
    assert_eq!(mb.shape, vec![1, 45]);
    // column 1: rows −39, 6 (second row of a: 45 + 1 − 40) and −3
    assert_eq!(ma.data[1], (-39.0 + 6.0 - 3.0) / 3.0);
    assert_eq!(ma.data[45 + 1], ma.data[1]);
    assert_eq!(mb.data[..], ma.data[..45]);
    // a second run refuses to overwrite without --force
    let again = run_str(&["motion", "mean-pose", s(&a), "-o", s(&out_dir)]);
    assert_eq!(again.status.code(), Some(1), "{}", stderr(&again));
    assert!(stderr(&again).contains("a.npy"), "{}", stderr(&again));
    let forced = run_str(&["motion", "mean-pose", s(&a), "-o", s(&out_dir), "--force"]);
    assert!(forced.status.success(), "{}", stderr(&forced));
}

#[test]
fn every_subcommand_has_help() {
    for args in [
        &["bvh", "info", "--help"][..],
        &["bvh", "resave", "--help"],
        &["bvh", "positions", "--help"],
        &["motion", "encode", "--help"],
        &["motion", "decode", "--help"],
        &["motion", "stats", "--help"],
        &["motion", "mean-pose", "--help"],
    ] {
        let out = run_str(args);
        assert!(out.status.success(), "{args:?}: {}", stderr(&out));
        assert!(
            String::from_utf8_lossy(&out.stdout).contains("Usage:"),
            "{args:?}"
        );
    }
    assert_eq!(run_str(&["motion", "stats"]).status.code(), Some(2));
}

#[test]
fn every_command_that_poses_the_trinity_skeleton_refuses_another_one_naming_the_joint() {
    let dir = tempfile::tempdir().unwrap();
    // The Trinity joint names on another body: the spine chain 40 % longer (a ZEGGS-like rig).
    let t = bvh::features::trinity_template();
    let joints = t
        .joints()
        .iter()
        .map(|j| bvh::Joint {
            offset: if j.name.starts_with("Spine") {
                j.offset.map(|v| v * 1.4)
            } else {
                j.offset
            },
            ..j.clone()
        })
        .collect();
    let other = Bvh::new(
        joints,
        t.end_sites().to_vec(),
        1.0 / 60.0,
        t.motion().repeat(6),
    )
    .unwrap();
    let other_path = dir.path().join("other_rig.bvh");
    std::fs::write(&other_path, other.to_string()).unwrap();
    let feats = dir.path().join("f.npy");
    npy::write(&feats, &[3, 45], &[0.0; 135], output::Overwrite::Refuse).unwrap();
    let wav = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("crates/audio/tests/fixtures/english_8k_mono.wav");
    let [e, d, sy, g] = ["e.npy", "d.bvh", "s.bvh", "g.bvh"].map(|n| dir.path().join(n));
    let commands: Vec<Vec<&std::ffi::OsStr>> = vec![
        vec![
            "motion".as_ref(),
            "encode".as_ref(),
            other_path.as_ref(),
            "-o".as_ref(),
            e.as_ref(),
        ],
        vec![
            "motion".as_ref(),
            "decode".as_ref(),
            feats.as_ref(),
            "-o".as_ref(),
            d.as_ref(),
            "--template".as_ref(),
            other_path.as_ref(),
        ],
        vec![
            "synth".as_ref(),
            wav.as_ref(),
            "-o".as_ref(),
            sy.as_ref(),
            "--template".as_ref(),
            other_path.as_ref(),
        ],
        vec![
            "generate".as_ref(),
            wav.as_ref(),
            "-o".as_ref(),
            g.as_ref(),
            "--template".as_ref(),
            other_path.as_ref(),
        ],
    ];
    for args in &commands {
        let o = run(args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.contains("other_rig.bvh")
                && err.contains("not the Trinity skeleton FineMotion's features are defined on: joint Spine has OFFSET 0 18.4919"),
            "{args:?}: {err}"
        );
        assert_eq!(err.lines().count(), 1, "{err}");
    }
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        2,
        "no output was written"
    );
}
