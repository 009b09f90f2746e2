//! Parser behaviour on real and hand-written files, and the error for each kind of bad input.

use bvh::{Bvh, Channel};

const WALK: &str = include_str!("fixtures/pymo_AV_8Walk_Meredith_120fps.bvh");

fn small(motion: &str, frames: &str, frame_time: &str) -> String {
    format!(
        "HIERARCHY\nROOT Hips\n{{\n\tOFFSET 1 2 3\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\
         \tJOINT Spine\n\t{{\n\t\tOFFSET 0 10 0\n\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n\
         \t\tEnd Site\n\t\t{{\n\t\t\tOFFSET 0 5 0\n\t\t}}\n\t}}\n}}\nMOTION\nFrames: {frames}\nFrame Time: {frame_time}\n{motion}"
    )
}

fn err(text: &str) -> String {
    Bvh::from_str(text).unwrap_err().to_string()
}

#[test]
fn the_real_walk_fixture_parses_with_its_declared_shape() {
    let b = Bvh::from_str(WALK).unwrap();
    assert_eq!(b.num_frames(), 1064);
    assert_eq!(b.num_channels(), 72);
    assert_eq!(b.joints().len(), 23);
    assert_eq!(b.end_sites().len(), 7);
    assert_eq!(b.frame_time(), 0.008333);
    assert_eq!(b.joints()[0].name, "Hips");
    assert_eq!(b.joints()[0].offset, [11.2666, 35.4190, -54.3259]);
    assert_eq!(
        b.joints()[1].channels,
        vec![Channel::Xrotation, Channel::Yrotation, Channel::Zrotation]
    );
    assert_eq!(b.joints()[1].first_channel, 6);
    assert_eq!(b.end_sites()[0].name, "Head_Nub");
    assert_eq!(b.end_sites()[0].offset, [0.0, 4.5275, 0.0]);
    assert_eq!(&b.frame(0)[..4], &[-6.5115, 35.5548, -163.0160, 1.1423]);
    assert!((b.duration() - 1064.0 * 0.008333).abs() < 1e-12);
}

#[test]
fn crlf_tabs_blank_lines_exponents_and_names_with_spaces_are_accepted() {
    let text = "HIERARCHY\r\n\r\nROOT my root.001\r\n{\r\n  OFFSET 0 0 0\r\n  CHANNELS 3 Xposition Yposition Zposition\r\n  JOINT Left Arm\t{\r\n\
                \tOFFSET 1e-5 -2.5E+1 .5\r\n\tCHANNELS 3 Yrotation Xrotation Zrotation\r\n\tEnd Site\r\n\t{\r\n\t\tOFFSET 0 0 0\r\n\t}\r\n  }\r\n}\r\n\
                MOTION\r\nFrames:\t2\r\nFrame Time:\t1e-2\r\n\r\n1 2 3 4 5 6\r\n\r\n-1e3\t0 0 0 0 7.25\r\n\r\n";
    let b = Bvh::from_str(text).unwrap();
    assert_eq!(b.joints()[0].name, "my root.001");
    assert_eq!(b.joints()[1].name, "Left Arm");
    assert_eq!(b.joints()[1].offset, [1e-5, -25.0, 0.5]);
    assert_eq!(b.frame_time(), 0.01);
    assert_eq!(
        b.motion(),
        &[
            1.0, 2.0, 3.0, 4.0, 5.0, 6.0, -1000.0, 0.0, 0.0, 0.0, 0.0, 7.25
        ]
    );
    assert_eq!(b.end_sites()[0].name, "Left Arm_Nub");
}

#[test]
fn positions_after_rotations_and_several_roots_are_accepted() {
    let text = "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 6 Zrotation Xrotation Yrotation Xposition Yposition Zposition\n}\n\
                ROOT B\n{\nOFFSET 1 1 1\nCHANNELS 3 Xrotation Yrotation Zrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0.5\n1 2 3 4 5 6 7 8 9\n";
    let b = Bvh::from_str(text).unwrap();
    assert_eq!(b.joints()[1].parent, None);
    assert_eq!(b.joints()[1].first_channel, 6);
    assert_eq!(b.point_parents(), vec![None, None]);
}

#[test]
fn a_frame_with_too_few_values_names_the_line_frame_and_counts() {
    let e = err(&small("0 0 0 0 0 0 0 0 0\n0 0 0 0 0 0 0 0\n", "2", "0.05"));
    assert_eq!(
        e,
        "line 20: frame 1 has 8 values, the hierarchy declares 9 channels"
    );
}

#[test]
fn fewer_motion_lines_than_declared_says_how_many_were_found() {
    let e = err(&small(
        "0 0 0 0 0 0 0 0 0\n0 0 0 0 0 0 0 0 0\n",
        "5",
        "0.05",
    ));
    assert!(
        e.contains("declares 5 frames, but only 2 motion lines were found"),
        "{e}"
    );
}

#[test]
fn motion_lines_beyond_the_declared_frames_are_ignored_with_a_warning() {
    let b = Bvh::from_str(&small(
        "0 0 0 0 0 0 0 0 0\n1 1 1 1 1 1 1 1 1\n",
        "1",
        "0.05",
    ))
    .unwrap();
    assert_eq!(b.num_frames(), 1);
    assert_eq!(b.frame(0), &[0.0; 9]);
    let warnings: Vec<String> = b.warnings().iter().map(ToString::to_string).collect();
    assert_eq!(
        warnings,
        ["line 20: 1 motion line after the 1 frames declared by Frames: on line 17 ignored"]
    );
    // A real capture with its last line written twice, as some exporters do.
    let last = WALK.trim_end().lines().last().unwrap();
    let doubled = Bvh::from_str(&format!("{}\n{last}\n", WALK.trim_end())).unwrap();
    assert_eq!(doubled.num_frames(), 1064);
    assert_eq!(doubled.motion(), Bvh::from_str(WALK).unwrap().motion());
    assert_eq!(doubled.warnings().len(), 1);
    assert!(Bvh::from_str(WALK).unwrap().warnings().is_empty());
}

#[test]
fn zero_or_negative_frame_time_is_rejected() {
    let e = err(&small("0 0 0 0 0 0 0 0 0\n", "1", "0"));
    assert_eq!(e, "line 18: the frame time must be positive, found 0");
    let e = err(&small("0 0 0 0 0 0 0 0 0\n", "1", "-0.01"));
    assert_eq!(e, "line 18: the frame time must be positive, found -0.01");
}

#[test]
fn non_finite_values_are_rejected() {
    let e = err(&small("0 0 nan 0 0 0 0 0 0\n", "1", "0.05"));
    assert_eq!(e, "line 19: frame 0 value 3 is not finite: 'nan'");
    let e = err(&small("0 0 0 0 1e999 0 0 0 0\n", "1", "0.05"));
    assert_eq!(e, "line 19: frame 0 value 5 is not finite: '1e999'");
    let e = err(&small("0 0 0 0 0 0 0 0 0\n", "1", "inf"));
    assert!(e.contains("the frame time is not finite"), "{e}");
}

#[test]
fn garbage_in_a_frame_is_reported_as_not_a_number() {
    let e = err(&small("0 0 0 0 0x 0 0 0 0\n", "1", "0.05"));
    assert_eq!(e, "line 19: frame 0: expected a number, found '0x'");
}

#[test]
fn unbalanced_braces_are_rejected() {
    let missing_close =
        small("0 0 0 0 0 0 0 0 0\n", "1", "0.05").replacen("\t}\n}\nMOTION", "\t}\nMOTION", 1);
    let e = err(&missing_close);
    assert_eq!(
        e,
        "line 15: unbalanced braces: found MOTION inside joint Hips (opened on line 3); expected '}'"
    );
    let extra_close =
        small("0 0 0 0 0 0 0 0 0\n", "1", "0.05").replacen("}\nMOTION", "}\n}\nMOTION", 1);
    let e = err(&extra_close);
    assert_eq!(e, "line 16: unbalanced braces: '}' without a matching '{'");
    let e = err("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n");
    assert!(
        e.contains("unbalanced braces: end of file inside joint Hips (opened on line 3)"),
        "{e}"
    );
}

#[test]
fn unknown_channel_names_are_rejected() {
    let e = err(&small("", "0", "0.05").replace(
        "Zrotation Xrotation Yrotation\n\t\tEnd",
        "Zrotation Xrotation Wrotation\n\t\tEnd",
    ));
    assert_eq!(
        e,
        "line 9: unknown channel name 'Wrotation': expected Xposition, Yposition, Zposition, Xrotation, Yrotation or Zrotation"
    );
}

#[test]
fn an_empty_or_blank_file_is_rejected() {
    assert_eq!(err(""), "line 1: empty file: expected HIERARCHY");
    assert_eq!(err(" \n\t\r\n"), "line 1: empty file: expected HIERARCHY");
}

#[test]
fn wrong_keywords_say_what_was_expected() {
    assert_eq!(
        err("HIERARCHI\n"),
        "line 1: expected HIERARCHY, found 'HIERARCHI'"
    );
    let e = err(&small("", "0", "0.05").replace("OFFSET 0 10 0", "OFFSET 0 ten 0"));
    assert_eq!(e, "line 8: expected an OFFSET y value, found 'ten'");
    let e = err(&small("", "x", "0.05"));
    assert_eq!(e, "line 17: expected a frame count, found 'x'");
    let e = err(&small("", "0", "0.05").replace("CHANNELS 3 Z", "CHANNELS 7 Z"));
    assert_eq!(e, "line 9: expected a channel count 0–6, found '7'");
}

#[test]
fn from_path_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("broken.bvh");
    std::fs::write(&p, "HIERARCHY\nROOT\n").unwrap();
    let e = Bvh::from_path(&p).unwrap_err().to_string();
    assert!(e.starts_with(&format!("{}: line 2:", p.display())), "{e}");
    let e = Bvh::from_path(dir.path().join("missing.bvh"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.bvh"), "{e}");
}

#[test]
fn zero_frames_is_a_valid_file() {
    let b = Bvh::from_str(&small("", "0", "0.05")).unwrap();
    assert_eq!(b.num_frames(), 0);
    assert_eq!(b.world_positions().data.len(), 0);
}

#[test]
fn header_values_glued_to_their_labels_are_accepted() {
    let b = Bvh::from_str(
        &small("0 0 0 0 0 0 0 0 0\n", "1", "0.05")
            .replace("Frames: 1", "Frames:1")
            .replace("Time: 0.05", "Time:0.05"),
    )
    .unwrap();
    assert_eq!((b.num_frames(), b.frame_time()), (1, 0.05));
    let e = err(&small("", "0", "0.05").replace("Frames: 0", "Frame: 0"));
    assert_eq!(e, "line 17: expected Frames:, found 'Frame:'");
}

#[test]
fn joints_with_zero_channels_parse_move_with_their_parent_and_round_trip() {
    let text = "HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\
                \tJOINT Fixed\n\t{\n\t\tOFFSET 0 10 0\n\t\tCHANNELS 0\n\
                \t\tJOINT Tip\n\t\t{\n\t\t\tOFFSET 0 5 0\n\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n\
                \t\t\tEnd Site\n\t\t\t{\n\t\t\t\tOFFSET 0 1 0\n\t\t\t}\n\t\t}\n\t}\n}\n\
                MOTION\nFrames: 2\nFrame Time: 5e-2\n1 2 3 0 0 0 0 0 0\n4 5 6 0 0 0 0 0 0\n";
    let b = Bvh::from_str(text).unwrap();
    assert_eq!(b.num_channels(), 9);
    assert!(b.joints()[1].channels.is_empty());
    assert_eq!(b.joints()[2].first_channel, 6);
    assert_eq!(b.frame_time(), 0.05);
    // No rotation anywhere: every point is its parent's position plus the offsets.
    let p = b.world_positions();
    let names = b.point_names();
    let at = |frame: usize, name: &str| {
        let j = names.iter().position(|n| *n == name).unwrap();
        p.data[frame * p.num_points + j]
    };
    assert_eq!(at(1, "Fixed"), [4.0, 15.0, 6.0]);
    assert_eq!(at(1, "Tip"), [4.0, 20.0, 6.0]);
    let mut out = Vec::new();
    b.write_to(&mut out).unwrap();
    assert_eq!(Bvh::from_bytes(&out).unwrap(), b);
}
