//! One module per command; each turns its arguments into core calls,
//! writes its files, and renders its report (typed `Serialize` structs for
//! `--json`). No command plans, fits or runs MFMC itself: that is
//! `rbms_core::method`'s.

mod collect;
mod demo;
mod evaluate;
mod experiment;
mod fit;
mod mfmc;
mod sensitivity;

use std::path::Path;

use anyhow::{bail, Result};
use rbms_core::domains::registry::Registry;

use crate::args::{Cli, Command};

/// Run a parsed command line with the domains of `registry`.
pub fn run(registry: &Registry, cli: Cli) -> Result<()> {
    match cli.command {
        Command::Collect(a) => collect::run(registry, a),
        Command::Fit(a) => fit::run(registry, a),
        Command::Evaluate(a) => evaluate::run(registry, a),
        Command::Mfmc(a) => mfmc::run(registry, a),
        Command::Sensitivity(a) => sensitivity::run(registry, a),
        Command::Demo(a) => demo::run(registry, a),
        Command::Experiment(c) => experiment::run(registry, c),
    }
}

/// Check a command's output files before its work, so that a run of
/// minutes does not end in an error it could have given at once: each
/// output's folder must exist, and no output may be one of the inputs
/// (writing is atomic, so `--out` naming the dataset would replace it
/// without a word). `inputs` and `outputs` are (flag, path) pairs.
fn check_outputs(inputs: &[(&str, &Path)], outputs: &[(&str, &Path)]) -> Result<()> {
    for &(flag, out) in outputs {
        let folder = match out.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        if !folder.is_dir() {
            bail!(
                "{flag} {}: the folder {} does not exist",
                out.display(),
                folder.display()
            );
        }
        for &(input_flag, input) in inputs {
            if same_file(input, out) {
                bail!(
                    "{flag} {} is the input {input_flag} {}: writing it would replace the input",
                    out.display(),
                    input.display()
                );
            }
        }
    }
    Ok(())
}

/// Whether `a` and `b` name one existing file (through links too).
fn same_file(a: &Path, b: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if let (Ok(a), Ok(b)) = (a.metadata(), b.metadata()) {
            return (a.dev(), a.ino()) == (b.dev(), b.ino());
        }
        false
    }
    #[cfg(not(unix))]
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An output that is an input, by another name or a hard link, is
    /// refused, and so is one in a missing folder; a new file beside the
    /// input, or in the working folder, passes.
    #[test]
    fn outputs_may_not_be_inputs_or_lie_in_missing_folders() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("d.csv");
        std::fs::write(&data, "x").unwrap();
        let linked = dir.path().join("linked.csv");
        std::fs::hard_link(&data, &linked).unwrap();
        let dotted = dir.path().join(".").join("d.csv");
        let inputs = [("--data", data.as_path())];
        for out in [&data, &linked, &dotted] {
            let e = check_outputs(&inputs, &[("--out", out)]).unwrap_err();
            assert!(e.to_string().contains("is the input --data"), "{e}");
        }
        let missing = dir.path().join("nodir").join("m.json");
        let e = check_outputs(&inputs, &[("--out", &missing)]).unwrap_err();
        assert!(e.to_string().ends_with("nodir does not exist"), "{e}");
        check_outputs(&inputs, &[("--out", &dir.path().join("m.json"))]).unwrap();
        check_outputs(&inputs, &[("--out", Path::new("m.json"))]).unwrap();
    }
}
