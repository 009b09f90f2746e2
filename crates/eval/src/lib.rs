//! Objective gesture metrics as the GENEA numerical evaluations compute them (jerk, acceleration, histograms, Hellinger, APE/MAE, CCA, beat consistency, diversity, FGD), and the project's own
//! motion-quality measures ([`gesture`]: speech/pause wrist speed, elbow-angle SD, wrist range, wrist-motion spectrum).
//!
//! Every metric works on [`Motion`]: world positions `(T, J, 3)` of the evaluated joints at a frame
//! rate. The formulas follow the GENEA 2020 reference scripts as they are meant ([`report`]);
//! [`genea2020`] reproduces what those scripts actually output, their quirks included
//! (`evaluate --compat genea2020`; docs/cli.md has a table of the differences).
//!
//! ```
//! use eval::{Motion, kinematics};
//! // one joint moving at 5 cm/s along x, 20 fps
//! let m = Motion::new(20.0, 1, (0..10).map(|t| [t as f64 * 0.25, 0.0, 0.0]).collect()).unwrap();
//! assert!(kinematics::average_acceleration(&m, "example").unwrap().abs() < 1e-9);
//! ```

pub mod beat;
pub mod cca;
pub mod corpus;
mod error;
pub mod fgd;
pub mod genea2020;
pub mod gesture;
pub mod joint_angles;
pub mod kinematics;
pub mod motion;
pub mod plot;
pub mod positional;
pub mod report;
pub mod stats;

pub use error::{Error, Result};
pub use motion::Motion;
pub use stats::MeanStd;

/// The histograms and beat consistency drop this many leading joints, "hips which are fixed"
/// (the GENEA 2020 `calc_histogram.py`: `[:, 2:]`); jerk, acceleration, errors and CCA keep them.
pub const HIP_JOINTS: usize = 2;
