//! Rotations in f64 (glam): BVH Euler angles in any order, rotation vectors, and FineMotion's
//! extrinsic scipy `'zxy'` convention.

use glam::DMat3;

/// A coordinate axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Axis {
    /// X.
    X,
    /// Y.
    Y,
    /// Z.
    Z,
}

impl Axis {
    /// 0 → X, 1 → Y, anything else → Z.
    pub fn from_index(i: usize) -> Axis {
        match i {
            0 => Axis::X,
            1 => Axis::Y,
            _ => Axis::Z,
        }
    }
}

/// Rotation by `radians` about one axis (right-handed).
pub fn axis_rotation(axis: Axis, radians: f64) -> DMat3 {
    match axis {
        Axis::X => DMat3::from_rotation_x(radians),
        Axis::Y => DMat3::from_rotation_y(radians),
        Axis::Z => DMat3::from_rotation_z(radians),
    }
}
