//! Embeds the git commit the binary is built from (`HAIRTOOL_GIT_COMMIT`, "unknown" without
//! git), so that a report can say which code produced it.

use std::path::PathBuf;
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    if !out.status.success() {
        return None;
    }
    let s = String::from_utf8(out.stdout).ok()?.trim().to_string();
    (!s.is_empty()).then_some(s)
}

fn main() {
    let commit = git(&["rev-parse", "--short", "HEAD"]).unwrap_or_else(|| "unknown".to_string());
    println!("cargo:rustc-env=HAIRTOOL_GIT_COMMIT={commit}");

    // Rerun when HEAD moves: HEAD (a checkout), the branch's ref file (a commit) and
    // packed-refs, located with `--git-path` (right in worktrees too). Only existing files are
    // named: a missing one would rerun this script on every build.
    let mut names = vec!["HEAD".to_string(), "packed-refs".to_string()];
    if let Some(reference) = git(&["symbolic-ref", "-q", "HEAD"]) {
        names.push(reference);
    }
    let watched: Vec<PathBuf> =
        names.iter().filter_map(|n| git(&["rev-parse", "--git-path", n]).map(PathBuf::from)).collect();
    let mut any = false;
    for path in watched.iter().filter(|p| p.is_file()) {
        println!("cargo:rerun-if-changed={}", path.display());
        any = true;
    }
    if !any {
        // No git: rerun only when this script changes (not on every source edit).
        println!("cargo:rerun-if-changed=build.rs");
    }
}
