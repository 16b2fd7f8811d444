//! `rbms experiment`: run, report, merge, list and show experiments, and
//! render the results page.

use std::path::Path;

use anyhow::{bail, Context, Result};
use rbms_core::domains::registry::Registry;

use crate::args::ExperimentCommand;
use crate::experiment::store::Record;
use crate::experiment::{html, provenance, report, results, runner, spec, store::Store};

pub fn run(registry: &Registry, c: ExperimentCommand) -> Result<()> {
    match c {
        ExperimentCommand::Run(a) => {
            let spec = spec::ExperimentSpec::load(&a.experiment)?;
            // A report folder that cannot be made is said now, not after
            // a run of hours.
            if let Some(out) = &a.report {
                std::fs::create_dir_all(out).with_context(|| {
                    format!("cannot create the report folder {}", out.display())
                })?;
            }
            let summary = runner::run(registry, &spec, &a.profile, &a.store, a.shard, a.quiet)?;
            let records =
                Store::open_to_read(&a.store)?.records(Some(&spec.name), Some(&a.profile))?;
            if !a.quiet {
                if spec.kind == spec::Kind::Sweep {
                    print!("{}", report::summary_table(&spec, &records));
                }
                println!(
                    "{}: {} jobs run, {} already in {}, {} left to another run on it, {} failed",
                    spec.name,
                    summary.ran,
                    summary.skipped,
                    a.store.display(),
                    summary.elsewhere,
                    summary.failed
                );
            }
            if let Some(out) = &a.report {
                let records = current_records(registry, &spec, &a.profile, records, &a.store)?;
                for path in report::write_report(&spec, &records, out)? {
                    println!("wrote {}", path.display());
                }
                if a.html {
                    println!(
                        "wrote {}",
                        html::write_page(&spec, out, Some(&records))?.display()
                    );
                }
            }
            Ok(())
        }
        ExperimentCommand::Report(a) => {
            let spec = spec::ExperimentSpec::load(&a.experiment)?;
            if !a.from_csv.is_empty() {
                let points = report::merge_csv_reports(&spec, &a.from_csv)?;
                let runs = provenance::runs_of(&spec.name, &a.from_csv)?;
                for path in report::write_merged_report(&spec, &points, runs, &a.out)? {
                    println!("wrote {}", path.display());
                }
                if a.html {
                    println!("wrote {}", html::write_page(&spec, &a.out, None)?.display());
                }
                return Ok(());
            }
            spec.profile(&a.profile)?;
            if !a.store.exists() {
                bail!(
                    "{}: no such results store (run the experiment first)",
                    a.store.display()
                );
            }
            let records =
                Store::open_to_read(&a.store)?.records(Some(&spec.name), Some(&a.profile))?;
            let records = current_records(registry, &spec, &a.profile, records, &a.store)?;
            for path in report::write_report(&spec, &records, &a.out)? {
                println!("wrote {}", path.display());
            }
            if a.html {
                println!(
                    "wrote {}",
                    html::write_page(&spec, &a.out, Some(&records))?.display()
                );
            }
            Ok(())
        }
        ExperimentCommand::Results(a) => {
            let current = std::fs::read_to_string(&a.page)
                .with_context(|| format!("the results page {}", a.page.display()))?;
            let (page, warnings) = results::render_page(&a.claims, &a.page, &current)?;
            for w in &warnings {
                eprintln!("warning: {w}");
            }
            if a.check {
                if page != current {
                    bail!(
                        "{} is stale: `rbms experiment results` rewrites it from {}",
                        a.page.display(),
                        a.claims.display()
                    );
                }
                println!("{} is current", a.page.display());
            } else if page == current {
                println!("{} is current", a.page.display());
            } else {
                rbms_io::write_atomically(&a.page, |w| w.write_all(page.as_bytes()))?;
                println!("wrote {}", a.page.display());
            }
            Ok(())
        }
        ExperimentCommand::Merge(a) => {
            // Every source is opened (and checked) before the target is
            // made, so a bad source leaves no empty store behind.
            let sources = a
                .stores
                .iter()
                .map(|path| Ok((path, Store::open_to_read(path)?)))
                .collect::<Result<Vec<_>>>()?;
            let mut into = Store::open(&a.into)?;
            for (path, source) in &sources {
                let (added, same) = into.merge_from(source, path)?;
                println!(
                    "{}: {added} records added, {same} already present",
                    path.display()
                );
            }
            Ok(())
        }
        ExperimentCommand::List => {
            for (name, text) in spec::BUILT_IN {
                let s = spec::ExperimentSpec::parse(text, name)?;
                println!(
                    "{name:<8} {} (profiles: {})",
                    s.title,
                    s.profiles.keys().cloned().collect::<Vec<_>>().join(", ")
                );
            }
            Ok(())
        }
        ExperimentCommand::Show { name } => match spec::BUILT_IN.iter().find(|(n, _)| *n == name) {
            Some((_, text)) => {
                print!("{text}");
                Ok(())
            }
            None => bail!("no built-in experiment `{name}`"),
        },
    }
}

/// The store's records of the profile that are its jobs as the file gives
/// them now (an error for one stored under other settings), saying on
/// stderr what is left out or missing.
fn current_records(
    registry: &Registry,
    spec: &spec::ExperimentSpec,
    profile: &str,
    records: Vec<Record>,
    store: &Path,
) -> Result<Vec<Record>> {
    let (records, others) = runner::current_records(registry, spec, profile, records, store)?;
    if others > 0 {
        eprintln!(
            "warning: {} holds {others} records of profile `{profile}` that are not jobs of the \
             experiment file as it is now (values, seeds or methods it no longer lists): the \
             report leaves them out",
            store.display()
        );
    }
    warn_if_incomplete(spec, profile, &records, store);
    Ok(records)
}

/// Say on stderr when the store holds fewer of the profile's jobs than it
/// defines (an interrupted run, one still going, or one shard of several):
/// the report then shows what there is, with fewer seeds at some points.
fn warn_if_incomplete(
    spec: &spec::ExperimentSpec,
    profile: &str,
    records: &[Record],
    store: &Path,
) {
    let Ok(p) = spec.profile(profile) else {
        return;
    };
    let methods = match spec.kind {
        spec::Kind::Sweep => spec.methods(p).len(),
        spec::Kind::MfmcTrace => 1,
    };
    let expected = p.values.len() * p.seeds.len() * methods;
    if records.len() < expected {
        eprintln!(
            "warning: {} holds {} of the {expected} jobs of profile `{profile}` (a run interrupted, \
             still going or sharded): the report shows those; run the experiment again to finish it",
            store.display(),
            records.len()
        );
    }
}
