//! `gesturegen bvh …`: inspect and convert BVH files.

use anyhow::Result;
use clap::Subcommand;

/// BVH subcommands.
#[derive(Debug, Subcommand)]
pub enum BvhCommand {}

/// Run a `bvh` subcommand.
pub fn run(cmd: BvhCommand) -> Result<()> {
    match cmd {}
}
