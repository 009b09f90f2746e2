//! Finding BVH files, pairing ground truth with predictions (by file stem, or by position for
//! files given one by one), and loading positions.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::motion::Motion;

/// BVH files named by `inputs`: a directory gives its `*.bvh` files (sorted), a file is taken as is.
pub fn list_bvh(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let entries = std::fs::read_dir(input).map_err(|e| Error::Input {
                path: input.clone(),
                message: format!("cannot list the directory: {e}"),
            })?;
            let mut found: Vec<PathBuf> = Vec::new();
            for entry in entries {
                let entry = entry.map_err(|e| Error::Input {
                    path: input.clone(),
                    message: format!("cannot list the directory: {e}"),
                })?;
                let p = entry.path();
                if p.is_file() && p.extension().is_some_and(|e| e.eq_ignore_ascii_case("bvh")) {
                    found.push(p);
                }
            }
            if found.is_empty() {
                return Err(Error::Input {
                    path: input.clone(),
                    message: "no .bvh file in this directory".into(),
                });
            }
            found.sort();
            out.extend(found);
        } else if input.is_file() {
            out.push(input.clone());
        } else {
            return Err(Error::Input {
                path: input.clone(),
                message: "no such file or directory".into(),
            });
        }
    }
    Ok(out)
}

/// The file name without its extension.
pub fn stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn by_stem(files: &[PathBuf], side: &str) -> Result<BTreeMap<String, PathBuf>> {
    let mut map = BTreeMap::new();
    for f in files {
        if let Some(prev) = map.insert(stem(f), f.clone()) {
            return Err(Error::Unpaired(format!(
                "{side} has two files with the stem {:?}: {} and {}",
                stem(f),
                prev.display(),
                f.display()
            )));
        }
    }
    Ok(map)
}

/// `(ground truth, prediction)` pairs in ground-truth stem order. Files pair by stem; when
/// `by_position` is allowed (both sides were given as files, not directories) and no stem pairs at
/// all, the n-th prediction goes with the n-th ground truth, as given (`--gt a.bvh --pred b.bvh`).
/// Otherwise every file must pair: the error lists the stems found on one side only.
pub fn pair_files(
    gt: &[PathBuf],
    pred: &[PathBuf],
    system: &str,
    by_position: bool,
) -> Result<Vec<(PathBuf, PathBuf)>> {
    let g = by_stem(gt, "the ground truth")?;
    let p = by_stem(pred, system)?;
    let only_gt: Vec<&str> = g
        .keys()
        .filter(|k| !p.contains_key(*k))
        .map(String::as_str)
        .collect();
    let only_pred: Vec<&str> = p
        .keys()
        .filter(|k| !g.contains_key(*k))
        .map(String::as_str)
        .collect();
    if only_gt.is_empty() && only_pred.is_empty() {
        return Ok(g.into_iter().map(|(k, gp)| (gp, p[&k].clone())).collect());
    }
    let disjoint = only_gt.len() == g.len();
    if by_position && disjoint && gt.len() == pred.len() {
        let mut pairs: Vec<(PathBuf, PathBuf)> =
            gt.iter().cloned().zip(pred.iter().cloned()).collect();
        pairs.sort_by_key(|(g, _)| stem(g));
        return Ok(pairs);
    }
    let mut parts = Vec::new();
    if !only_gt.is_empty() {
        parts.push(format!("ground truth only: {}", only_gt.join(", ")));
    }
    if !only_pred.is_empty() {
        parts.push(format!("{system} only: {}", only_pred.join(", ")));
    }
    if by_position && disjoint {
        parts.push(format!(
            "no stem in common, and {} ground-truth files against {} of {system} cannot pair by position",
            gt.len(),
            pred.len()
        ));
    }
    Err(Error::Unpaired(parts.join("; ")))
}

/// The FK points of one BVH file, all frames.
#[derive(Debug, Clone)]
pub struct Skeletal {
    /// The file.
    pub path: PathBuf,
    /// Point names (joints then end sites), as [`bvh::Bvh::point_names`].
    pub names: Vec<String>,
    /// Number of joints (the first points; the rest are end sites).
    pub num_joints: usize,
    /// All points of every frame.
    pub motion: Motion,
    /// The frame rate of the file's `Frame Time` (the motion's may be overridden).
    pub file_fps: f64,
    /// What the BVH parser read anyway, each line naming the file.
    pub warnings: Vec<String>,
}

impl Skeletal {
    /// Parse a BVH file and run forward kinematics; `fps` overrides the file's frame time.
    pub fn load(path: &Path, fps: Option<f64>) -> Result<Skeletal> {
        let bvh = bvh::Bvh::from_path(path)?;
        let positions = bvh.world_positions();
        let file_fps = bvh.fps();
        let fps = fps.unwrap_or(file_fps);
        let motion =
            Motion::new(fps, positions.num_points, positions.data).map_err(|e| Error::Input {
                path: path.to_path_buf(),
                message: e.to_string(),
            })?;
        Ok(Skeletal {
            path: path.to_path_buf(),
            names: bvh.point_names().into_iter().map(str::to_string).collect(),
            num_joints: bvh.joints().len(),
            motion,
            file_fps,
            warnings: bvh
                .warnings()
                .iter()
                .map(|w| format!("{}: {w}", path.display()))
                .collect(),
        })
    }

    /// The names of all joints (end sites excluded): the default evaluation set.
    pub fn joint_names(&self) -> Vec<String> {
        self.names[..self.num_joints].to_vec()
    }

    /// The motion of the points named `names`, in that order.
    pub fn select(&self, names: &[String]) -> Result<Motion> {
        let found: Vec<Option<usize>> = names
            .iter()
            .map(|n| self.names.iter().position(|m| m == n))
            .collect();
        if let Some(first) = found.iter().position(Option::is_none) {
            return Err(Error::UnknownJoint {
                path: self.path.clone(),
                name: names[first].clone(),
                missing: found.iter().filter(|f| f.is_none()).count(),
                requested: names.len(),
                common: names
                    .iter()
                    .zip(&found)
                    .filter(|(_, f)| f.is_some())
                    .map(|(n, _)| n.clone())
                    .collect(),
            });
        }
        let idx: Vec<usize> = found.into_iter().flatten().collect();
        self.motion.select_joints(&idx)
    }
}

/// The two wrist joints among `names` (indices into `names`): names containing "wrist", otherwise
/// `RightHand` / `LeftHand` (Trinity / GENEA 2020), matched case-insensitively; one of each side.
pub fn find_wrists(names: &[String]) -> Option<[usize; 2]> {
    let lower: Vec<String> = names.iter().map(|n| n.to_lowercase()).collect();
    let side = |pred: &dyn Fn(&str) -> bool, s: &str| -> Option<usize> {
        let hits: Vec<usize> = (0..lower.len())
            .filter(|&i| pred(&lower[i]) && lower[i].contains(s))
            .collect();
        if hits.len() == 1 { Some(hits[0]) } else { None }
    };
    let wrist = |n: &str| n.contains("wrist");
    if let (Some(r), Some(l)) = (side(&wrist, "right"), side(&wrist, "left")) {
        return Some([r, l]);
    }
    let hand = |n: &str| n == "righthand" || n == "lefthand";
    match (side(&hand, "right"), side(&hand, "left")) {
        (Some(r), Some(l)) => Some([r, l]),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paths(names: &[&str]) -> Vec<PathBuf> {
        names.iter().map(PathBuf::from).collect()
    }

    #[test]
    fn files_pair_by_stem_across_directories() {
        let pairs = pair_files(
            &paths(&["gt/b.bvh", "gt/a.bvh"]),
            &paths(&["p/a.bvh", "p/b.bvh"]),
            "model",
            true,
        )
        .unwrap();
        assert_eq!(
            pairs[0],
            (PathBuf::from("gt/a.bvh"), PathBuf::from("p/a.bvh"))
        );
        assert_eq!(
            pairs[1],
            (PathBuf::from("gt/b.bvh"), PathBuf::from("p/b.bvh"))
        );
    }

    #[test]
    fn unpaired_stems_are_listed() {
        let err = pair_files(
            &paths(&["gt/a.bvh", "gt/b.bvh"]),
            &paths(&["p/a.bvh", "p/c.bvh"]),
            "model",
            true,
        )
        .unwrap_err();
        assert_eq!(
            err.to_string(),
            "files do not pair by stem: ground truth only: b; model only: c"
        );
        let err = pair_files(
            &paths(&["x/a.bvh", "y/a.bvh"]),
            &paths(&["p/a.bvh"]),
            "model",
            true,
        )
        .unwrap_err();
        assert!(
            err.to_string().contains("two files with the stem \"a\""),
            "{err}"
        );
    }

    #[test]
    fn files_without_a_common_stem_pair_by_position_only_when_given_one_by_one() {
        let gt = paths(&["truth/take.bvh", "truth/other.bvh"]);
        let pred = paths(&["out/generated.bvh", "out/baseline.bvh"]);
        let pairs = pair_files(&gt, &pred, "model", true).unwrap();
        assert_eq!(
            pairs,
            [
                (gt[1].clone(), pred[1].clone()),
                (gt[0].clone(), pred[0].clone())
            ]
        );
        let err = pair_files(&gt, &pred, "model", false).unwrap_err();
        assert_eq!(
            err.to_string(),
            "files do not pair by stem: ground truth only: other, take; model only: baseline, generated"
        );
        let err = pair_files(&gt, &pred[..1], "model", true).unwrap_err();
        assert!(
            err.to_string().ends_with(
                "no stem in common, and 2 ground-truth files against 1 of model cannot pair by position"
            ),
            "{err}"
        );
    }

    #[test]
    fn wrists_are_found_by_name() {
        let n = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        assert_eq!(
            find_wrists(&n(&["Spine", "RightWrist", "LeftWrist"])),
            Some([1, 2])
        );
        assert_eq!(
            find_wrists(&n(&["RightHand", "RightHandThumb1", "LeftHand"])),
            Some([0, 2])
        );
        assert_eq!(find_wrists(&n(&["Spine", "Head"])), None);
    }

    #[test]
    fn missing_inputs_name_the_path() {
        let err = list_bvh(&paths(&["/nonexistent/x"])).unwrap_err();
        assert_eq!(err.to_string(), "/nonexistent/x: no such file or directory");
    }
}
