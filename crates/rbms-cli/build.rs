//! Stamps the binary with the commit it was built from, for the results
//! store's `code_version` (`0.1.0+abc123def456`, `+dirty` with uncommitted
//! changes; just the package version outside a git checkout).

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let version = std::env::var("CARGO_PKG_VERSION").unwrap_or_default();
    let stamp = match git(&["rev-parse", "--short=12", "HEAD"]) {
        Some(commit) if !commit.is_empty() => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            format!("{version}+{commit}{}", if dirty { ".dirty" } else { "" })
        }
        _ => version,
    };
    println!("cargo:rustc-env=RBMS_CODE_VERSION={stamp}");
    // Re-stamp when the checked-out commit or the working tree changes.
    if let Some(dir) = git(&["rev-parse", "--git-dir"]) {
        let dir = std::path::Path::new(&dir);
        for f in ["HEAD", "index"] {
            println!("cargo:rerun-if-changed={}", dir.join(f).display());
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}
