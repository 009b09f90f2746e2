//! Rotation conversions against scipy goldens and against each other.

mod common;

use bvh::rotation::*;
use common::Rng;
use glam::{DMat3, DVec3};
use serde_json::Value;

fn golden() -> Value {
    serde_json::from_str(include_str!("fixtures/rotation_examples.json")).unwrap()
}

fn arr3(v: &Value) -> [f64; 3] {
    let a = v.as_array().unwrap();
    [
        a[0].as_f64().unwrap(),
        a[1].as_f64().unwrap(),
        a[2].as_f64().unwrap(),
    ]
}

fn max_diff(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max)
}

fn mat_diff(a: DMat3, b: DMat3) -> f64 {
    (a - b)
        .to_cols_array()
        .iter()
        .map(|v| v.abs())
        .fold(0.0, f64::max)
}

#[test]
fn finemotion_extrinsic_zxy_matches_scipy_goldens() {
    let g = golden();
    let mut worst_rotvec = 0.0f64;
    let mut worst_euler = 0.0f64;
    for ex in g["examples"].as_array().unwrap() {
        let euler = arr3(&ex["euler_deg_in_channel_order_Z_X_Y"]);
        let rv = finemotion_euler_to_rotvec(EulerOrder::ZXY, euler).to_array();
        worst_rotvec = worst_rotvec.max(max_diff(rv, arr3(&ex["rotvec_alpha_beta_gamma"])));
        let back = finemotion_rotvec_to_euler(
            EulerOrder::ZXY,
            DVec3::from_array(arr3(&ex["rotvec_alpha_beta_gamma"])),
        );
        worst_euler = worst_euler.max(max_diff(back, arr3(&ex["euler_deg_back_Z_X_Y"])));
        let intrinsic = quat_to_rotvec(euler_to_quat(EulerOrder::ZXY, euler)).to_array();
        assert!(
            max_diff(intrinsic, arr3(&ex["rotvec_if_intrinsic_ZXY_for_contrast"])) < 1e-14,
            "{euler:?}"
        );
    }
    eprintln!("max error vs scipy: rotvec {worst_rotvec:e} rad, euler {worst_euler:e} deg");
    assert!(worst_rotvec < 1e-14, "rotvec max error {worst_rotvec:e}");
    assert!(
        worst_euler < 1e-11,
        "euler max error {worst_euler:e} degrees"
    );
}

#[test]
fn the_spec_example_is_reproduced() {
    // spec §4.3: Z=10°, X=20°, Y=30° → (0.384851568845, 0.486479229981, 0.077525316615).
    let rv = finemotion_euler_to_rotvec(EulerOrder::ZXY, [10.0, 20.0, 30.0]);
    assert!(
        max_diff(
            rv.to_array(),
            [0.384851568845, 0.486479229981, 0.077525316615]
        ) < 1e-12
    );
    // spec §4.4: (0, 100, 0) comes back as (180, 80, 180).
    let back = finemotion_rotvec_to_euler(
        EulerOrder::ZXY,
        finemotion_euler_to_rotvec(EulerOrder::ZXY, [0.0, 100.0, 0.0]),
    );
    assert!(max_diff(back, [180.0, 80.0, 180.0]) < 1e-9, "{back:?}");
}

#[test]
fn extrinsic_zxy_is_r_y_times_r_x_times_r_z() {
    let (z, x, y) = (10f64, 20f64, 30f64);
    let expected = DMat3::from_rotation_y(y.to_radians())
        * DMat3::from_rotation_x(x.to_radians())
        * DMat3::from_rotation_z(z.to_radians());
    assert!(
        mat_diff(
            quat_to_matrix(extrinsic_euler_to_quat(EulerOrder::ZXY, [z, x, y])),
            expected
        ) < 1e-15
    );
}

#[test]
fn fix_rotvec_example_equals_the_raw_scipy_rotvecs() {
    // spec §4.3 step 5: fix_rotvec is a no-op on scipy rotvecs, so the raw values are the features.
    let g = golden();
    let ex = &g["fix_rotvec_example"];
    let frames = ex["euler_deg_Z_X_Y_per_frame"].as_array().unwrap();
    let fixed = ex["rotvec_after_fix_rotvec"].as_array().unwrap();
    for (e, r) in frames.iter().zip(fixed) {
        let rv = finemotion_euler_to_rotvec(EulerOrder::ZXY, arr3(e)).to_array();
        assert!(max_diff(rv, arr3(r)) < 1e-14, "{rv:?} vs {r}");
        for k in 0..3 {
            assert_eq!(
                rv[k].is_sign_negative(),
                arr3(r)[k].is_sign_negative(),
                "sign of {rv:?} vs {r}"
            );
        }
    }
}

#[test]
fn every_order_round_trips_through_matrix_and_quaternion() {
    let mut rng = Rng(42);
    for order in EulerOrder::ALL {
        for _ in 0..200 {
            let e = [
                rng.range(-179.0, 179.0),
                rng.range(-89.0, 89.0),
                rng.range(-179.0, 179.0),
            ];
            let m = euler_to_matrix(order, e);
            let q = euler_to_quat(order, e);
            assert!(mat_diff(quat_to_matrix(q), m) < 1e-14, "{order} {e:?}");
            assert!(
                max_diff(matrix_to_euler(order, m), e) < 1e-9,
                "{order} {e:?}"
            );
            assert!(max_diff(quat_to_euler(order, q), e) < 1e-9, "{order} {e:?}");
            let back = quat_to_extrinsic_euler(order, extrinsic_euler_to_quat(order, e));
            assert!(max_diff(back, e) < 1e-9, "{order} extrinsic {e:?}");
            // Extrinsic abc with (a, b, c) is intrinsic cba with (c, b, a).
            let ax = order.axes();
            let rev = EulerOrder::from_axes([ax[2], ax[1], ax[0]]).unwrap();
            let r = quat_to_matrix(extrinsic_euler_to_quat(order, e));
            assert!(mat_diff(r, euler_to_matrix(rev, [e[2], e[1], e[0]])) < 1e-14);
        }
    }
}

#[test]
fn euler_to_matrix_composes_single_axis_rotations_in_channel_order() {
    let m = euler_to_matrix(EulerOrder::YZX, [30.0, -45.0, 60.0]);
    let expected = DMat3::from_rotation_y(30f64.to_radians())
        * DMat3::from_rotation_z((-45f64).to_radians())
        * DMat3::from_rotation_x(60f64.to_radians());
    assert!(mat_diff(m, expected) < 1e-15);
}

#[test]
fn rotation_vectors_round_trip_including_small_and_half_turn_angles() {
    let mut rng = Rng(7);
    let mut cases = vec![
        DVec3::ZERO,
        DVec3::new(1e-9, 0.0, -2e-9),
        DVec3::new(0.0, 0.0, std::f64::consts::PI - 1e-6),
    ];
    for _ in 0..300 {
        let axis = DVec3::new(
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
        )
        .normalize();
        cases.push(axis * rng.range(0.0, 3.1));
    }
    for v in cases {
        let m = rotvec_to_matrix(v);
        let angle = v.length();
        // Rodrigues' formula as an independent reference.
        let expected = if angle == 0.0 {
            DMat3::IDENTITY
        } else {
            DMat3::from_axis_angle(v / angle, angle)
        };
        assert!(mat_diff(m, expected) < 1e-14, "{v:?}");
        assert!(
            (matrix_to_rotvec(m) - v).abs().max_element() < 1e-9,
            "{v:?}"
        );
    }
    // Angles above π come back as the equivalent vector with angle below π.
    let v = DVec3::new(0.0, 0.0, 4.0);
    let back = matrix_to_rotvec(rotvec_to_matrix(v));
    assert!((back - DVec3::new(0.0, 0.0, 4.0 - 2.0 * std::f64::consts::PI)).length() < 1e-12);
}

#[test]
fn gimbal_lock_sets_the_third_angle_to_zero_like_scipy() {
    let e = quat_to_extrinsic_euler(
        EulerOrder::ZXY,
        extrinsic_euler_to_quat(EulerOrder::ZXY, [30.0, 90.0, 0.0]),
    );
    assert_eq!(e[2], 0.0);
    assert!((e[1] - 90.0).abs() < 1e-6, "{e:?}");
    let r1 = quat_to_matrix(extrinsic_euler_to_quat(EulerOrder::ZXY, e));
    let r0 = quat_to_matrix(extrinsic_euler_to_quat(EulerOrder::ZXY, [30.0, 90.0, 0.0]));
    assert!(mat_diff(r0, r1) < 1e-6);
}

#[test]
fn the_order_of_a_joint_skips_position_channels() {
    use bvh::{Channel::*, Joint};
    let j = Joint {
        name: "Hips".into(),
        parent: None,
        offset: [0.0; 3],
        channels: vec![
            Xposition, Yposition, Zposition, Zrotation, Xrotation, Yrotation,
        ],
        first_channel: 0,
    };
    assert_eq!(EulerOrder::of_joint(&j), Some((EulerOrder::ZXY, [3, 4, 5])));
    let two = Joint {
        channels: vec![Zrotation, Xrotation],
        ..j
    };
    assert_eq!(EulerOrder::of_joint(&two), None);
}
