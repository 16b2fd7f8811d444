//! Stamps the binary with the commit it was built from, for the results
//! store's `code_version` (`0.1.0+abc123def456`, `+dirty` with uncommitted
//! changes; just the package version outside a git checkout).

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    // `--no-optional-locks`: `git status` would otherwise refresh the
    // index it is watched through below, and the next build would see it
    // changed.
    let out = Command::new("git")
        .arg("--no-optional-locks")
        .args(args)
        .output()
        .ok()?;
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
    // Re-stamp when the commit (HEAD, the branch it names, packed refs),
    // the index or any source that goes into the binary changes.
    let mut watched: Vec<String> = ["HEAD", "index", "packed-refs"]
        .iter()
        .filter_map(|f| git(&["rev-parse", "--git-path", f]))
        .collect();
    watched.extend(
        git(&["symbolic-ref", "-q", "HEAD"]).and_then(|r| git(&["rev-parse", "--git-path", &r])),
    );
    watched.extend(["build.rs", "src", "experiments", "../rbms-core/src"].map(String::from));
    // Cargo treats a watched path that does not exist as changed on every
    // build (a fresh clone has no `packed-refs`), so only existing ones are
    // watched; creating one is a ref change that also touches `HEAD`'s ref.
    for path in watched.iter().filter(|p| std::path::Path::new(p).exists()) {
        println!("cargo:rerun-if-changed={path}");
    }
}
