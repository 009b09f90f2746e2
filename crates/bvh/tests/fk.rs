//! Forward kinematics against positions worked out by hand.
//!
//! 90° rotations map (x, y, z) to: Rx → (x, −z, y), Ry → (z, y, −x), Rz → (−y, x, z). Intrinsic
//! R = R1·R2·R3 applies R3 first.

use bvh::Bvh;

fn chain(order: &str) -> Bvh {
    let chans: Vec<String> = order.chars().map(|c| format!("{c}rotation")).collect();
    let text = format!(
        "HIERARCHY\nROOT Hips\n{{\nOFFSET 100 100 100\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\
         JOINT Arm\n{{\nOFFSET 0 4 0\nCHANNELS 3 {}\nEnd Site\n{{\nOFFSET 1 2 3\n}}\n}}\n}}\nMOTION\nFrames: 2\nFrame Time: 0.05\n\
         10 20 30 90 0 0 90 90 90\n0 0 0 0 0 0 0 0 0\n",
        chans.join(" ")
    );
    Bvh::from_str(&text).unwrap()
}

fn assert_close(a: &[[f64; 3]], b: &[[f64; 3]]) {
    for (p, q) in a.iter().zip(b) {
        for k in 0..3 {
            assert!((p[k] - q[k]).abs() < 1e-9, "{a:?} != {b:?}");
        }
    }
}

#[test]
fn every_rotation_order_composes_intrinsically_in_channel_order() {
    // Arm: root position (10,20,30) + Rz90·(0,4,0) = (6,20,30); end site = Arm + Rz90·R_order·(1,2,3).
    let expected = [
        ("XYZ", [8.0, 23.0, 31.0]),
        ("XZY", [5.0, 18.0, 33.0]),
        ("YXZ", [9.0, 21.0, 32.0]),
        ("YZX", [5.0, 22.0, 27.0]),
        ("ZXY", [3.0, 19.0, 32.0]),
        ("ZYX", [4.0, 23.0, 29.0]),
    ];
    for (order, end) in expected {
        let b = chain(order);
        assert_close(
            &b.world_positions_at(0),
            &[[10.0, 20.0, 30.0], [6.0, 20.0, 30.0], end],
        );
    }
}

#[test]
fn position_channels_replace_the_offset_and_rest_pose_adds_offsets() {
    let b = chain("ZXY");
    assert_close(
        &b.world_positions_at(1),
        &[[0.0, 0.0, 0.0], [0.0, 4.0, 0.0], [1.0, 6.0, 3.0]],
    );
    let all = b.world_positions();
    assert_eq!((all.num_frames, all.num_points), (2, 3));
    assert_eq!(all.frame(1), b.world_positions_at(1).as_slice());
    assert_eq!(b.point_names(), vec!["Hips", "Arm", "Arm_Nub"]);
    assert_eq!(b.point_parents(), vec![None, Some(0), Some(1)]);
}

#[test]
fn missing_position_axes_take_the_offset_value() {
    let text = "HIERARCHY\nROOT Hips\n{\nOFFSET 1 2 3\nCHANNELS 2 Yposition Xrotation\nJOINT Leg\n{\nOFFSET 0 -5 0\n\
                CHANNELS 4 Xposition Yrotation Zrotation Xrotation\n}\n}\nMOTION\nFrames: 1\nFrame Time: 1\n7 90 8 0 0 0\n";
    let b = Bvh::from_str(text).unwrap();
    // Hips at (1, 7, 3), rotated Rx90; Leg local translation (8, −5, 0) → Rx90 → (8, 0, −5).
    assert_close(
        &b.world_positions_at(0),
        &[[1.0, 7.0, 3.0], [9.0, 7.0, -2.0]],
    );
}
