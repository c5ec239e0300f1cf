//! Tests of the `stickslip` binary's offline subcommands: they run the real
//! binary, as a lab's script would.

mod first_hour;
mod general;
mod plots;
mod static_friction;
mod work_limits;

use std::path::PathBuf;
use std::process::{Command, Output};

/// Runs `stickslip` with `args` from the workspace root (so that
/// `examples/...` paths resolve).
pub fn stickslip(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_stickslip"))
        .args(args)
        .current_dir(workspace_root())
        .output()
        .expect("the stickslip binary runs")
}

pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A file under the system temp dir, unique to this process and `tag`,
/// removed on drop.
pub struct TempFile(pub PathBuf);

impl TempFile {
    pub fn new(tag: &str, contents: &str) -> Self {
        let p =
            std::env::temp_dir().join(format!("stickslip-cli-test-{}-{tag}", std::process::id()));
        std::fs::write(&p, contents).unwrap();
        TempFile(p)
    }

    pub fn path(&self) -> &str {
        self.0.to_str().unwrap()
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}
