//! The in-memory BVH: skeleton (joints, end sites) plus a row-major motion matrix.

use std::path::Path;

use crate::error::{Error, ParseError, ParseWarning};

/// One channel of a joint, in file order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    /// Translation along X.
    Xposition,
    /// Translation along Y.
    Yposition,
    /// Translation along Z.
    Zposition,
    /// Rotation about X, degrees.
    Xrotation,
    /// Rotation about Y, degrees.
    Yrotation,
    /// Rotation about Z, degrees.
    Zrotation,
}

impl Channel {
    /// All channels, positions first.
    pub const ALL: [Channel; 6] = [
        Channel::Xposition,
        Channel::Yposition,
        Channel::Zposition,
        Channel::Xrotation,
        Channel::Yrotation,
        Channel::Zrotation,
    ];

    /// The name as written in a `CHANNELS` line.
    pub fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }

    /// True for the three rotation channels.
    pub fn is_rotation(self) -> bool {
        matches!(
            self,
            Channel::Xrotation | Channel::Yrotation | Channel::Zrotation
        )
    }

    /// The axis: 0 = X, 1 = Y, 2 = Z.
    pub fn axis(self) -> usize {
        match self {
            Channel::Xposition | Channel::Xrotation => 0,
            Channel::Yposition | Channel::Yrotation => 1,
            Channel::Zposition | Channel::Zrotation => 2,
        }
    }

    /// Parse a channel name; case-insensitive, as several exporters vary the capitalisation.
    pub fn from_name(name: &[u8]) -> Option<Channel> {
        Channel::ALL
            .into_iter()
            .find(|c| c.name().as_bytes().eq_ignore_ascii_case(name))
    }
}

impl std::fmt::Display for Channel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A joint (ROOT or JOINT) in parse (pre-order DFS) order.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// The name after `ROOT` / `JOINT` (may contain spaces).
    pub name: String,
    /// Index of the parent into [`Bvh::joints`]; `None` for a root.
    pub parent: Option<usize>,
    /// The `OFFSET` from the parent.
    pub offset: [f64; 3],
    /// Channels in file order.
    pub channels: Vec<Channel>,
    /// Column of its first channel in a motion frame.
    pub first_channel: usize,
}

/// An `End Site`, named `<parent>_Nub` as pymo does.
#[derive(Debug, Clone, PartialEq)]
pub struct EndSite {
    /// `<parent name>_Nub`.
    pub name: String,
    /// Index of the parent into [`Bvh::joints`].
    pub parent: usize,
    /// The `OFFSET` from the parent.
    pub offset: [f64; 3],
}

/// A parsed BVH file: hierarchy, frame time and motion. Two values are equal when their skeleton,
/// frame time and motion are: what the parser warned about while reading one is not compared.
#[derive(Debug, Clone)]
pub struct Bvh {
    pub(crate) joints: Vec<Joint>,
    pub(crate) end_sites: Vec<EndSite>,
    /// For each end site, how many joints precede it in the file, so the writer puts it back
    /// between the same sibling joints.
    pub(crate) end_site_slots: Vec<usize>,
    pub(crate) frame_time: f64,
    pub(crate) num_channels: usize,
    pub(crate) motion: Vec<f64>,
    /// What the parser read anyway (empty for a BVH built or derived in memory).
    pub(crate) warnings: Vec<ParseWarning>,
}

impl PartialEq for Bvh {
    fn eq(&self, other: &Bvh) -> bool {
        // Destructured, so that a new field must be placed on one side or the other here.
        let Bvh {
            joints,
            end_sites,
            end_site_slots,
            frame_time,
            num_channels,
            motion,
            warnings: _,
        } = self;
        *joints == other.joints
            && *end_sites == other.end_sites
            && *end_site_slots == other.end_site_slots
            && *frame_time == other.frame_time
            && *num_channels == other.num_channels
            && *motion == other.motion
    }
}

impl Bvh {
    /// Parse BVH text.
    #[allow(clippy::should_implement_trait)]
    pub fn from_str(text: &str) -> Result<Bvh, ParseError> {
        crate::parse::parse(text.as_bytes())
    }

    /// Parse BVH bytes (names that are not UTF-8 are converted lossily).
    pub fn from_bytes(bytes: &[u8]) -> Result<Bvh, ParseError> {
        crate::parse::parse(bytes)
    }

    /// Read and parse a BVH file; errors name the file.
    pub fn from_path(path: impl AsRef<Path>) -> Result<Bvh, Error> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        crate::parse::parse(&bytes).map_err(|source| Error::Parse {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Build a BVH from its parts. Joints must be in pre-order (every parent before its children,
    /// each subtree contiguous), `first_channel` must be the running channel count, the frame time
    /// positive and finite, and `motion` a whole number of finite frames.
    pub fn new(
        joints: Vec<Joint>,
        end_sites: Vec<EndSite>,
        frame_time: f64,
        motion: Vec<f64>,
    ) -> Result<Bvh, Error> {
        check_preorder(&joints)?;
        let slots = default_end_site_slots(&joints, &end_sites)?;
        Bvh::from_parts(joints, end_sites, slots, frame_time, motion)
    }

    pub(crate) fn from_parts(
        joints: Vec<Joint>,
        end_sites: Vec<EndSite>,
        end_site_slots: Vec<usize>,
        frame_time: f64,
        motion: Vec<f64>,
    ) -> Result<Bvh, Error> {
        let invalid = |m: String| Err(Error::Invalid(m));
        if joints.is_empty() {
            return invalid("no joints".into());
        }
        check_preorder(&joints)?;
        for j in &joints {
            check_name(&j.name)?;
        }
        if end_site_slots.len() != end_sites.len() {
            return invalid(format!(
                "{} end sites but {} slots",
                end_sites.len(),
                end_site_slots.len()
            ));
        }
        let mut next = 0;
        for j in &joints {
            if j.first_channel != next {
                return invalid(format!(
                    "joint {}: first_channel is {}, expected {next} (the channels of the joints before it)",
                    j.name, j.first_channel
                ));
            }
            if let Some(bad) = j.offset.iter().find(|v| !v.is_finite()) {
                return invalid(format!(
                    "joint {}: offset value {bad} is not finite",
                    j.name
                ));
            }
            next += j.channels.len();
        }
        let num_channels = next;
        if num_channels == 0 {
            return invalid("the hierarchy declares no channels".into());
        }
        for e in &end_sites {
            if e.parent >= joints.len() {
                return invalid(format!(
                    "end site {}: parent {} out of range ({} joints)",
                    e.name,
                    e.parent,
                    joints.len()
                ));
            }
            if let Some(bad) = e.offset.iter().find(|v| !v.is_finite()) {
                return invalid(format!(
                    "end site {}: offset value {bad} is not finite",
                    e.name
                ));
            }
        }
        crate::write::layout(&joints, &end_sites, &end_site_slots).map_err(Error::Invalid)?;
        if !(frame_time.is_finite() && frame_time > 0.0) {
            return invalid(format!(
                "frame time must be positive and finite, found {frame_time}"
            ));
        }
        if !motion.len().is_multiple_of(num_channels) {
            return invalid(format!(
                "motion has {} values, not a multiple of the {num_channels} channels",
                motion.len()
            ));
        }
        if let Some(i) = motion.iter().position(|v| !v.is_finite()) {
            return invalid(format!(
                "frame {} channel {}: value {} is not finite",
                i / num_channels,
                i % num_channels,
                motion[i]
            ));
        }
        Ok(Bvh {
            joints,
            end_sites,
            end_site_slots,
            frame_time,
            num_channels,
            motion,
            warnings: Vec::new(),
        })
    }

    /// What the parser accepted although it is not quite right (e.g. motion lines beyond the
    /// declared `Frames:`), for the caller to show; empty for a BVH made in memory.
    pub fn warnings(&self) -> &[ParseWarning] {
        &self.warnings
    }

    /// All joints in parse order.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// All end sites in parse order.
    pub fn end_sites(&self) -> &[EndSite] {
        &self.end_sites
    }

    /// Index of the first joint with this name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Seconds per frame.
    pub fn frame_time(&self) -> f64 {
        self.frame_time
    }

    /// Frames per second (1 / frame time).
    pub fn fps(&self) -> f64 {
        1.0 / self.frame_time
    }

    /// Number of motion frames.
    pub fn num_frames(&self) -> usize {
        self.motion.len() / self.num_channels
    }

    /// Number of channels in one frame.
    pub fn num_channels(&self) -> usize {
        self.num_channels
    }

    /// Length in seconds: frames × frame time.
    pub fn duration(&self) -> f64 {
        self.num_frames() as f64 * self.frame_time
    }

    /// The values of frame `i` (panics if `i >= num_frames()`, like slice indexing).
    pub fn frame(&self, i: usize) -> &[f64] {
        &self.motion[i * self.num_channels..(i + 1) * self.num_channels]
    }

    /// Iterator over all frames.
    pub fn frames(&self) -> std::slice::ChunksExact<'_, f64> {
        self.motion.chunks_exact(self.num_channels)
    }

    /// All values, frames × channels, row-major.
    pub fn motion(&self) -> &[f64] {
        &self.motion
    }

    /// Column names `<joint>_<channel>` in frame order (pymo's DataFrame columns).
    pub fn channel_names(&self) -> Vec<String> {
        self.joints
            .iter()
            .flat_map(|j| {
                j.channels
                    .iter()
                    .map(move |c| format!("{}_{}", j.name, c.name()))
            })
            .collect()
    }

    /// The same skeleton with other motion (validated like [`Bvh::new`]).
    pub fn with_motion(&self, frame_time: f64, motion: Vec<f64>) -> Result<Bvh, Error> {
        Bvh::from_parts(
            self.joints.clone(),
            self.end_sites.clone(),
            self.end_site_slots.clone(),
            frame_time,
            motion,
        )
    }

    /// The same skeleton with `frames` frames whose every value is `value(channel)`, called
    /// frame by frame and channel by channel in frame order (validated like [`Bvh::new`]).
    pub fn with_motion_from(
        &self,
        frames: usize,
        frame_time: f64,
        mut value: impl FnMut(Channel) -> f64,
    ) -> Result<Bvh, Error> {
        let mut motion = Vec::with_capacity(frames * self.num_channels());
        for _ in 0..frames {
            for joint in &self.joints {
                motion.extend(joint.channels.iter().map(|&c| value(c)));
            }
        }
        self.with_motion(frame_time, motion)
    }
}

impl std::str::FromStr for Bvh {
    type Err = ParseError;
    fn from_str(s: &str) -> Result<Bvh, ParseError> {
        crate::parse::parse(s.as_bytes())
    }
}

/// A name the writer can put on a `JOINT` line and the parser reads back unchanged.
fn check_name(name: &str) -> Result<(), Error> {
    let space = |c: char| matches!(c, ' ' | '\t' | '\r' | '\n' | '\x0b' | '\x0c');
    if name.is_empty()
        || name.trim_matches(space) != name
        || name.contains(['\n', '\r'])
        || name.ends_with('{')
    {
        return Err(Error::Invalid(format!(
            "joint name {name:?} cannot be written to a BVH file (empty, surrounding white space, a line break or a trailing '{{')"
        )));
    }
    Ok(())
}

/// Verify that parents form a pre-order DFS: each parent is an ancestor on the current path.
fn check_preorder(joints: &[Joint]) -> Result<(), Error> {
    let mut path: Vec<usize> = Vec::new();
    for (i, j) in joints.iter().enumerate() {
        match j.parent {
            None => path.clear(),
            Some(p) => {
                while path.last().is_some_and(|&top| top != p) {
                    path.pop();
                }
                if path.is_empty() {
                    return Err(Error::Invalid(format!(
                        "joint {i} ({}): parent {p} is not an earlier joint on the current branch (joints must be in pre-order)",
                        j.name
                    )));
                }
            }
        }
        path.push(i);
    }
    Ok(())
}

/// End sites go after all child joints of their parent (the usual layout: an End Site closes a leaf).
fn default_end_site_slots(joints: &[Joint], end_sites: &[EndSite]) -> Result<Vec<usize>, Error> {
    end_sites
        .iter()
        .map(|e| {
            if e.parent >= joints.len() {
                return Err(Error::Invalid(format!(
                    "end site {}: parent {} out of range ({} joints)",
                    e.name,
                    e.parent,
                    joints.len()
                )));
            }
            Ok(subtree_end(joints, e.parent))
        })
        .collect()
}

/// One past the last joint of the subtree rooted at `root` (joints in pre-order).
pub(crate) fn subtree_end(joints: &[Joint], root: usize) -> usize {
    let mut end = root + 1;
    while end < joints.len() && is_descendant(joints, end, root) {
        end += 1;
    }
    end
}

fn is_descendant(joints: &[Joint], mut j: usize, root: usize) -> bool {
    while let Some(p) = joints[j].parent {
        if p == root {
            return true;
        }
        j = p;
    }
    false
}
