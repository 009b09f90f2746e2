//! parse → write → parse is the identity (bit-exact values), on real and synthetic files.

mod common;

use bvh::{Bvh, Channel, EndSite, Joint};
use common::{Rng, trinity_text};

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn assert_identical(a: &Bvh, b: &Bvh) {
    assert_eq!(a.joints(), b.joints());
    assert_eq!(a.end_sites(), b.end_sites());
    assert_eq!(a.frame_time().to_bits(), b.frame_time().to_bits());
    assert_eq!(bits(a.motion()), bits(b.motion()));
    assert_eq!(a, b);
}

#[test]
fn the_real_walk_fixture_survives_write_and_reparse() {
    let a = Bvh::from_str(include_str!("fixtures/pymo_AV_8Walk_Meredith_120fps.bvh")).unwrap();
    let text = a.to_string();
    let b = Bvh::from_str(&text).unwrap();
    assert_identical(&a, &b);
    assert!(
        text.starts_with("HIERARCHY\nROOT Hips\n{\n\tOFFSET 11.2666 35.419 -54.3259\n"),
        "{}",
        &text[..80]
    );
    assert!(text.contains("Frame Time: 0.008333\n"));
    // Written again, the text is a fixed point.
    assert_eq!(b.to_string(), text);
}

#[test]
fn a_synthetic_trinity_file_with_awkward_values_survives_bit_exactly() {
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let special = [
        0.1,
        -0.0,
        1e-300,
        5e-324,
        1.7976931348623157e308,
        123456789.125,
        1.0 / 3.0,
    ];
    let text = trinity_text(40, "0.0166667", |f, c| {
        if f == 0 {
            special[c % special.len()]
        } else {
            rng.range(-180.0, 180.0)
        }
    });
    let a = Bvh::from_str(&text).unwrap();
    assert_eq!(
        (
            a.num_frames(),
            a.num_channels(),
            a.joints().len(),
            a.end_sites().len()
        ),
        (40, 174, 57, 14)
    );
    assert_eq!(a.frame(0)[1].to_bits(), (-0.0f64).to_bits());
    let b = Bvh::from_str(&a.to_string()).unwrap();
    assert_identical(&a, &b);
    let mut bytes = Vec::new();
    b.write_to(&mut bytes).unwrap();
    assert_eq!(bytes, a.to_string().into_bytes());
}

#[test]
fn an_end_site_between_sibling_joints_keeps_its_place() {
    let text = "HIERARCHY\nROOT R\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\nEnd Site\n{\nOFFSET 1 0 0\n}\nJOINT C\n{\nOFFSET 0 1 0\n\
                CHANNELS 1 Yrotation\nEnd Site\n{\nOFFSET 0 2 0\n}\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n1 2\n";
    let a = Bvh::from_str(text).unwrap();
    assert_eq!(a.point_names(), vec!["R", "C", "R_Nub", "C_Nub"]);
    let b = Bvh::from_str(&a.to_string()).unwrap();
    assert_identical(&a, &b);
    assert!(a.to_string().contains("CHANNELS 1 Xrotation\n\tEnd Site\n"));
}

fn joint(name: &str, parent: Option<usize>, channels: Vec<Channel>, first_channel: usize) -> Joint {
    Joint {
        name: name.into(),
        parent,
        offset: [0.0, 1.0, 0.0],
        channels,
        first_channel,
    }
}

#[test]
fn new_builds_a_writable_bvh_and_rejects_inconsistent_parts() {
    let joints = vec![
        joint(
            "Root",
            None,
            vec![Channel::Zrotation, Channel::Xposition],
            0,
        ),
        joint("A", Some(0), vec![Channel::Xrotation], 2),
        joint("B", Some(0), vec![Channel::Yrotation], 3),
    ];
    let sites = vec![EndSite {
        name: "A_Nub".into(),
        parent: 1,
        offset: [0.5, 0.0, 0.0],
    }];
    let a = Bvh::new(
        joints.clone(),
        sites.clone(),
        0.05,
        vec![1.0, 2.0, 3.0, 4.0],
    )
    .unwrap();
    assert_eq!(a.num_frames(), 1);
    assert_identical(&a, &Bvh::from_str(&a.to_string()).unwrap());

    let e = |r: Result<Bvh, bvh::Error>| r.unwrap_err().to_string();
    let mut bad = joints.clone();
    bad[2].first_channel = 2;
    assert_eq!(
        e(Bvh::new(bad, sites.clone(), 0.05, vec![0.0; 4])),
        "invalid BVH: joint B: first_channel is 2, expected 3 (the channels of the joints before it)"
    );
    let mut bad = joints.clone();
    bad[1].parent = Some(2);
    assert!(
        e(Bvh::new(bad, sites.clone(), 0.05, vec![0.0; 4])).contains("joints must be in pre-order")
    );
    assert_eq!(
        e(Bvh::new(joints.clone(), sites.clone(), 0.05, vec![0.0; 5])),
        "invalid BVH: motion has 5 values, not a multiple of the 4 channels"
    );
    assert_eq!(
        e(Bvh::new(joints.clone(), sites.clone(), 0.0, vec![0.0; 4])),
        "invalid BVH: frame time must be positive and finite, found 0"
    );
    assert_eq!(
        e(Bvh::new(
            joints.clone(),
            sites.clone(),
            0.05,
            vec![0.0, f64::NAN, 0.0, 0.0]
        )),
        "invalid BVH: frame 0 channel 1: value NaN is not finite"
    );
    let mut bad = joints.clone();
    bad[0].name = "Root\n".into();
    assert!(
        e(Bvh::new(bad, sites, 0.05, vec![0.0; 4])).contains("cannot be written to a BVH file")
    );
    let far = vec![EndSite {
        name: "X".into(),
        parent: 7,
        offset: [0.0; 3],
    }];
    assert_eq!(
        e(Bvh::new(joints, far, 0.05, vec![0.0; 4])),
        "invalid BVH: end site X: parent 7 out of range (3 joints)"
    );
}
