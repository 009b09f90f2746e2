//! From body-level degrees of freedom to BVH channel values on the Trinity skeleton: the rest pose
//! (FineMotion's AVERAGE_POSE), rotations about body axes through each joint, and Euler angles that
//! stay continuous from frame to frame.

use bvh::Bvh;
use bvh::rotation::{Axis, EulerOrder, finemotion_rotvec_to_euler, matrix_to_euler};
use glam::{DMat3, DVec3};

use crate::SynthError;
use crate::gesture::{Dof, NUM_DOFS, Side};

/// The 15 upper-body joints FineMotion's features cover, in its feature order (spec §4.3, step 5:
/// the reverse of the skeleton order).
pub const FEATURE_JOINTS: [&str; 15] = [
    "LeftHand",
    "LeftForeArm",
    "LeftArm",
    "LeftShoulder",
    "RightHand",
    "RightForeArm",
    "RightArm",
    "RightShoulder",
    "Head",
    "Neck1",
    "Neck",
    "Spine3",
    "Spine2",
    "Spine1",
    "Spine",
];

/// spec §12: FineMotion's AVERAGE_POSE, raw exp-map radians (rotation vectors of the extrinsic-zxy
/// reading of the channels) in [`FEATURE_JOINTS`] order, three values per joint.
pub const AVERAGE_POSE: [f64; 45] = [
    -4.87763543e-03,
    -3.28306228e-03,
    -3.52207881e-02, // LeftHand
    2.91140693e-01,
    -1.30582738e+00,
    -2.67789574e-01, // LeftForeArm
    4.93647768e-01,
    2.97261734e-02,
    -1.03489816e+00, // LeftArm
    -1.12113014e-02,
    2.60010556e-01,
    -1.77651438e-02, // LeftShoulder
    1.04002508e-03,
    -8.69302131e-02,
    7.29609870e-03, // RightHand
    2.77519515e-01,
    1.19936582e+00,
    2.08790903e-01, // RightForeArm
    3.82341444e-01,
    6.83493300e-02,
    1.01232966e+00, // RightArm
    -2.05920467e-02,
    -2.67993718e-01,
    4.26632091e-02, // RightShoulder
    -3.06026048e-01,
    -6.61230600e-03,
    -6.86834346e-03, // Head
    -4.11315190e-02,
    -7.51190893e-02,
    -1.41461157e-02, // Neck1
    1.89925843e-01,
    -7.22872507e-03,
    -4.27592980e-03, // Neck
    3.45107884e-02,
    -2.24161020e-02,
    3.37464364e-02, // Spine3
    8.40320133e-03,
    -1.86894631e-02,
    -2.31109196e-02, // Spine2
    8.54747952e-02,
    9.69810320e-03,
    -2.45954971e-02, // Spine1
    2.53486126e-02,
    -3.35889872e-03,
    -8.27389301e-02, // Spine
];

/// How much of a trunk or head rotation each joint of the chain takes (they sum to 1).
const SPINE_SHARE: [(&str, f64); 4] = [
    ("Spine", 0.2),
    ("Spine1", 0.25),
    ("Spine2", 0.25),
    ("Spine3", 0.3),
];
const HEAD_SHARE: [(&str, f64); 3] = [("Neck", 0.3), ("Neck1", 0.2), ("Head", 0.5)];
/// Elbow flexion is kept inside this range (degrees between upper arm and forearm directions).
const ELBOW_RANGE_DEG: (f64, f64) = (5.0, 150.0);

/// One animated joint: where its channels are and its rest rotations.
#[derive(Debug, Clone)]
struct RigJoint {
    joint: usize,
    /// Columns of its three rotation channels, in file order, and their order.
    columns: [usize; 3],
    order: EulerOrder,
    rest_local: DMat3,
    /// Global rotation of the parent in the rest pose: turns body-axis rotations into local ones.
    parent_rest_global: DMat3,
}

impl RigJoint {
    /// Local rotation after turning the joint by `world` about body axes through it.
    fn turned(&self, world: DMat3) -> DMat3 {
        self.parent_rest_global.transpose() * world * self.parent_rest_global * self.rest_local
    }
}

/// An arm: its four joints and the elbow's hinge.
#[derive(Debug, Clone)]
struct RigArm {
    side: Side,
    shoulder: RigJoint,
    arm: RigJoint,
    forearm: RigJoint,
    hand: RigJoint,
    /// Hinge axis of the elbow in the upper arm's frame, and the same axis in the forearm's frame.
    hinge_in_arm: DVec3,
    hinge_in_forearm: DVec3,
    /// Rest flexion, degrees between the upper arm and forearm directions.
    rest_flexion: f64,
}

/// The Trinity skeleton prepared for posing: the template, its base frame with the rest pose, and the
/// animated joints.
#[derive(Debug, Clone)]
pub struct Rig {
    template: Bvh,
    base: Vec<f64>,
    spine: Vec<(RigJoint, f64)>,
    head: Vec<(RigJoint, f64)>,
    arms: [RigArm; 2],
}

impl Rig {
    /// Prepare `template` (a Trinity-skeleton BVH; its first frame gives every channel that is not
    /// animated); fails if it is not the Trinity skeleton (see
    /// [`bvh::features::check_trinity_skeleton`]) or has no frame.
    pub fn new(template: &Bvh) -> Result<Rig, SynthError> {
        bvh::features::check_trinity_skeleton(template)
            .map_err(|e| SynthError::Template(e.to_string()))?;
        if template.num_frames() == 0 {
            return Err(SynthError::Template(
                "it has no motion frame to take the fixed channels from".into(),
            ));
        }
        let mut base = template.frame(0).to_vec();
        let mut columns_of = std::collections::HashMap::new();
        for (k, name) in FEATURE_JOINTS.iter().enumerate() {
            let j = template
                .joint_index(name)
                .ok_or_else(|| SynthError::Template(format!("joint {name} is missing")))?;
            let joint = &template.joints()[j];
            let rot: Vec<(usize, Axis)> = joint
                .channels
                .iter()
                .enumerate()
                .filter(|(_, c)| c.is_rotation())
                .map(|(i, c)| (joint.first_channel + i, Axis::from_index(c.axis())))
                .collect();
            let order = match rot.as_slice() {
                [a, b, c] => EulerOrder::from_axes([a.1, b.1, c.1]),
                _ => None,
            };
            let Some(order) = order else {
                let names: Vec<&str> = joint.channels.iter().map(|c| c.name()).collect();
                return Err(SynthError::Template(format!(
                    "joint {name} has channels [{}], expected three rotations about distinct axes",
                    names.join(" ")
                )));
            };
            // spec §4.4 step 3: FineMotion writes its features back as extrinsic Euler angles in the
            // channel order; doing the same gives the channel values its AVERAGE_POSE stands for.
            let v = &AVERAGE_POSE[3 * k..3 * k + 3];
            let rest = finemotion_rotvec_to_euler(order, DVec3::new(v[0], v[1], v[2]));
            for (i, &(col, _)) in rot.iter().enumerate() {
                base[col] = rest[i];
            }
            columns_of.insert(*name, ([rot[0].0, rot[1].0, rot[2].0], order, j));
        }

        let globals = global_rotations(template, &base);
        let rig_joint = |name: &str| -> RigJoint {
            let (columns, order, joint) = columns_of[name];
            let parent_rest_global = template.joints()[joint]
                .parent
                .map_or(DMat3::IDENTITY, |p| globals[p]);
            RigJoint {
                joint,
                columns,
                order,
                rest_local: template.local_rotation(joint, &base),
                parent_rest_global,
            }
        };
        let arm = |side: Side| -> Result<RigArm, SynthError> {
            let prefix = if side == Side::Right { "Right" } else { "Left" };
            let (arm, forearm, hand) = (
                rig_joint(&format!("{prefix}Arm")),
                rig_joint(&format!("{prefix}ForeArm")),
                rig_joint(&format!("{prefix}Hand")),
            );
            let offset = |j: usize| DVec3::from_array(template.joints()[j].offset);
            let upper_dir = offset(forearm.joint).normalize_or_zero();
            let fore_dir = (forearm.rest_local * offset(hand.joint)).normalize_or_zero();
            let hinge = upper_dir.cross(fore_dir);
            if upper_dir == DVec3::ZERO || fore_dir == DVec3::ZERO || hinge.length() < 1e-6 {
                return Err(SynthError::Template(format!(
                    "the {prefix} arm's bones have zero length or the rest elbow is straight; no elbow hinge"
                )));
            }
            let hinge_in_arm = hinge.normalize();
            Ok(RigArm {
                side,
                shoulder: rig_joint(&format!("{prefix}Shoulder")),
                hinge_in_forearm: forearm.rest_local.transpose() * hinge_in_arm,
                rest_flexion: upper_dir.dot(fore_dir).clamp(-1.0, 1.0).acos().to_degrees(),
                hinge_in_arm,
                arm,
                forearm,
                hand,
            })
        };
        Ok(Rig {
            spine: SPINE_SHARE
                .iter()
                .map(|&(n, w)| (rig_joint(n), w))
                .collect(),
            head: HEAD_SHARE.iter().map(|&(n, w)| (rig_joint(n), w)).collect(),
            arms: [arm(Side::Right)?, arm(Side::Left)?],
            template: template.clone(),
            base,
        })
    }

    /// The template with every frame of `plan` posed, at `fps` frames per second.
    pub fn animate(&self, plan: &[[f64; NUM_DOFS]], fps: f64) -> Result<Bvh, SynthError> {
        let mut motion = Vec::with_capacity(plan.len() * self.base.len());
        let mut previous: Option<Vec<f64>> = None;
        for dofs in plan {
            let mut frame = self.base.clone();
            self.pose(&mut frame, dofs, previous.as_deref());
            motion.extend_from_slice(&frame);
            previous = Some(frame);
        }
        self.template
            .with_motion(1.0 / fps, motion)
            .map_err(|e| SynthError::Template(e.to_string()))
    }

    /// Write the channels of the 15 joints for one frame of DOF values.
    fn pose(&self, frame: &mut [f64], dofs: &[f64; NUM_DOFS], previous: Option<&[f64]>) {
        let d = |dof: Dof| dofs[dof.index()].to_radians();
        // Body axes: +X the character's left, +Y up, +Z forward (the Trinity skeleton faces +Z).
        let trunk = |pitch: f64, yaw: f64, roll: f64, share: f64| {
            DMat3::from_rotation_y(yaw * share)
                * DMat3::from_rotation_x(pitch * share)
                * DMat3::from_rotation_z(-roll * share)
        };
        for (joint, share) in &self.spine {
            let world = trunk(
                d(Dof::SpinePitch),
                d(Dof::SpineYaw),
                d(Dof::SpineRoll),
                *share,
            );
            set(frame, joint, joint.turned(world), previous);
        }
        for (joint, share) in &self.head {
            let world = trunk(d(Dof::HeadPitch), d(Dof::HeadYaw), d(Dof::HeadRoll), *share);
            set(frame, joint, joint.turned(world), previous);
        }
        for arm in &self.arms {
            let side = arm.side;
            // Right-side bones turn outwards and upwards about −Z, left-side ones about +Z.
            let out = if side == Side::Right { -1.0 } else { 1.0 };
            let shrug = DMat3::from_rotation_z(out * d(Dof::Shrug(side)));
            set(frame, &arm.shoulder, arm.shoulder.turned(shrug), previous);
            let swing = DMat3::from_rotation_z(out * d(Dof::Spread(side)))
                * DMat3::from_rotation_x(-d(Dof::Lift(side)));
            set(frame, &arm.arm, arm.arm.turned(swing), previous);
            let (lo, hi) = ELBOW_RANGE_DEG;
            let flex =
                dofs[Dof::Elbow(side).index()].clamp(lo - arm.rest_flexion, hi - arm.rest_flexion);
            let elbow = DMat3::from_axis_angle(arm.hinge_in_arm, flex.to_radians())
                * arm.forearm.rest_local;
            set(frame, &arm.forearm, elbow, previous);
            let wrist = DMat3::from_axis_angle(arm.hinge_in_forearm, d(Dof::Wrist(side)))
                * arm.hand.rest_local;
            set(frame, &arm.hand, wrist, previous);
        }
    }
}

/// Write `local` into the joint's rotation channels (intrinsic, the BVH meaning), choosing among the
/// equivalent angle triples the one nearest to the previous frame so that the curves never jump by
/// 360° or flip branch.
fn set(frame: &mut [f64], joint: &RigJoint, local: DMat3, previous: Option<&[f64]>) {
    let angles = matrix_to_euler(joint.order, local);
    let chosen = match previous {
        None => angles,
        Some(prev) => {
            let p = joint.columns.map(|c| prev[c]);
            let near = |a: [f64; 3]| [0, 1, 2].map(|i| unwrap_near(a[i], p[i]));
            let dist = |a: &[f64; 3]| (0..3).map(|i| (a[i] - p[i]).abs()).sum::<f64>();
            // Tait–Bryan angles (a, b, c) and (a + 180°, 180° − b, c + 180°) are the same rotation.
            let (first, second) = (
                near(angles),
                near([angles[0] + 180.0, 180.0 - angles[1], angles[2] + 180.0]),
            );
            if dist(&first) <= dist(&second) {
                first
            } else {
                second
            }
        }
    };
    for (col, v) in joint.columns.iter().zip(chosen) {
        frame[*col] = v;
    }
}

/// `v` plus the multiple of 360° that brings it nearest to `reference`.
fn unwrap_near(v: f64, reference: f64) -> f64 {
    v + 360.0 * ((reference - v) / 360.0).round()
}

/// Global rotation of every joint for one frame of channel values.
fn global_rotations(bvh: &Bvh, values: &[f64]) -> Vec<DMat3> {
    let mut globals: Vec<DMat3> = Vec::with_capacity(bvh.joints().len());
    for (j, joint) in bvh.joints().iter().enumerate() {
        let local = bvh.local_rotation(j, values);
        globals.push(joint.parent.map_or(local, |p| globals[p] * local));
    }
    globals
}
