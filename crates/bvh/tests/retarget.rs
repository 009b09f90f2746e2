//! Retargeting onto the humanoid: every mapped bone points where its Trinity counterpart does,
//! measured by forward kinematics of the written and re-parsed target file, independently of the
//! retargeter's own arithmetic.

use bvh::features::trinity_template;
use bvh::retarget::{BoneMap, HumanBone, Retargeter, humanoid_skeleton};
use bvh::{Bvh, Channel};
use glam::{DMat3, DVec3};

/// World rotation matrices of every joint of one frame (chained local rotations).
fn world_rotations(bvh: &Bvh, values: &[f64]) -> Vec<DMat3> {
    let mut out: Vec<DMat3> = Vec::new();
    for (j, joint) in bvh.joints().iter().enumerate() {
        let r = bvh.local_rotation(j, values);
        out.push(joint.parent.map_or(r, |p| out[p] * r));
    }
    out
}

/// Trinity frames with every rotation channel random in ±`deg` degrees and the root moving.
fn random_trinity(frames: usize, deg: f64, seed: u64) -> Bvh {
    let mut g = rng::SplitMix64::new(seed);
    let value = |c: Channel| {
        if c.is_rotation() {
            g.range(-deg, deg)
        } else {
            g.range(-50.0, 50.0)
        }
    };
    trinity_template()
        .with_motion_from(frames, 0.05, value)
        .unwrap()
}

/// Largest angle (degrees) between each mapped bone's direction in `source` and in `target`,
/// frame by frame, with the bone it came from: a bone with a mapped child points at it; a leaf
/// (Head, finger tips) points along its rest direction turned by the joint's world rotation.
fn worst_direction_error(source: &Bvh, target: &Bvh) -> (f64, String) {
    let (sm, tm) = (
        BoneMap::from_names(source).unwrap(),
        BoneMap::from_names(target).unwrap(),
    );
    let sp = source.world_positions();
    let tp = target.world_positions();
    let nj = target.joints().len();
    let mut worst = (0.0f64, String::new());
    for f in 0..source.num_frames() {
        let (s_pos, t_pos) = (sp.frame(f), tp.frame(f));
        let s_rot = world_rotations(source, source.frame(f));
        for (bone, tj) in tm.mapped() {
            let Some(sj) = sm.joint(bone) else { continue };
            // the target's own segment: to the joint of its first mapped child, or its end site
            let child = HumanBone::all()
                .filter(|c| c.parent() == Some(bone))
                .find_map(|c| tm.joint(c).map(|t| (c, t)));
            let aim_child = match bone.name() {
                n if n.ends_with("Hand") => {
                    HumanBone::from_name(&format!("{}MiddleProximal", &n[..n.len() - 4]))
                }
                "UpperChest" => HumanBone::from_name("Neck"),
                _ => child.map(|c| c.0),
            };
            let (t_dir, s_dir) = match aim_child.and_then(|c| Some((tm.joint(c)?, sm.joint(c)?))) {
                Some((tc, sc)) => (
                    DVec3::from_array(t_pos[tc]) - DVec3::from_array(t_pos[tj]),
                    DVec3::from_array(s_pos[sc]) - DVec3::from_array(s_pos[sj]),
                ),
                None => {
                    let e = target
                        .end_sites()
                        .iter()
                        .position(|e| e.parent == tj)
                        .expect("a leaf bone ends in an end site");
                    let rest = DVec3::from_array(target.end_sites()[e].offset);
                    (
                        DVec3::from_array(t_pos[nj + e]) - DVec3::from_array(t_pos[tj]),
                        s_rot[sj] * rest,
                    )
                }
            };
            let angle = t_dir.angle_between(s_dir).to_degrees();
            if angle > worst.0 {
                worst = (angle, format!("{bone} in frame {f}"));
            }
        }
    }
    worst
}

#[test]
fn the_rest_pose_maps_to_the_t_pose() {
    let trinity = trinity_template();
    let rest = trinity
        .with_motion(0.05, {
            let mut row = vec![0.0; trinity.num_channels()];
            row[..3].copy_from_slice(&trinity.joints()[0].offset);
            row
        })
        .unwrap();
    let out = Retargeter::to_humanoid(&trinity)
        .unwrap()
        .retarget(&rest)
        .unwrap();
    let hum = humanoid_skeleton();
    for j in hum.joints() {
        for (k, c) in j.channels.iter().enumerate() {
            let v = out.frame(0)[j.first_channel + k];
            if c.is_rotation() {
                assert!(v.abs() < 1e-9, "{} {c}: {v}° at rest", j.name);
            }
        }
    }
    // rest hips where the Trinity hips are
    assert_eq!(out.world_positions_at(0)[0], rest.world_positions_at(0)[0]);
}

#[test]
fn every_bone_points_as_in_the_source_after_a_file_round_trip() {
    let source = random_trinity(40, 90.0, 7);
    let r = Retargeter::to_humanoid(&source).unwrap();
    let written = r.retarget(&source).unwrap().to_bytes();
    let target = Bvh::from_bytes(&written).unwrap();
    assert_eq!(target.num_frames(), 40);
    let (worst, at) = worst_direction_error(&source, &target);
    // the file keeps 6 significant digits; 1° is the bound
    assert!(worst < 1e-3, "worst bone direction error {worst}° ({at})");
    // and the hips follow the root
    for f in 0..40 {
        let (a, b) = (
            source.world_positions_at(f)[0],
            target.world_positions_at(f)[0],
        );
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() < 1e-3, "frame {f}: hips {a:?} vs {b:?}");
        }
    }
}

#[test]
fn onto_a_template_with_other_proportions_names_and_extra_joints() {
    // A Mixamo-named T-pose with a second spine joint, a twist joint on the forearm the map does
    // not know, arms 10 % longer and the chest tilted: directions still match.
    let text = "HIERARCHY\nROOT mixamorig:Hips\n{\n OFFSET 0 100 0\n CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation\n \
        JOINT mixamorig:Spine\n {\n  OFFSET 0 10 0\n  CHANNELS 3 Xrotation Yrotation Zrotation\n  \
        JOINT mixamorig:Spine1\n  {\n   OFFSET 0 12 2\n   CHANNELS 3 Xrotation Yrotation Zrotation\n   \
        JOINT mixamorig:Spine2\n   {\n    OFFSET 0 12 0\n    CHANNELS 3 Xrotation Yrotation Zrotation\n    \
        JOINT mixamorig:Neck\n    {\n     OFFSET 0 14 0\n     CHANNELS 3 Xrotation Yrotation Zrotation\n     \
        JOINT mixamorig:Head\n     {\n      OFFSET 0 10 0\n      CHANNELS 3 Xrotation Yrotation Zrotation\n      \
        End Site\n      {\n       OFFSET 0 20 0\n      }\n     }\n    }\n    \
        JOINT mixamorig:LeftShoulder\n    {\n     OFFSET 5 10 0\n     CHANNELS 3 Xrotation Yrotation Zrotation\n     \
        JOINT mixamorig:LeftArm\n     {\n      OFFSET 20 0 0\n      CHANNELS 3 Xrotation Yrotation Zrotation\n      \
        JOINT mixamorig:LeftForeArm\n      {\n       OFFSET 32 0 0\n       CHANNELS 3 Xrotation Yrotation Zrotation\n       \
        JOINT LeftForeArmTwist\n       {\n        OFFSET 14 0 0\n        CHANNELS 3 Xrotation Yrotation Zrotation\n        \
        JOINT mixamorig:LeftHand\n        {\n         OFFSET 14 0 0\n         CHANNELS 3 Xrotation Yrotation Zrotation\n         \
        End Site\n         {\n          OFFSET 18 0 0\n         }\n        }\n       }\n      }\n     }\n    }\n    \
        JOINT mixamorig:RightShoulder\n    {\n     OFFSET -5 10 0\n     CHANNELS 3 Xrotation Yrotation Zrotation\n     \
        JOINT mixamorig:RightArm\n     {\n      OFFSET -20 0 0\n      CHANNELS 3 Xrotation Yrotation Zrotation\n      \
        JOINT mixamorig:RightForeArm\n      {\n       OFFSET -28 0 0\n       CHANNELS 3 Xrotation Yrotation Zrotation\n       \
        JOINT mixamorig:RightHand\n       {\n        OFFSET -27 0 0\n        CHANNELS 3 Xrotation Yrotation Zrotation\n        \
        End Site\n        {\n         OFFSET -18 0 0\n        }\n       }\n      }\n     }\n    }\n   }\n  }\n }\n}\n\
        MOTION\nFrames: 1\nFrame Time: 0.05\n0 100 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0\n";
    let template: Bvh = text.parse().unwrap();
    let tm = BoneMap::from_names(&template).unwrap();
    assert_eq!(
        tm.joint(HumanBone::from_name("Chest").unwrap()),
        template.joint_index("mixamorig:Spine1")
    );
    assert_eq!(
        tm.joint(HumanBone::from_name("LeftThumbProximal").unwrap()),
        None
    );
    let source = random_trinity(30, 60.0, 11);
    let sm = BoneMap::from_names(&source).unwrap();
    let r = Retargeter::new(&source, &sm, &template, &tm, 1.0).unwrap();
    let target = Bvh::from_bytes(&r.retarget(&source).unwrap().to_bytes()).unwrap();
    let (worst, at) = worst_direction_error(&source, &target);
    assert!(worst < 1e-3, "worst bone direction error {worst}° ({at})");
    // the joint the map does not know keeps its rest rotation
    let twist = target.joint_index("LeftForeArmTwist").unwrap();
    let first = target.joints()[twist].first_channel;
    assert!(target.frames().all(|f| f[first..first + 3] == [0.0; 3]));
}

#[test]
fn maps_name_their_mistakes() {
    let t = humanoid_skeleton();
    let err = BoneMap::from_pairs(&t, [("Hips", "Hips"), ("Elbow", "LeftLowerArm")]).unwrap_err();
    assert!(
        err.to_string().contains("\"Elbow\" is not a humanoid bone"),
        "{err}"
    );
    let err = BoneMap::from_pairs(&t, [("Hips", "Hips"), ("Head", "Nose")]).unwrap_err();
    assert!(err.to_string().contains("joint \"Nose\""), "{err}");
    let err = BoneMap::from_pairs(&t, [("Spine", "Spine")]).unwrap_err();
    assert!(err.to_string().contains("Hips"), "{err}");
    // a hand that hangs from the head
    let err = BoneMap::from_pairs(
        &t,
        [("Hips", "Hips"), ("Head", "Head"), ("LeftHand", "Head")],
    )
    .unwrap_err();
    assert!(err.to_string().contains("plays both"), "{err}");
    let err = BoneMap::from_pairs(
        &t,
        [("Hips", "Hips"), ("Neck", "Neck"), ("LeftHand", "Head")],
    )
    .unwrap_err();
    assert!(err.to_string().contains("humanoid parent"), "{err}");
}

#[test]
fn the_humanoid_skeleton_has_every_bone_once_and_trinitys_proportions() {
    let h = humanoid_skeleton();
    let map = BoneMap::from_names(&h).unwrap();
    assert_eq!(map.mapped().count(), bvh::retarget::NUM_BONES);
    assert_eq!(h.joints().len(), bvh::retarget::NUM_BONES);
    // arm span: Trinity's, wrist to wrist
    let t = trinity_template();
    let span = |b: &Bvh, l: &str, r: &str| {
        let p = b.world_positions_at(0);
        let (l, r) = (b.joint_index(l).unwrap(), b.joint_index(r).unwrap());
        DVec3::from_array(p[l]).distance(DVec3::from_array(p[r]))
    };
    let zero = |b: &Bvh| {
        let mut row = vec![0.0; b.num_channels()];
        row[..3].copy_from_slice(&b.joints()[0].offset);
        b.with_motion(0.05, row).unwrap()
    };
    let (h0, t0) = (zero(&h), zero(&t));
    let a = span(&h0, "LeftHand", "RightHand");
    let b = span(&t0, "LeftHand", "RightHand");
    assert!((a - b).abs() < 1e-9, "{a} vs {b}");
}
