//! FineMotion's motion-feature pipeline (pymo semantics, spec §4.3–§4.4): BVH at any frame rate →
//! (N, 45) exp-map features at 20 fps, and features → a full-skeleton BVH at 20 fps.

use glam::DVec3;

use crate::error::Error;
use crate::rotation::{EulerOrder, finemotion_euler_to_rotvec, finemotion_rotvec_to_euler};
use crate::types::Bvh;

/// Frame rate of the features and of decoded motion.
pub const TARGET_FPS: u32 = 20;

/// Number of feature columns.
pub const NUM_FEATURES: usize = 45;

/// The 15 joints whose rotations are the features, in skeleton order (spec §4.3 step 4; the 16th
/// selected joint, Hips, is zeroed and removed as constant).
pub const FEATURE_JOINTS: [&str; 15] = [
    "Spine",
    "Spine1",
    "Spine2",
    "Spine3",
    "Neck",
    "Neck1",
    "Head",
    "RightShoulder",
    "RightArm",
    "RightForeArm",
    "RightHand",
    "LeftShoulder",
    "LeftArm",
    "LeftForeArm",
    "LeftHand",
];

/// The root joint the pipeline zeroes (hip-centric root, spec §4.3 step 2).
pub const ROOT_JOINT: &str = "Hips";

/// The 45 feature columns in the original's order: joints reversed (LeftHand … Spine), each
/// α β γ = rotation-vector x, y, z in radians (spec §4.3 step 5: every joint inserts at column 0).
pub const FEATURE_COLUMNS: [&str; NUM_FEATURES] = [
    "LeftHand_alpha",
    "LeftHand_beta",
    "LeftHand_gamma",
    "LeftForeArm_alpha",
    "LeftForeArm_beta",
    "LeftForeArm_gamma",
    "LeftArm_alpha",
    "LeftArm_beta",
    "LeftArm_gamma",
    "LeftShoulder_alpha",
    "LeftShoulder_beta",
    "LeftShoulder_gamma",
    "RightHand_alpha",
    "RightHand_beta",
    "RightHand_gamma",
    "RightForeArm_alpha",
    "RightForeArm_beta",
    "RightForeArm_gamma",
    "RightArm_alpha",
    "RightArm_beta",
    "RightArm_gamma",
    "RightShoulder_alpha",
    "RightShoulder_beta",
    "RightShoulder_gamma",
    "Head_alpha",
    "Head_beta",
    "Head_gamma",
    "Neck1_alpha",
    "Neck1_beta",
    "Neck1_gamma",
    "Neck_alpha",
    "Neck_beta",
    "Neck_gamma",
    "Spine3_alpha",
    "Spine3_beta",
    "Spine3_gamma",
    "Spine2_alpha",
    "Spine2_beta",
    "Spine2_gamma",
    "Spine1_alpha",
    "Spine1_beta",
    "Spine1_gamma",
    "Spine_alpha",
    "Spine_beta",
    "Spine_gamma",
];

/// (N, 45) FineMotion motion features at 20 fps, row-major, columns as [`FEATURE_COLUMNS`].
#[derive(Debug, Clone, PartialEq)]
pub struct ExpMapFeatures {
    data: Vec<f64>,
}

impl ExpMapFeatures {
    /// Wrap row-major values; the length must be a multiple of 45 and every value finite.
    pub fn new(data: Vec<f64>) -> Result<ExpMapFeatures, Error> {
        if !data.len().is_multiple_of(NUM_FEATURES) {
            return Err(Error::Shape(format!(
                "motion features need {NUM_FEATURES} columns, but {} values are not a whole number of rows",
                data.len()
            )));
        }
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(Error::Shape(format!(
                "feature frame {} column {} ({}) is not finite: {}",
                i / NUM_FEATURES,
                i % NUM_FEATURES,
                FEATURE_COLUMNS[i % NUM_FEATURES],
                data[i]
            )));
        }
        Ok(ExpMapFeatures { data })
    }

    /// Number of frames N.
    pub fn num_frames(&self) -> usize {
        self.data.len() / NUM_FEATURES
    }

    /// The 45 values of frame `i`.
    pub fn frame(&self, i: usize) -> &[f64] {
        &self.data[i * NUM_FEATURES..(i + 1) * NUM_FEATURES]
    }

    /// All values, N × 45 row-major.
    pub fn as_slice(&self) -> &[f64] {
        &self.data
    }

    /// The values, N × 45 row-major.
    pub fn into_vec(self) -> Vec<f64> {
        self.data
    }

    /// Shape `[N, 45]`, as written to `.npy`.
    pub fn shape(&self) -> [usize; 2] {
        [self.num_frames(), NUM_FEATURES]
    }
}

/// pymo's `DownSampler(tgt_fps, keep_all=False)` (spec §4.3 step 1): with
/// orig_fps = round(1 / frame_time) (ties to even, as Python's `round`) and
/// rate = orig_fps / target_fps, keep frames 0, rate, 2·rate, … of `values[0:-1:rate]`, i.e.
/// never the last frame (even at rate 1), and set the frame time to 1 / target_fps.
///
/// pymo only prints a message when orig_fps is not a multiple of target_fps and then goes on
/// with the wrong rate; this is refused here.
pub fn downsample(bvh: &Bvh, target_fps: u32) -> Result<Bvh, Error> {
    let orig = (1.0 / bvh.frame_time()).round_ties_even();
    if target_fps == 0 {
        return Err(Error::Invalid(
            "the target frame rate must be positive".into(),
        ));
    }
    if !(orig >= 1.0 && orig <= u32::MAX as f64) {
        return Err(Error::Invalid(format!(
            "frame time {} s rounds to {orig} fps, which cannot be down-sampled",
            bvh.frame_time()
        )));
    }
    let orig = orig as u32;
    if !orig.is_multiple_of(target_fps) {
        return Err(Error::Invalid(format!(
            "cannot down-sample {orig} fps to {target_fps} fps: {target_fps} does not divide {orig}"
        )));
    }
    let rate = (orig / target_fps) as usize;
    let n = bvh.num_frames();
    let c = bvh.num_channels();
    let mut motion = Vec::with_capacity(n.saturating_sub(1).div_ceil(rate) * c);
    for f in (0..n.saturating_sub(1)).step_by(rate) {
        motion.extend_from_slice(bvh.frame(f));
    }
    bvh.with_motion(1.0 / target_fps as f64, motion)
}

/// pymo's `RootTransformer('hip_centric')` (spec §4.3 step 2): the root's X/Y/Z position and
/// rotation channels become 0 in every frame.
pub fn hip_centric(bvh: &Bvh) -> Result<Bvh, Error> {
    let root = root_index(bvh)?;
    let j = &bvh.joints()[root];
    let cols: Vec<usize> = (j.first_channel..j.first_channel + j.channels.len()).collect();
    let mut motion = bvh.motion().to_vec();
    for frame in motion.chunks_exact_mut(bvh.num_channels()) {
        for &c in &cols {
            frame[c] = 0.0;
        }
    }
    bvh.with_motion(bvh.frame_time(), motion)
}

fn root_index(bvh: &Bvh) -> Result<usize, Error> {
    bvh.joint_index(ROOT_JOINT)
        .ok_or_else(|| Error::Invalid(format!("the skeleton has no root joint named {ROOT_JOINT} (FineMotion needs the Trinity skeleton)")))
}

/// How far a joint's `OFFSET` may lie from the Trinity skeleton's, as a fraction of that offset's
/// length plus an absolute allowance in its units (cm): enough for rounding and re-exported files
/// of the same skeleton, far below the differences between other skeletons' bones.
const OFFSET_TOLERANCE: (f64, f64) = (0.2, 1.0);

/// Check that `bvh` is the Trinity skeleton as far as FineMotion's features reach: `Hips` is a root,
/// each of the 15 feature joints has the Trinity parent, one rotation channel per axis and an
/// `OFFSET` within [`OFFSET_TOLERANCE`] of the Trinity one. The names alone are not enough: other
/// skeletons (ZEGGS, Mixamo, …) use the same names on other bones, and the features would give
/// meaningless poses there. The error names the first joint that differs.
pub fn check_trinity_skeleton(bvh: &Bvh) -> Result<(), Error> {
    static TRINITY: std::sync::OnceLock<Bvh> = std::sync::OnceLock::new();
    let trinity = TRINITY.get_or_init(trinity_template);
    let mismatch = |what: String| Err(Error::NotTrinity(what));
    let Some(root) = bvh.joint_index(ROOT_JOINT) else {
        return mismatch(format!("it has no joint named {ROOT_JOINT}"));
    };
    if bvh.joints()[root].parent.is_some() {
        return mismatch(format!("{ROOT_JOINT} is not the root joint"));
    }
    let parent_name = |b: &Bvh, j: usize| b.joints()[j].parent.map(|p| b.joints()[p].name.clone());
    for name in FEATURE_JOINTS {
        let Some(j) = bvh.joint_index(name) else {
            return mismatch(format!("it has no joint named {name}"));
        };
        let t = trinity
            .joint_index(name)
            .expect("the Trinity template has every feature joint");
        let (parent, expected) = (parent_name(bvh, j), parent_name(trinity, t));
        if parent != expected {
            return mismatch(format!(
                "joint {name} hangs from {}, in the Trinity skeleton from {}",
                parent.as_deref().unwrap_or("nothing (it is a root)"),
                expected.as_deref().unwrap_or("nothing")
            ));
        }
        let joint = &bvh.joints()[j];
        if EulerOrder::of_joint(joint).is_none() {
            return mismatch(format!(
                "joint {name} needs one rotation channel per axis, it has {:?}",
                joint.channels
            ));
        }
        let (found, want) = (
            DVec3::from(joint.offset),
            DVec3::from(trinity.joints()[t].offset),
        );
        let allowed = OFFSET_TOLERANCE.0 * want.length() + OFFSET_TOLERANCE.1;
        if (found - want).length() > allowed {
            return mismatch(format!(
                "joint {name} has OFFSET {} {} {}, the Trinity skeleton {} {} {} (more than {allowed:.2} apart)",
                joint.offset[0], joint.offset[1], joint.offset[2], want.x, want.y, want.z
            ));
        }
    }
    Ok(())
}

/// Index, Euler order and frame columns of each feature joint, in [`FEATURE_JOINTS`] order.
fn feature_joints(bvh: &Bvh) -> Result<Vec<(EulerOrder, [usize; 3])>, Error> {
    FEATURE_JOINTS
        .iter()
        .map(|&name| {
            let j = bvh.joint_index(name).ok_or_else(|| {
                Error::Invalid(format!("the skeleton has no joint named {name} (FineMotion features need the Trinity skeleton)"))
            })?;
            let joint = &bvh.joints()[j];
            let (order, cols) = EulerOrder::of_joint(joint).ok_or_else(|| {
                Error::Invalid(format!("joint {name} needs one rotation channel per axis, it has {:?}", joint.channels))
            })?;
            Ok((order, cols.map(|c| joint.first_channel + c)))
        })
        .collect()
}

/// Column of the first feature of `FEATURE_JOINTS[k]` (joints appear reversed, spec §4.3 step 5).
fn feature_column(k: usize) -> usize {
    (FEATURE_JOINTS.len() - 1 - k) * 3
}

/// BVH at any rate (a multiple of 20 fps) → FineMotion features: down-sample to 20 fps, zero the
/// root, take the 15 joints' Euler angles in channel order and turn each into the rotation vector of
/// scipy's extrinsic `from_euler(order.lower())`. The constant Hips columns (all 0 after zeroing) are
/// left out as the fitted `ConstantsRemover` does; `fix_rotvec` is a no-op on scipy's rotation
/// vectors (spec §4.3 step 5) and is not repeated.
pub fn encode(bvh: &Bvh) -> Result<ExpMapFeatures, Error> {
    check_trinity_skeleton(bvh)?;
    let joints = feature_joints(bvh)?;
    let down = downsample(bvh, TARGET_FPS).map_err(|e| {
        Error::Invalid(format!(
            "{e}; FineMotion's features are taken at {TARGET_FPS} fps from motion at a multiple of it \
             (the GENEA data is at 60 fps), so resample the motion to 20, 60 or 120 fps first"
        ))
    })?;
    // Zeroing the root changes only Hips columns, none of which is a feature, so the features are
    // computed from the down-sampled frames directly.
    let mut data = Vec::with_capacity(down.num_frames() * NUM_FEATURES);
    for frame in down.frames() {
        let row = data.len();
        data.resize(row + NUM_FEATURES, 0.0);
        for (k, (order, cols)) in joints.iter().enumerate() {
            let rv = finemotion_euler_to_rotvec(*order, cols.map(|c| frame[c]));
            let at = row + feature_column(k);
            data[at..at + 3].copy_from_slice(&rv.to_array());
        }
    }
    ExpMapFeatures::new(data)
}

/// Features → a BVH of the template's skeleton at 20 fps (spec §4.4): each feature joint gets the
/// Euler angles of scipy's `from_rotvec(v).as_euler(order.lower())` (first and third in
/// [−180, 180], middle in [−90, 90]), the root's channels are 0, and every other channel keeps the
/// value of the template's first frame (FineMotion's fitted fill values for the shipped template).
pub fn decode(features: &ExpMapFeatures, template: &Bvh) -> Result<Bvh, Error> {
    let mut motion = Vec::new();
    Decoder::new(template)?.rows(features, &mut motion);
    template.with_motion(1.0 / TARGET_FPS as f64, motion)
}

/// [`decode`] prepared once for a template (skeleton checked, columns found), for motion that
/// comes in pieces: [`Decoder::rows`] appends the channel rows of some frames, the same values
/// [`decode`] gives them.
#[derive(Debug, Clone)]
pub struct Decoder<'t> {
    template: &'t Bvh,
    root: usize,
    joints: Vec<(EulerOrder, [usize; 3])>,
}

impl<'t> Decoder<'t> {
    /// Check `template` (the Trinity skeleton, with a frame of fill values) and find its columns.
    pub fn new(template: &'t Bvh) -> Result<Self, Error> {
        check_trinity_skeleton(template)?;
        let root = root_index(template)?;
        let joints = feature_joints(template)?;
        if template.num_frames() == 0 {
            return Err(Error::Invalid(
                "the template has no frame to take the fill values from".into(),
            ));
        }
        Ok(Decoder {
            template,
            root,
            joints,
        })
    }

    /// Append the template's channel rows for every frame of `features` to `motion`.
    pub fn rows(&self, features: &ExpMapFeatures, motion: &mut Vec<f64>) {
        let template = self.template;
        let fill = template.frame(0);
        let r = &template.joints()[self.root];
        let c = template.num_channels();
        motion.reserve(features.num_frames() * c);
        for f in 0..features.num_frames() {
            let feats = features.frame(f);
            let row = motion.len();
            motion.extend_from_slice(fill);
            let out = &mut motion[row..row + c];
            for v in &mut out[r.first_channel..r.first_channel + r.channels.len()] {
                *v = 0.0;
            }
            for (k, (order, cols)) in self.joints.iter().enumerate() {
                let at = feature_column(k);
                let euler = finemotion_rotvec_to_euler(
                    *order,
                    DVec3::new(feats[at], feats[at + 1], feats[at + 2]),
                );
                for (i, &col) in cols.iter().enumerate() {
                    out[col] = euler[i];
                }
            }
        }
    }
}

/// What pymo's `JointSelector.fit` stores, as a template: a one-frame BVH of `first_file`'s skeleton
/// holding its first 20-fps frame with the root zeroed (spec §4.3 step 4; the fill values depend
/// on which file the original saw first).
pub fn fit_template(first_file: &Bvh) -> Result<Bvh, Error> {
    let down = hip_centric(&downsample(first_file, TARGET_FPS)?)?;
    if down.num_frames() == 0 {
        return Err(Error::Invalid(
            "the file has no frame left after down-sampling to 20 fps".into(),
        ));
    }
    down.with_motion(down.frame_time(), down.frame(0).to_vec())
}

/// The Trinity / GENEA 2020 skeleton (57 joints, 14 end sites, 174 channels) as one frame holding
/// FineMotion's fitted fill values (`assets/trinity_template.bvh`).
pub fn trinity_template() -> Bvh {
    // The asset is checked against the skeleton and fill-value exports by the crate's tests.
    Bvh::from_str(TRINITY_TEMPLATE_BVH).expect("the shipped Trinity template parses")
}

/// Text of `assets/trinity_template.bvh`.
pub const TRINITY_TEMPLATE_BVH: &str = include_str!("../../../assets/trinity_template.bvh");
