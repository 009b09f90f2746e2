//! `gesturegen retarget IN.bvh --to humanoid -o OUT.bvh`: motion on the Trinity skeleton (or any
//! humanoid-named skeleton whose rest pose is a T-pose) onto a standard humanoid.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use bvh::retarget::{BoneMap, HumanBone, Retargeter, humanoid_skeleton};
use clap::Args;

use output::{Overwrite, check_writable, write_atomic};

/// Arguments of `retarget`.
#[derive(Debug, Args)]
pub struct RetargetArgs {
    /// Motion to retarget: the Trinity skeleton (what `generate` writes), or any skeleton with
    /// humanoid joint names whose rest pose (all rotations zero) is a T-pose.
    #[arg(value_name = "IN.bvh")]
    pub input: PathBuf,
    /// The target: `humanoid` (the built-in T-pose skeleton with Unity's humanoid bone names), or a
    /// T-pose BVH whose joints carry humanoid names (Unity, VRM or Mixamo), or are named by --map.
    #[arg(long, value_name = "humanoid|TEMPLATE.bvh", default_value = "humanoid")]
    pub to: String,
    /// JSON object naming the template's joint of each humanoid bone, e.g.
    /// `{"Hips": "pelvis", "LeftUpperArm": "upperarm_l", …}`; bones it leaves out are not driven.
    #[arg(long, value_name = "names.json")]
    pub map: Option<PathBuf>,
    /// Multiply the root translation by this (target units per source unit; the Trinity data is
    /// in centimetres, so 0.01 for a template in metres).
    #[arg(long, value_name = "FACTOR", default_value_t = 1.0)]
    pub scale: f64,
    /// Output motion on the target skeleton.
    #[arg(short, long, value_name = "OUT.bvh")]
    pub output: PathBuf,
    /// Replace an existing output file.
    #[arg(long)]
    pub force: bool,
}

/// Read a `--map` file: a JSON object of humanoid bone → joint name.
fn read_map(path: &Path) -> Result<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    serde_json::from_str(&text).with_context(|| {
        format!(
            "{}: not a JSON object of humanoid bone names to joint names",
            path.display()
        )
    })
}

/// Run `retarget`.
pub fn run(args: RetargetArgs) -> Result<()> {
    let overwrite = Overwrite::from_force(args.force);
    check_writable(&args.output, overwrite)?;
    let source = crate::input::read_bvh(&args.input)?;
    let source_map = BoneMap::from_names(&source)
        .with_context(|| format!("{}: its joints", args.input.display()))?;
    let (target, target_name) = if args.to == "humanoid" {
        if args.map.is_some() {
            bail!(crate::cli::UsageError(
                "--map names the joints of a --to TEMPLATE.bvh; the built-in humanoid needs none"
                    .into()
            ));
        }
        (humanoid_skeleton(), "the built-in humanoid".to_string())
    } else {
        let path = Path::new(&args.to);
        (
            crate::input::read_bvh(path)
                .with_context(|| format!("{}: cannot read the template", path.display()))?,
            path.display().to_string(),
        )
    };
    let target_map = match &args.map {
        Some(path) => {
            let pairs = read_map(path)?;
            BoneMap::from_pairs(&target, pairs.iter().map(|(b, j)| (b.as_str(), j.as_str())))
                .with_context(|| format!("{}", path.display()))?
        }
        None => {
            BoneMap::from_names(&target).with_context(|| format!("{target_name}: its joints"))?
        }
    };
    let retargeter = Retargeter::new(&source, &source_map, &target, &target_map, args.scale)
        .with_context(|| format!("{} onto {target_name}", args.input.display()))?;
    let out = retargeter.retarget(&source)?;
    write_atomic(&args.output, overwrite, |w| Ok(out.write_to(w)?))?;
    let driven = target_map
        .mapped()
        .filter(|(b, _)| source_map.joint(*b).is_some())
        .count();
    let missing: Vec<&str> = HumanBone::all()
        .filter(|b| source_map.joint(*b).is_some() && target_map.joint(*b).is_none())
        .map(HumanBone::name)
        .collect();
    eprintln!(
        "wrote {} ({} frames on {target_name}: {driven} bones driven{})",
        args.output.display(),
        out.num_frames(),
        if missing.is_empty() {
            String::new()
        } else {
            format!("; the target has no {}", missing.join(", "))
        }
    );
    Ok(())
}
