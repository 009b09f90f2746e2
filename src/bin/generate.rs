//! `generate INPUT.wav -o OUT.bvh …`: the same as `gesturegen generate`, so that
//! `cargo run --release --bin generate -- speech.wav -o out.bvh` works from the repository root.

use std::process::ExitCode;

use clap::Parser;
use gesturegen::cmd::generate::{self, GenerateArgs};

/// Speech to gesture motion (BVH) with a FineMotion model (the same as `gesturegen generate`).
#[derive(Debug, Parser)]
#[command(name = "generate", version, long_version = gesturegen::cli::long_version(), about, long_about = None)]
struct Cli {
    #[command(flatten)]
    args: GenerateArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    gesturegen::interrupt::install();
    gesturegen::cli::report(generate::run(cli.args))
}
