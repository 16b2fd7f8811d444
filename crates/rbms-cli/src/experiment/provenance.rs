//! Where and how a report's numbers were computed. Every report writes
//! `<name>.provenance.toml` beside its `<name>.csv`: the runs whose records
//! it aggregates (experiment, profile, code versions, machines, when, how
//! long), and the hash of the CSV it describes, so a CSV rewritten without
//! it is not mistaken for the one described. A report merged from CSVs
//! carries the runs of its inputs.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use rbms_io::model_file::file_hash;
use rbms_io::write_atomically;
use serde::{Deserialize, Serialize};

use super::store::{parse_utc_timestamp, Record, Status};
use crate::plot::with_extension_appended;

/// The provenance file of one CSV.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// FNV-1a of the CSV's bytes when this file was written.
    pub csv_hash: String,
    /// The runs whose records the CSV aggregates.
    #[serde(default, rename = "run")]
    pub runs: Vec<Run>,
}

/// One run of an experiment's profile, as its records show it. Anything a
/// record does not hold (records from before a field was recorded) is
/// absent, never guessed.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Run {
    pub experiment: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub profile: Option<String>,
    /// The code versions that computed the records (`version+commit`, with
    /// `.dirty` for uncommitted changes).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub code: Vec<String>,
    /// The machines: host name and the run's threads.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub machines: Vec<String>,
    /// The first job's start and the last job's end (RFC 3339, UTC), or
    /// just the day (`YYYY-MM-DD`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub started: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finished: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jobs: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failed: Option<usize>,
    /// The sum of the jobs' wall times (jobs of a run share the machine).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub job_seconds: Option<f64>,
    /// Elapsed time from the first job's start to the last job's end.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_seconds: Option<f64>,
    /// How the entry was derived, when a report did not record it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub derived: Option<String>,
}

/// What is known of a CSV's provenance.
#[derive(Clone, Debug, PartialEq)]
pub enum Known {
    Recorded(Provenance),
    /// No provenance file beside it.
    Missing,
    /// A provenance file of another version of the CSV.
    Stale,
}

impl Known {
    /// A line per run, or one saying the provenance is not recorded.
    pub fn lines(&self) -> Vec<String> {
        match self {
            Known::Recorded(p) if !p.runs.is_empty() => p.runs.iter().map(Run::line).collect(),
            Known::Recorded(_) | Known::Missing => vec!["not recorded".to_string()],
            Known::Stale => vec![
                "not recorded (its provenance file describes another version of the CSV)"
                    .to_string(),
            ],
        }
    }
}

/// `<stem>.provenance.toml` for `<stem>.csv`.
pub fn path_for(csv: &Path) -> PathBuf {
    let s = csv.to_string_lossy();
    with_extension_appended(
        Path::new(s.strip_suffix(".csv").unwrap_or(&s)),
        "provenance.toml",
    )
}

impl Run {
    /// The run that computed `records` (one experiment's profile).
    pub fn of_records(experiment: &str, profile: &str, records: &[Record]) -> Run {
        let distinct = |f: &dyn Fn(&Record) -> Option<String>| -> Vec<String> {
            records
                .iter()
                .filter_map(f)
                .collect::<BTreeSet<_>>()
                .into_iter()
                .collect()
        };
        // Start and end of each job whose end was recorded.
        let spans: Vec<(f64, f64)> = records
            .iter()
            .filter_map(|r| {
                let end = parse_utc_timestamp(r.finished.as_deref()?)?;
                Some((end - r.wall_seconds, end))
            })
            .collect();
        let first = spans.iter().map(|s| s.0).reduce(f64::min);
        let last = spans.iter().map(|s| s.1).reduce(f64::max);
        let stamp = |t: f64| {
            super::store::utc_timestamp(
                std::time::UNIX_EPOCH + std::time::Duration::from_secs_f64(t.max(0.0)),
            )
        };
        // To the millisecond, as the timestamps.
        let ms = |s: f64| (s * 1000.0).round() / 1000.0;
        Run {
            experiment: experiment.to_string(),
            profile: Some(profile.to_string()),
            code: distinct(&|r| Some(r.code_version.clone())),
            machines: distinct(&|r| {
                r.host.as_ref().map(|h| match r.threads {
                    Some(t) => format!("{h} ({t} threads)"),
                    None => h.clone(),
                })
            }),
            started: first.map(stamp),
            finished: last.map(stamp),
            jobs: Some(records.len()),
            failed: Some(records.iter().filter(|r| r.status != Status::Ok).count()),
            job_seconds: Some(ms(records.iter().map(|r| r.wall_seconds).sum())),
            // Elapsed only when every job's end is known.
            wall_seconds: (spans.len() == records.len())
                .then(|| first.zip(last).map(|(a, b)| ms(b - a)))
                .flatten(),
            derived: None,
        }
    }

    /// One line: profile, code, date, machine, wall time, each "not
    /// recorded" where it is not.
    pub fn line(&self) -> String {
        let mut parts = vec![match &self.profile {
            Some(p) => format!("{}, {p} profile", self.experiment),
            None => format!("{}, profile not recorded", self.experiment),
        }];
        parts.push(if self.code.is_empty() {
            "code not recorded".to_string()
        } else {
            format!("code {}", self.code.join(", "))
        });
        let day = |s: &Option<String>| s.as_deref().map(|s| s.get(..10).unwrap_or(s).to_string());
        parts.push(match (day(&self.started), day(&self.finished)) {
            (Some(a), Some(b)) if a != b => format!("{a} to {b}"),
            (Some(d), _) | (None, Some(d)) => d,
            (None, None) => "date not recorded".to_string(),
        });
        parts.push(if self.machines.is_empty() {
            "machine not recorded".to_string()
        } else {
            self.machines.join(", ")
        });
        let jobs = match (self.jobs, self.failed) {
            (Some(n), Some(f)) if f > 0 => Some(format!("{n} jobs, {f} failed")),
            (Some(n), _) => Some(format!("{n} jobs")),
            (None, _) => None,
        };
        let job_time = self
            .job_seconds
            .map(|s| format!("{} of job time", duration(s)));
        let detail = [jobs, job_time].into_iter().flatten().collect::<Vec<_>>();
        let detail = if detail.is_empty() {
            String::new()
        } else {
            format!(" ({})", detail.join(", "))
        };
        parts.push(match self.wall_seconds {
            Some(s) => format!("wall time {}{detail}", duration(s)),
            None => format!("wall time not recorded{detail}"),
        });
        if let Some(how) = &self.derived {
            parts.push(format!("derived from {how}"));
        }
        parts.join("; ")
    }
}

/// Seconds as `42 s`, `12.9 min` or `2.1 h`.
pub fn duration(seconds: f64) -> String {
    if seconds < 90.0 {
        format!("{seconds:.0} s")
    } else if seconds < 90.0 * 60.0 {
        format!("{:.1} min", seconds / 60.0)
    } else {
        format!("{:.1} h", seconds / 3600.0)
    }
}

/// Write the provenance of the CSV at `csv` (just written) beside it.
pub fn write(csv: &Path, runs: Vec<Run>) -> Result<PathBuf> {
    let provenance = Provenance {
        csv_hash: file_hash(csv)?,
        runs,
    };
    let path = path_for(csv);
    let text = format!(
        "# Where and how the numbers of {} were computed (written by `rbms experiment report`).\n{}",
        csv.file_name().unwrap_or_default().to_string_lossy(),
        toml::to_string(&provenance).context("serialising the provenance")?
    );
    write_atomically(&path, |w| w.write_all(text.as_bytes()))?;
    Ok(path)
}

/// The provenance of the CSV at `csv`; a provenance file that does not
/// parse is an error naming it.
pub fn read(csv: &Path) -> Result<Known> {
    let path = path_for(csv);
    if !path.exists() {
        return Ok(Known::Missing);
    }
    let text = std::fs::read_to_string(&path).with_context(|| path.display().to_string())?;
    let provenance: Provenance =
        toml::from_str(&text).with_context(|| format!("{}: invalid provenance", path.display()))?;
    Ok(if provenance.csv_hash == file_hash(csv)? {
        Known::Recorded(provenance)
    } else {
        Known::Stale
    })
}

/// The runs behind several CSVs (a report merged from them): each input's
/// recorded runs once, and for an input without a current provenance file
/// an entry saying so.
pub fn runs_of(experiment: &str, csvs: &[PathBuf]) -> Result<Vec<Run>> {
    let mut runs: Vec<Run> = Vec::new();
    for csv in csvs {
        let known = match read(csv)? {
            Known::Recorded(p) => p.runs,
            Known::Missing | Known::Stale => vec![Run {
                experiment: experiment.to_string(),
                derived: Some(format!(
                    "{}, whose provenance is not recorded",
                    csv.display()
                )),
                ..Run::default()
            }],
        };
        for run in known {
            if !runs.contains(&run) {
                runs.push(run);
            }
        }
    }
    Ok(runs)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(seed: u64, wall: f64, finished: Option<&str>, host: Option<&str>) -> Record {
        Record {
            key: format!("e/quick/0/ml/{seed}"),
            experiment: "e".into(),
            profile: "quick".into(),
            condition: "{}".into(),
            x: 0.0,
            method: "ml".into(),
            seed,
            theta: None,
            true_return: Some(1.0),
            true_se: None,
            mean_steps: None,
            mfmc: None,
            evaluations: None,
            transitions: 10,
            wall_seconds: wall,
            code_version: "0.1.0+abc".into(),
            status: Status::Ok,
            error: None,
            extra: None,
            host: host.map(String::from),
            threads: host.map(|_| 2),
            finished: finished.map(String::from),
        }
    }

    /// A run's line says what its records hold and "not recorded" for the
    /// rest: the elapsed time only when every job's end is known.
    #[test]
    fn a_runs_line_holds_what_its_records_recorded() {
        let timed = [
            record(1, 60.0, Some("2026-01-31T12:01:00Z"), Some("lab")),
            record(2, 20.0, Some("2026-01-31T12:10:00Z"), Some("lab")),
        ];
        let run = Run::of_records("e", "quick", &timed);
        assert_eq!(run.started.as_deref(), Some("2026-01-31T12:00:00.000Z"));
        assert_eq!(run.wall_seconds, Some(600.0));
        assert_eq!(
            run.line(),
            "e, quick profile; code 0.1.0+abc; 2026-01-31; lab (2 threads); \
             wall time 10.0 min (2 jobs, 80 s of job time)"
        );
        let old = [timed[0].clone(), record(3, 20.0, None, None)];
        let run = Run::of_records("e", "quick", &old);
        assert_eq!(run.wall_seconds, None);
        assert!(run
            .line()
            .ends_with("wall time not recorded (2 jobs, 80 s of job time)"));
        let nothing = Run {
            experiment: "e".into(),
            ..Run::default()
        };
        assert_eq!(
            nothing.line(),
            "e, profile not recorded; code not recorded; date not recorded; \
             machine not recorded; wall time not recorded"
        );
    }

    /// A provenance file describes the CSV it was written for: rewriting
    /// the CSV makes it stale, and a CSV without one is missing.
    #[test]
    fn provenance_files_describe_only_their_csv() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("fig.b0.1.csv");
        std::fs::write(&csv, "x,method\n").unwrap();
        assert_eq!(read(&csv).unwrap(), Known::Missing);
        let run = Run::of_records("e", "quick", &[record(1, 1.0, None, None)]);
        let path = write(&csv, vec![run.clone()]).unwrap();
        assert_eq!(path, dir.path().join("fig.b0.1.provenance.toml"));
        match read(&csv).unwrap() {
            Known::Recorded(p) => assert_eq!(p.runs, vec![run]),
            other => panic!("{other:?}"),
        }
        std::fs::write(&csv, "x,method\n1,ml\n").unwrap();
        assert_eq!(read(&csv).unwrap(), Known::Stale);
        std::fs::write(&path, "csv_hash = 3\n").unwrap();
        let message = format!("{:#}", read(&csv).unwrap_err());
        assert!(message.contains("fig.b0.1.provenance.toml"), "{message}");
    }
}
