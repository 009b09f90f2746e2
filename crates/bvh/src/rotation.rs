//! Rotations in f64 (glam): BVH Euler angles in any of the 6 orders, quaternions, rotation vectors
//! (exp-map), and the extrinsic convention FineMotion's features use.
//!
//! The quaternion conversions follow scipy's `Rotation` (`from_euler`, `as_euler`, `from_rotvec`,
//! `as_rotvec`, `from_matrix`, `as_matrix`) formula for formula, so features agree with the original
//! to the last bits rather than merely to a tolerance. Quaternions are glam's `DQuat` (x, y, z, w).
//! Angles at the API are in degrees where BVH uses degrees (Euler), radians for rotation vectors.

use glam::{DMat3, DQuat, DVec3};

use crate::types::{Channel, Joint};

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

    /// X → 0, Y → 1, Z → 2.
    pub fn index(self) -> usize {
        self as usize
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

/// The six Tait–Bryan orders; the letters are the axes in channel order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EulerOrder {
    /// X, then Y, then Z.
    XYZ,
    /// X, Z, Y.
    XZY,
    /// Y, X, Z.
    YXZ,
    /// Y, Z, X.
    YZX,
    /// Z, X, Y (Trinity / GENEA).
    ZXY,
    /// Z, Y, X.
    ZYX,
}

impl EulerOrder {
    /// All six orders.
    pub const ALL: [EulerOrder; 6] = [
        EulerOrder::XYZ,
        EulerOrder::XZY,
        EulerOrder::YXZ,
        EulerOrder::YZX,
        EulerOrder::ZXY,
        EulerOrder::ZYX,
    ];

    /// The three axes in order.
    pub fn axes(self) -> [Axis; 3] {
        use Axis::*;
        match self {
            EulerOrder::XYZ => [X, Y, Z],
            EulerOrder::XZY => [X, Z, Y],
            EulerOrder::YXZ => [Y, X, Z],
            EulerOrder::YZX => [Y, Z, X],
            EulerOrder::ZXY => [Z, X, Y],
            EulerOrder::ZYX => [Z, Y, X],
        }
    }

    /// The order with these axes, if they are three distinct axes.
    pub fn from_axes(axes: [Axis; 3]) -> Option<EulerOrder> {
        EulerOrder::ALL.into_iter().find(|o| o.axes() == axes)
    }

    /// "XYZ", "ZXY", …
    pub fn name(self) -> &'static str {
        match self {
            EulerOrder::XYZ => "XYZ",
            EulerOrder::XZY => "XZY",
            EulerOrder::YXZ => "YXZ",
            EulerOrder::YZX => "YZX",
            EulerOrder::ZXY => "ZXY",
            EulerOrder::ZYX => "ZYX",
        }
    }

    /// The order of a joint's three rotation channels and their columns within the joint
    /// (`None` unless it has exactly one rotation channel per axis). Position channels are skipped;
    /// pymo's `order` would instead be reset by a position channel that follows the rotations
    /// (spec §4.2), which no Trinity joint has.
    pub fn of_joint(joint: &Joint) -> Option<(EulerOrder, [usize; 3])> {
        let rot: Vec<(usize, Channel)> = joint
            .channels
            .iter()
            .copied()
            .enumerate()
            .filter(|(_, c)| c.is_rotation())
            .collect();
        if rot.len() != 3 {
            return None;
        }
        let order = EulerOrder::from_axes([
            Axis::from_index(rot[0].1.axis()),
            Axis::from_index(rot[1].1.axis()),
            Axis::from_index(rot[2].1.axis()),
        ])?;
        Some((order, [rot[0].0, rot[1].0, rot[2].0]))
    }
}

impl std::fmt::Display for EulerOrder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// scipy's quaternion product p·q (its `_compose_quat_single`, same operation order).
fn compose(p: DQuat, q: DQuat) -> DQuat {
    let cross = [
        p.y * q.z - p.z * q.y,
        p.z * q.x - p.x * q.z,
        p.x * q.y - p.y * q.x,
    ];
    DQuat::from_xyzw(
        p.w * q.x + q.w * p.x + cross[0],
        p.w * q.y + q.w * p.y + cross[1],
        p.w * q.z + q.w * p.z + cross[2],
        p.w * q.w - p.x * q.x - p.y * q.y - p.z * q.z,
    )
}

fn elementary(axis: Axis, radians: f64) -> DQuat {
    let mut v = [0.0; 3];
    v[axis.index()] = (radians / 2.0).sin();
    DQuat::from_xyzw(v[0], v[1], v[2], (radians / 2.0).cos())
}

fn q_get(q: DQuat, i: usize) -> f64 {
    match i {
        0 => q.x,
        1 => q.y,
        2 => q.z,
        _ => q.w,
    }
}

/// scipy `from_euler`: intrinsic composes q1·q2·q3, extrinsic q3·q2·q1.
fn euler_quat(order: EulerOrder, degrees: [f64; 3], extrinsic: bool) -> DQuat {
    let axes = order.axes();
    let mut q = elementary(axes[0], degrees[0].to_radians());
    for k in 1..3 {
        let e = elementary(axes[k], degrees[k].to_radians());
        q = if extrinsic {
            compose(e, q)
        } else {
            compose(q, e)
        };
    }
    q
}

/// scipy `as_euler` (Bernardes & Viollet 2022): first and third angle in [−180, 180], middle in
/// [−90, 90]; at gimbal lock the third angle is 0.
fn quat_euler(order: EulerOrder, q: DQuat, extrinsic: bool) -> [f64; 3] {
    let mut axes = order.axes().map(Axis::index);
    if !extrinsic {
        axes.reverse();
    }
    let [i, j, k] = axes;
    let sign = ((i as i64 - j as i64) * (j as i64 - k as i64) * (k as i64 - i as i64) / 2) as f64;
    // Tait–Bryan sequences only (i != k).
    let a = q.w - q_get(q, j);
    let b = q_get(q, i) + q_get(q, k) * sign;
    let c = q_get(q, j) + q.w;
    let d = q_get(q, k) * sign - q_get(q, i);

    let (first, third) = if extrinsic { (0, 2) } else { (2, 0) };
    let mut ang = [0.0f64; 3];
    ang[1] = 2.0 * c.hypot(d).atan2(a.hypot(b));
    let case = if ang[1].abs() <= 1e-7 {
        1
    } else if (ang[1] - std::f64::consts::PI).abs() <= 1e-7 {
        2
    } else {
        0
    };
    let half_sum = b.atan2(a);
    let half_diff = d.atan2(c);
    if case == 0 {
        ang[first] = half_sum - half_diff;
        ang[third] = half_sum + half_diff;
    } else {
        ang[2] = 0.0;
        ang[0] = if case == 1 {
            2.0 * half_sum
        } else {
            2.0 * half_diff * if extrinsic { -1.0 } else { 1.0 }
        };
    }
    ang[third] *= sign;
    ang[1] -= std::f64::consts::FRAC_PI_2;
    for v in &mut ang {
        if *v < -std::f64::consts::PI {
            *v += 2.0 * std::f64::consts::PI;
        } else if *v > std::f64::consts::PI {
            *v -= 2.0 * std::f64::consts::PI;
        }
    }
    ang.map(f64::to_degrees)
}

/// Quaternion of BVH Euler angles (degrees, in `order`'s axis order), intrinsic: R = R1·R2·R3.
pub fn euler_to_quat(order: EulerOrder, degrees: [f64; 3]) -> DQuat {
    euler_quat(order, degrees, false)
}

/// Matrix of BVH Euler angles (degrees, in `order`'s axis order), intrinsic: R = R1·R2·R3.
pub fn euler_to_matrix(order: EulerOrder, degrees: [f64; 3]) -> DMat3 {
    let axes = order.axes();
    axis_rotation(axes[0], degrees[0].to_radians())
        * axis_rotation(axes[1], degrees[1].to_radians())
        * axis_rotation(axes[2], degrees[2].to_radians())
}

/// Intrinsic Euler angles (degrees) of a unit quaternion, as scipy's upper-case `as_euler`.
pub fn quat_to_euler(order: EulerOrder, q: DQuat) -> [f64; 3] {
    quat_euler(order, q, false)
}

/// Intrinsic Euler angles (degrees) of a rotation matrix.
pub fn matrix_to_euler(order: EulerOrder, m: DMat3) -> [f64; 3] {
    quat_to_euler(order, matrix_to_quat(m))
}

/// scipy's lower-case (extrinsic) `from_euler(order, degrees)`: R = R3·R2·R1.
pub fn extrinsic_euler_to_quat(order: EulerOrder, degrees: [f64; 3]) -> DQuat {
    euler_quat(order, degrees, true)
}

/// scipy's lower-case (extrinsic) `as_euler(order, degrees=True)`.
pub fn quat_to_extrinsic_euler(order: EulerOrder, q: DQuat) -> [f64; 3] {
    quat_euler(order, q, true)
}

/// Element (row, col) of a glam (column-major) matrix.
fn at(m: &DMat3, row: usize, col: usize) -> f64 {
    m.col(col)[row]
}

/// scipy `from_matrix` for an orthogonal matrix (Markley's method, then normalised).
pub fn matrix_to_quat(m: DMat3) -> DQuat {
    let decision = [
        at(&m, 0, 0),
        at(&m, 1, 1),
        at(&m, 2, 2),
        at(&m, 0, 0) + at(&m, 1, 1) + at(&m, 2, 2),
    ];
    let mut choice = 0;
    for (n, &v) in decision.iter().enumerate() {
        if v > decision[choice] {
            choice = n;
        }
    }
    let mut q = [0.0f64; 4];
    if choice != 3 {
        let i = choice;
        let j = (i + 1) % 3;
        let k = (j + 1) % 3;
        q[i] = 1.0 - decision[3] + 2.0 * at(&m, i, i);
        q[j] = at(&m, j, i) + at(&m, i, j);
        q[k] = at(&m, k, i) + at(&m, i, k);
        q[3] = at(&m, k, j) - at(&m, j, k);
    } else {
        q[0] = at(&m, 2, 1) - at(&m, 1, 2);
        q[1] = at(&m, 0, 2) - at(&m, 2, 0);
        q[2] = at(&m, 1, 0) - at(&m, 0, 1);
        q[3] = 1.0 + decision[3];
    }
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    DQuat::from_xyzw(q[0] / n, q[1] / n, q[2] / n, q[3] / n)
}

/// scipy `as_matrix`.
pub fn quat_to_matrix(q: DQuat) -> DMat3 {
    let (x, y, z, w) = (q.x, q.y, q.z, q.w);
    let (x2, y2, z2, w2) = (x * x, y * y, z * z, w * w);
    let (xy, zw, xz, yw, yz, xw) = (x * y, z * w, x * z, y * w, y * z, x * w);
    DMat3::from_cols(
        DVec3::new(x2 - y2 - z2 + w2, 2.0 * (xy + zw), 2.0 * (xz - yw)),
        DVec3::new(2.0 * (xy - zw), -x2 + y2 - z2 + w2, 2.0 * (yz + xw)),
        DVec3::new(2.0 * (xz + yw), 2.0 * (yz - xw), -x2 - y2 + z2 + w2),
    )
}

/// scipy `from_rotvec` (radians; Taylor series below 1e-3 rad).
pub fn rotvec_to_quat(v: DVec3) -> DQuat {
    let angle = (v.x * v.x + v.y * v.y + v.z * v.z).sqrt();
    let scale = if angle <= 1e-3 {
        let a2 = angle * angle;
        0.5 - a2 / 48.0 + a2 * a2 / 3840.0
    } else {
        (angle / 2.0).sin() / angle
    };
    DQuat::from_xyzw(scale * v.x, scale * v.y, scale * v.z, (angle / 2.0).cos())
}

/// scipy `as_rotvec` (radians): the quaternion is made canonical first, so the angle is in [0, π].
pub fn quat_to_rotvec(q: DQuat) -> DVec3 {
    let flip = q.w < 0.0
        || (q.w == 0.0 && q.x < 0.0)
        || (q.w == 0.0 && q.x == 0.0 && q.y < 0.0)
        || (q.w == 0.0 && q.x == 0.0 && q.y == 0.0 && q.z < 0.0);
    let q = if flip {
        DQuat::from_xyzw(-q.x, -q.y, -q.z, -q.w)
    } else {
        q
    };
    let angle = 2.0 * (q.x * q.x + q.y * q.y + q.z * q.z).sqrt().atan2(q.w);
    let scale = if angle <= 1e-3 {
        let a2 = angle * angle;
        2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0
    } else {
        angle / (angle / 2.0).sin()
    };
    DVec3::new(scale * q.x, scale * q.y, scale * q.z)
}

/// Rotation matrix of a rotation vector (radians).
pub fn rotvec_to_matrix(v: DVec3) -> DMat3 {
    quat_to_matrix(rotvec_to_quat(v))
}

/// Rotation vector (radians, angle in [0, π]) of a rotation matrix.
pub fn matrix_to_rotvec(m: DMat3) -> DVec3 {
    quat_to_rotvec(matrix_to_quat(m))
}

/// FineMotion's exp-map of one joint: `Rotation.from_euler(order.lower(), angles, degrees=True)
/// .as_rotvec()` with the angles in channel order. spec §4.3 step 5: lower-case = extrinsic, so
/// for Trinity's ZXY channels R = R_y·R_x·R_z, not the BVH-conventional R_z·R_x·R_y.
pub fn finemotion_euler_to_rotvec(order: EulerOrder, degrees: [f64; 3]) -> DVec3 {
    quat_to_rotvec(extrinsic_euler_to_quat(order, degrees))
}

/// Inverse of [`finemotion_euler_to_rotvec`]: `Rotation.from_rotvec(v).as_euler(order.lower(),
/// degrees=True)` (spec §4.4 step 3), in channel order.
pub fn finemotion_rotvec_to_euler(order: EulerOrder, rotvec: DVec3) -> [f64; 3] {
    quat_to_extrinsic_euler(order, rotvec_to_quat(rotvec))
}
