//! Helpers shared by the command-line tests (`mod common;` in each test file).

// Each test binary uses only some of them.
#![allow(dead_code)]

use std::ffi::OsStr;
use std::path::Path;
use std::process::{Command, Output};

/// Run the `gesturegen` binary of this build with `args` and collect its output.
pub fn gesturegen<S: AsRef<OsStr>>(args: &[S]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gesturegen"))
        .args(args)
        .output()
        .expect("run gesturegen")
}

/// A command's standard error as text.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A path as the `&str` a command line takes.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 path")
}
