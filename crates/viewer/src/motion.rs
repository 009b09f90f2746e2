//! A loaded BVH file ready to draw: its skeleton, every frame's forward-kinematics points, and where
//! to place it on the ground.

use std::path::{Path, PathBuf};

use bvh::{Bvh, Positions};
use glam::DVec3;

use crate::Error;
use crate::camera::Bounds;

/// One motion on screen.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    /// The file it came from.
    pub path: PathBuf,
    /// The parsed file.
    pub bvh: Bvh,
    positions: Positions,
    names: Vec<String>,
    parents: Vec<Option<usize>>,
    upper_body: Vec<bool>,
    anchor: DVec3,
    ground: f64,
}

impl Motion {
    /// Read and parse a BVH file.
    pub fn load(path: impl AsRef<Path>) -> Result<Motion, Error> {
        let path = path.as_ref();
        let bvh = Bvh::from_path(path)?;
        Ok(Motion::new(path.to_path_buf(), bvh))
    }

    /// Wrap an already parsed file.
    pub fn new(path: PathBuf, bvh: Bvh) -> Motion {
        let positions = bvh.world_positions();
        let names = bvh.point_names().into_iter().map(str::to_owned).collect();
        let parents = bvh.point_parents();
        let upper_body = upper_body_mask(&bvh, &parents);
        let first = if positions.num_frames > 0 {
            positions.frame(0)
        } else {
            &[]
        };
        // Side by side, figures that start at different places on the floor are still centred:
        // each is shifted horizontally by where its root starts.
        let anchor = first
            .first()
            .map_or(DVec3::ZERO, |p| DVec3::new(p[0], 0.0, p[2]));
        let ground = positions
            .data
            .iter()
            .map(|p| p[1])
            .filter(|y| y.is_finite())
            .fold(f64::INFINITY, f64::min);
        Motion {
            path,
            bvh,
            positions,
            names,
            parents,
            upper_body,
            anchor,
            ground: if ground.is_finite() { ground } else { 0.0 },
        }
    }

    /// The file name, for legends.
    pub fn label(&self) -> String {
        self.path.file_name().map_or_else(
            || self.path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        )
    }

    /// Number of drawn points: joints, then end sites.
    pub fn num_points(&self) -> usize {
        self.names.len()
    }

    /// Name of point `i` (joint name, or `<parent>_Nub` for end sites).
    pub fn point_name(&self, i: usize) -> &str {
        &self.names[i]
    }

    /// Parent point of point `i`; `None` for a root.
    pub fn point_parent(&self, i: usize) -> Option<usize> {
        self.parents[i]
    }

    /// Whether point `i` is an end site rather than a joint.
    pub fn is_end_site(&self, i: usize) -> bool {
        i >= self.bvh.joints().len()
    }

    /// The horizontal shift subtracted from world positions for display (the root's start x, z).
    pub fn anchor(&self) -> DVec3 {
        self.anchor
    }

    /// Lowest height any point reaches over the whole motion: where its floor is.
    pub fn ground(&self) -> f64 {
        self.ground
    }

    /// The frame shown at time `t` seconds.
    pub fn frame_at(&self, t: f64) -> usize {
        crate::clock::frame_at(t, self.bvh.fps(), self.bvh.num_frames())
    }

    /// Display positions (world minus anchor) of every point at `frame`; empty without frames.
    pub fn points(&self, frame: usize) -> Vec<DVec3> {
        if self.positions.num_frames == 0 {
            return Vec::new();
        }
        let frame = frame.min(self.positions.num_frames - 1);
        self.positions
            .frame(frame)
            .iter()
            .map(|p| DVec3::from_array(*p) - self.anchor)
            .collect()
    }

    /// Bounds of the whole figure at `frame`.
    pub fn bounds(&self, frame: usize) -> Option<Bounds> {
        Bounds::of(self.points(frame))
    }

    /// Bounds of the upper body (root and the subtree that points up from it) at `frame`.
    pub fn upper_body_bounds(&self, frame: usize) -> Option<Bounds> {
        Bounds::of(
            self.points(frame)
                .into_iter()
                .zip(&self.upper_body)
                .filter(|(_, up)| **up)
                .map(|(p, _)| p),
        )
    }

    /// The rotation channels of joint `joint` at `frame`, as `(channel name, degrees)` in file order.
    pub fn rotations(&self, joint: usize, frame: usize) -> Vec<(&'static str, f64)> {
        if self.bvh.num_frames() == 0 {
            return Vec::new();
        }
        let j = &self.bvh.joints()[joint];
        let values = self.bvh.frame(frame.min(self.bvh.num_frames() - 1));
        j.channels
            .iter()
            .enumerate()
            .filter(|(_, c)| c.is_rotation())
            .map(|(k, c)| (c.name(), values[j.first_channel + k]))
            .collect()
    }
}

/// Which points make up the upper body: the root(s), plus the whole subtree of the root's child
/// that points most upwards (the spine, which carries arms and head). Falls back to everything
/// when no child points up.
fn upper_body_mask(bvh: &Bvh, parents: &[Option<usize>]) -> Vec<bool> {
    let joints = bvh.joints();
    let spine = joints
        .iter()
        .enumerate()
        .filter(|(_, j)| j.parent.is_some_and(|p| joints[p].parent.is_none()))
        .filter(|(_, j)| j.offset[1] > 0.0)
        .max_by(|a, b| a.1.offset[1].total_cmp(&b.1.offset[1]))
        .map(|(i, _)| i);
    let Some(spine) = spine else {
        return vec![true; parents.len()];
    };
    // Joints come in pre-order and end sites after all joints, so a parent is always decided first.
    let mut in_spine = vec![false; parents.len()];
    for i in 0..parents.len() {
        in_spine[i] = i == spine || parents[i].is_some_and(|p| in_spine[p]);
    }
    in_spine
        .iter()
        .zip(parents)
        .map(|(s, p)| *s || p.is_none())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trinity() -> Motion {
        Motion::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/trinity_like_20fps.bvh"
        ))
        .unwrap()
    }

    #[test]
    fn upper_body_is_the_root_and_the_spine_subtree() {
        let m = trinity();
        let names: Vec<&str> = (0..m.num_points())
            .filter(|&i| m.upper_body[i])
            .map(|i| m.point_name(i))
            .collect();
        for inside in [
            "Hips",
            "Spine",
            "Head",
            "Head_Nub",
            "RightHand",
            "LeftHandPinky3_Nub",
            "pCube4",
        ] {
            assert!(names.contains(&inside), "{inside} missing from {names:?}");
        }
        for outside in ["RightUpLeg", "LeftFoot", "LeftToeBase_Nub"] {
            assert!(!names.contains(&outside), "{outside} in the upper body");
        }
        let b = m.upper_body_bounds(0).unwrap();
        assert!(
            b.min.y > m.bounds(0).unwrap().min.y + 40.0,
            "no feet in {b:?}"
        );
    }

    #[test]
    fn anchor_centres_the_start_and_ground_is_the_lowest_point() {
        let m = trinity();
        // Root channels at frame 0: offset (−14.6414, 90.2777, −84.916) + (2·sin 0, 0, 0).
        assert!((m.anchor() - DVec3::new(-14.6414, 0.0, -84.916)).length() < 1e-9);
        let root = m.points(0)[0];
        assert!(root.x.abs() < 1e-9 && root.z.abs() < 1e-9 && (root.y - 90.2777).abs() < 1e-9);
        let lowest = (0..m.bvh.num_frames())
            .flat_map(|f| m.points(f))
            .map(|p| p.y)
            .fold(f64::INFINITY, f64::min);
        assert_eq!(m.ground(), lowest);
        assert!(m.is_end_site(m.num_points() - 1) && !m.is_end_site(0));
        assert_eq!(m.label(), "trinity_like_20fps.bvh");
    }

    #[test]
    fn rotations_are_the_rotation_channels_in_file_order() {
        let m = trinity();
        let hips = m.rotations(0, 10);
        // Hips: Zrotation Xrotation Yrotation after the positions; Y = 5·sin(2π·10/40) = 5.
        assert_eq!(
            hips.iter().map(|(c, _)| *c).collect::<Vec<_>>(),
            ["Zrotation", "Xrotation", "Yrotation"]
        );
        assert!((hips[2].1 - 5.0).abs() < 1e-9);
        assert_eq!(m.frame_at(0.5), 10);
        assert_eq!(m.frame_at(99.0), 39);
    }
}
