//! [`Motion`]: world positions `(T, J, 3)` of the evaluated joints, with their frame rate.

use crate::error::{Error, Result};

/// Joint positions of one sequence, frame-major (`data[t * J + j]`), in BVH units (cm for Trinity).
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    fps: f64,
    num_joints: usize,
    data: Vec<[f64; 3]>,
}

impl Motion {
    /// A motion of `data.len() / num_joints` frames at `fps` frames per second.
    pub fn new(fps: f64, num_joints: usize, data: Vec<[f64; 3]>) -> Result<Motion> {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(Error::Shape(format!(
                "frame rate must be positive, got {fps}"
            )));
        }
        if num_joints == 0 {
            return Err(Error::Shape("a motion needs at least one joint".into()));
        }
        if !data.len().is_multiple_of(num_joints) {
            return Err(Error::Shape(format!(
                "{} positions are not a whole number of frames of {num_joints} joints",
                data.len()
            )));
        }
        Ok(Motion {
            fps,
            num_joints,
            data,
        })
    }

    /// Frames per second.
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// J.
    pub fn num_joints(&self) -> usize {
        self.num_joints
    }

    /// T.
    pub fn num_frames(&self) -> usize {
        self.data.len() / self.num_joints
    }

    /// All positions, frame-major.
    pub fn data(&self) -> &[[f64; 3]] {
        &self.data
    }

    /// The J positions of frame `t`.
    pub fn frame(&self, t: usize) -> &[[f64; 3]] {
        &self.data[t * self.num_joints..(t + 1) * self.num_joints]
    }

    /// The same positions read at another frame rate (`--fps` overrides the BVH frame time).
    pub fn with_fps(mut self, fps: f64) -> Result<Motion> {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(Error::Shape(format!(
                "frame rate must be positive, got {fps}"
            )));
        }
        self.fps = fps;
        Ok(self)
    }

    /// The first `frames` frames (or all of them if there are fewer).
    pub fn truncated(&self, frames: usize) -> Motion {
        let t = frames.min(self.num_frames());
        Motion {
            fps: self.fps,
            num_joints: self.num_joints,
            data: self.data[..t * self.num_joints].to_vec(),
        }
    }

    /// The motion sampled at `fps` by linear interpolation between frames, over the same time span
    /// (frame k at k / fps, as long as it is not after the last input frame).
    pub fn resampled(&self, fps: f64) -> Result<Motion> {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(Error::Shape(format!(
                "frame rate must be positive, got {fps}"
            )));
        }
        let t_in = self.num_frames();
        if (fps - self.fps).abs() < 1e-9 * self.fps || t_in < 2 {
            return Ok(Motion {
                fps,
                ..self.clone()
            });
        }
        let span = (t_in - 1) as f64 / self.fps;
        // The small tolerance keeps the last frame when span * fps is an integer up to rounding.
        let t_out = (span * fps + 1e-9).floor() as usize + 1;
        let j = self.num_joints;
        let mut data = Vec::with_capacity(t_out * j);
        for k in 0..t_out {
            let x = k as f64 / fps * self.fps;
            let i0 = (x.floor() as usize).min(t_in - 1);
            let i1 = (i0 + 1).min(t_in - 1);
            let a = x - i0 as f64;
            for (p0, p1) in self.frame(i0).iter().zip(self.frame(i1)) {
                data.push([0, 1, 2].map(|c| p0[c] + a * (p1[c] - p0[c])));
            }
        }
        Ok(Motion {
            fps,
            num_joints: j,
            data,
        })
    }

    /// The joints at `indices` (in that order).
    pub fn select_joints(&self, indices: &[usize]) -> Result<Motion> {
        if let Some(&bad) = indices.iter().find(|&&i| i >= self.num_joints) {
            return Err(Error::Shape(format!(
                "joint index {bad} out of range (motion has {} joints)",
                self.num_joints
            )));
        }
        let data = (0..self.num_frames())
            .flat_map(|t| indices.iter().map(move |&i| (t, i)))
            .map(|(t, i)| self.frame(t)[i])
            .collect();
        Motion::new(self.fps, indices.len(), data)
    }

    /// The frames flattened to `3J` values each (`(T, J, 3)` → `(T, 3J)`).
    pub fn flattened(&self) -> impl Iterator<Item = Vec<f64>> + '_ {
        (0..self.num_frames()).map(|t| self.frame(t).iter().flatten().copied().collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resampling_60_to_20_fps_keeps_every_third_frame() {
        let data: Vec<[f64; 3]> = (0..10).map(|t| [t as f64, 0.0, -(t as f64)]).collect();
        let m = Motion::new(60.0, 1, data).unwrap().resampled(20.0).unwrap();
        assert_eq!(m.num_frames(), 4);
        let xs: Vec<f64> = m.data().iter().map(|p| p[0]).collect();
        for (x, want) in xs.iter().zip([0.0, 3.0, 6.0, 9.0]) {
            assert!((x - want).abs() < 1e-12, "{xs:?}");
        }
    }

    #[test]
    fn resampling_interpolates_between_frames() {
        let data: Vec<[f64; 3]> = (0..3).map(|t| [2.0 * t as f64, 0.0, 0.0]).collect();
        let m = Motion::new(10.0, 1, data).unwrap().resampled(20.0).unwrap();
        let xs: Vec<f64> = m.data().iter().map(|p| p[0]).collect();
        assert_eq!(xs, vec![0.0, 1.0, 2.0, 3.0, 4.0]);
    }

    #[test]
    fn bad_shapes_are_refused_with_a_message() {
        let err = Motion::new(20.0, 2, vec![[0.0; 3]; 3]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "3 positions are not a whole number of frames of 2 joints"
        );
        let err = Motion::new(0.0, 1, vec![]).unwrap_err();
        assert_eq!(err.to_string(), "frame rate must be positive, got 0");
    }
}
