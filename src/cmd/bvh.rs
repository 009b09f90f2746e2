//! `gesturegen bvh …`: inspect and convert BVH files.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use serde_json::json;

use output::{Overwrite, check_writable, write_atomic};

/// BVH subcommands.
#[derive(Debug, Subcommand)]
pub enum BvhCommand {
    /// Joints (name, parent, channels, offset), end sites, frame count, fps and duration.
    Info(InfoArgs),
    /// Parse and write a BVH again (shortest round-trip numbers), optionally down-sampled.
    Resave(ResaveArgs),
    /// World positions of every joint and end site as a float64 (T, J, 3) .npy.
    Positions(PositionsArgs),
}

/// Arguments of `bvh info`.
#[derive(Debug, Args)]
pub struct InfoArgs {
    /// BVH file.
    #[arg(value_name = "FILE")]
    pub input: PathBuf,
    /// Print JSON instead of text; `points` lists the FK order of `bvh positions` (joints, then end sites).
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `bvh resave`.
#[derive(Debug, Args)]
pub struct ResaveArgs {
    /// BVH file to read.
    #[arg(value_name = "IN")]
    pub input: PathBuf,
    /// BVH file to write.
    #[arg(short, long, value_name = "OUT")]
    pub output: PathBuf,
    /// Down-sample the pymo way to this rate (it must divide the file's rounded fps; keeps frames
    /// 0, r, 2r, … and never the last one).
    #[arg(long, value_name = "F")]
    pub fps: Option<u32>,
    /// Replace an existing output file.
    #[arg(long)]
    pub force: bool,
}

/// Arguments of `bvh positions`.
#[derive(Debug, Args)]
pub struct PositionsArgs {
    /// BVH file to read.
    #[arg(value_name = "IN")]
    pub input: PathBuf,
    /// Output array, float64 (T, J, 3); J = joints then end sites in parse order.
    #[arg(short, long, value_name = "OUT.npy")]
    pub output: PathBuf,
    /// Replace an existing output file.
    #[arg(long)]
    pub force: bool,
}

/// Run a `bvh` subcommand.
pub fn run(cmd: BvhCommand) -> Result<()> {
    match cmd {
        BvhCommand::Info(a) => info(a),
        BvhCommand::Resave(a) => resave(a),
        BvhCommand::Positions(a) => positions(a),
    }
}

fn info(args: InfoArgs) -> Result<()> {
    let b = crate::input::read_bvh(&args.input)?;
    let parent_name = |p: Option<usize>| p.map(|p| b.joints()[p].name.as_str());
    if args.json {
        let joints: Vec<_> = b
            .joints()
            .iter()
            .map(|j| {
                json!({
                    "name": j.name,
                    "parent": parent_name(j.parent),
                    "channels": j.channels.iter().map(|c| c.name()).collect::<Vec<_>>(),
                    "offset": j.offset,
                })
            })
            .collect();
        let end_sites: Vec<_> = b
            .end_sites()
            .iter()
            .map(|e| json!({ "name": e.name, "parent": b.joints()[e.parent].name, "offset": e.offset }))
            .collect();
        let names = b.point_names();
        let points: Vec<_> = b
            .point_parents()
            .iter()
            .zip(&names)
            .map(|(p, n)| json!({ "name": n, "parent": p.map(|p| names[p]) }))
            .collect();
        let doc = json!({
            "file": args.input.display().to_string(),
            "frames": b.num_frames(),
            "frame_time": b.frame_time(),
            "fps": b.fps(),
            "duration": b.duration(),
            "channels": b.num_channels(),
            "joints": joints,
            "end_sites": end_sites,
            "points": points,
        });
        return print(serde_json::to_string_pretty(&doc)? + "\n");
    }
    let mut out = String::new();
    writeln!(out, "file:       {}", args.input.display())?;
    writeln!(out, "frames:     {}", b.num_frames())?;
    writeln!(out, "frame time: {} s ({:.3} fps)", b.frame_time(), b.fps())?;
    writeln!(out, "duration:   {:.3} s", b.duration())?;
    writeln!(
        out,
        "joints:     {} ({} channels), end sites: {}",
        b.joints().len(),
        b.num_channels(),
        b.end_sites().len()
    )?;
    for j in b.joints() {
        let channels: Vec<&str> = j.channels.iter().map(|c| c.name()).collect();
        writeln!(
            out,
            "  {:<24} parent {:<24} offset [{}, {}, {}]  {}",
            j.name,
            parent_name(j.parent).unwrap_or("-"),
            j.offset[0],
            j.offset[1],
            j.offset[2],
            channels.join(" ")
        )?;
    }
    for e in b.end_sites() {
        writeln!(
            out,
            "  {:<24} parent {:<24} offset [{}, {}, {}]  (end site)",
            e.name,
            b.joints()[e.parent].name,
            e.offset[0],
            e.offset[1],
            e.offset[2]
        )?;
    }
    print(out)
}

/// Print to stdout; a closed pipe (`| head`) is not an error.
fn print(text: String) -> Result<()> {
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => Ok(r.context("cannot write to stdout")?),
    }
}

fn resave(args: ResaveArgs) -> Result<()> {
    let overwrite = Overwrite::from_force(args.force);
    check_writable(&args.output, overwrite)?;
    let b = crate::input::read_bvh(&args.input)?;
    let out = match args.fps {
        Some(fps) => {
            bvh::features::downsample(&b, fps).with_context(|| args.input.display().to_string())?
        }
        None => b,
    };
    write_atomic(&args.output, overwrite, |w| Ok(out.write_to(w)?))?;
    eprintln!(
        "wrote {} ({} frames at {} fps)",
        args.output.display(),
        out.num_frames(),
        out.fps()
    );
    Ok(())
}

fn positions(args: PositionsArgs) -> Result<()> {
    let overwrite = Overwrite::from_force(args.force);
    check_writable(&args.output, overwrite)?;
    let b = crate::input::read_bvh(&args.input)?;
    let p = b.world_positions();
    let shape = [p.num_frames, p.num_points, 3];
    crate::npy::write(&args.output, &shape, &p.flat(), overwrite)?;
    eprintln!("wrote {} {:?}", args.output.display(), shape);
    Ok(())
}
