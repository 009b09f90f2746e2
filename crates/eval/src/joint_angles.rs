//! The joint-angle error `gesturegen train` reports for its validation set: the mean absolute
//! difference, in degrees, of the Euler angles of the 15 feature joints between two motions given
//! as normalised feature rows (spec §4–§5).

use crate::error::{Error, Result};

/// Mean absolute difference in degrees of the Euler angles of the 15 feature joints (each
/// difference wrapped into [−180, 180]) between two sets of normalised (N, 45) feature rows, decoded
/// with `norm` onto `template`'s skeleton; 0 for no rows.
pub fn joint_angle_mae(
    pred: &[f64],
    target: &[f64],
    norm: &bvh::Normalisation,
    template: &bvh::Bvh,
) -> Result<f64> {
    if pred.len() != target.len() {
        return Err(Error::Shape(format!(
            "joint-angle error: {} predicted values against {} target values",
            pred.len(),
            target.len()
        )));
    }
    let angles = |rows: &[f64]| -> Result<Vec<f64>> {
        let mut raw = rows.to_vec();
        norm.denormalise(&mut raw)?;
        let motion = bvh::features::decode(&bvh::ExpMapFeatures::new(raw)?, template)?;
        let mut cols = Vec::new();
        for name in bvh::features::FEATURE_JOINTS {
            let j = motion
                .joint_index(name)
                .ok_or_else(|| Error::MissingJoint {
                    what: "the skeleton template".into(),
                    name: name.to_string(),
                })?;
            let joint = &motion.joints()[j];
            for (k, c) in joint.channels.iter().enumerate() {
                if c.is_rotation() {
                    cols.push(joint.first_channel + k);
                }
            }
        }
        Ok(motion
            .frames()
            .flat_map(|f| cols.iter().map(|&c| f[c]).collect::<Vec<_>>())
            .collect())
    };
    let (a, b) = (angles(pred)?, angles(target)?);
    if a.is_empty() {
        return Ok(0.0);
    }
    let total: f64 = a
        .iter()
        .zip(&b)
        .map(|(x, y)| {
            let d = (x - y).rem_euclid(360.0);
            d.min(360.0 - d)
        })
        .sum();
    Ok(total / a.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::joint_angle_mae;

    #[test]
    fn joint_angle_mae_is_zero_for_equal_motion_and_counts_degrees() {
        let norm = bvh::Normalisation {
            max_val: vec![1.0; 45],
            mean_pose: vec![0.0; 45],
        };
        let template = bvh::features::trinity_template();
        let target = vec![0.0; 2 * 45];
        assert_eq!(
            joint_angle_mae(&target, &target, &norm, &template).unwrap(),
            0.0
        );
        // one joint turned by 0.1 rad about one axis in one of two frames: a rotation about a
        // single axis changes one Euler angle by 5.73° (or its equivalent), so the mean over
        // 2 × 45 angles is at most 3 × 5.73 / 90
        let mut pred = target.clone();
        pred[45 + 3] = 0.1;
        let mae = joint_angle_mae(&pred, &target, &norm, &template).unwrap();
        assert!(
            mae > 0.0 && mae <= 3.0 * 0.1f64.to_degrees() / 90.0 + 1e-9,
            "{mae}"
        );
        assert!(joint_angle_mae(&pred, &target[..45], &norm, &template).is_err());
    }
}
