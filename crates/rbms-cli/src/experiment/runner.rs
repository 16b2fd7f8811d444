//! Runs an experiment's jobs into a store: resumable (jobs already stored
//! are skipped), cooperative (jobs another run on the store claimed are
//! skipped too), shardable (`--shard K/N` takes every N-th group of jobs),
//! with a progress bar. Jobs are grouped by (condition, seed) so the
//! methods of a group share one training dataset; groups run concurrently
//! (a single job's search leaves cores idle between its parallel loops),
//! largest training sets first.

use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use rbms_core::domains::registry::{BuiltDomain, Registry};
use rbms_core::experiment::{run_job, training_data, JobOutcome, JobSettings};
use rbms_core::method::{mfmc_trace, Learner, MethodSettings};
use rbms_core::{Domain, Method};

use super::spec::{ExperimentSpec, Kind, Metric, Profile};
use super::store::{host_name, utc_timestamp, Record, Status, Store};
use crate::settings::from_toml;

/// `K/N`: shard `K` (0-based) of `N`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (k, n) = s
            .split_once('/')
            .ok_or_else(|| format!("`{s}`: expected K/N, e.g. 0/4"))?;
        let index: usize = k
            .trim()
            .parse()
            .map_err(|_| format!("`{s}`: K is not a number"))?;
        let count: usize = n
            .trim()
            .parse()
            .map_err(|_| format!("`{s}`: N is not a number"))?;
        if count == 0 || index >= count {
            return Err(format!("`{s}`: need 0 <= K < N"));
        }
        Ok(Shard { index, count })
    }
}

/// One (condition, seed) group and its jobs.
struct Group {
    x: f64,
    seed: u64,
}

fn x_key(x: f64) -> String {
    format!("{x}")
}

/// What a record was computed under besides its key: the condition's
/// domain settings and episodes, the domain's seconds per step, and the
/// profile's rollouts and RBMS settings (JSON).
fn condition(spec: &ExperimentSpec, profile: &Profile, x: f64, built: &BuiltDomain) -> String {
    serde_json::json!({
        "settings": built.settings,
        "episodes": spec.episodes(profile, x),
        "seconds_per_step": built.domain.options().seconds_per_step,
        "rollouts": profile.rollouts,
        "rbms": profile.rbms,
    })
    .to_string()
}

/// How the condition `now` differs from a stored one, if it does: the
/// fields both hold with different values (a record from an older version
/// may lack some; those are not compared).
fn changed(stored: &str, now: &str) -> Option<String> {
    let (Ok(serde_json::Value::Object(stored)), Ok(serde_json::Value::Object(now))) = (
        serde_json::from_str::<serde_json::Value>(stored),
        serde_json::from_str::<serde_json::Value>(now),
    ) else {
        return (stored != now).then(|| "its recorded condition is unreadable".to_string());
    };
    let mut differences = Vec::new();
    for (field, value) in &now {
        let Some(before) = stored.get(field) else {
            continue;
        };
        match (before, value) {
            (serde_json::Value::Object(a), serde_json::Value::Object(b)) => {
                for (key, v) in b {
                    if a.get(key) != Some(v) {
                        let was = a.get(key).map_or("unset".to_string(), |w| w.to_string());
                        differences.push(format!("{field}.{key} {was} -> {v}"));
                    }
                }
            }
            (a, b) if a != b => differences.push(format!("{field} {a} -> {b}")),
            _ => {}
        }
    }
    (!differences.is_empty()).then(|| differences.join(", "))
}

fn record_key(spec: &ExperimentSpec, profile: &str, x: f64, method: &str, seed: u64) -> String {
    format!("{}/{profile}/{}/{method}/{seed}", spec.name, x_key(x))
}

/// Each of the profile's values with the condition its jobs run under,
/// the domain built for it (so every setting is checked).
fn conditions(
    registry: &Registry,
    spec: &ExperimentSpec,
    profile: &Profile,
) -> Result<Vec<(f64, String)>> {
    profile
        .values
        .iter()
        .map(|&x| {
            let built = registry
                .build(
                    &spec.domain,
                    from_toml(spec.condition_settings(profile, x))?,
                )
                .with_context(|| format!("experiment `{}`, {} = {x}", spec.name, spec.x))?;
            if spec.metric == Metric::TimeStabilised
                && built.domain.options().seconds_per_step.is_none()
            {
                bail!(
                    "experiment `{}`: `metric = \"time-stabilised\"` needs a domain with a time \
                     step, and `{}` has none (use the default metric, the return)",
                    spec.name,
                    spec.domain
                );
            }
            Ok((x, condition(spec, profile, x, &built)))
        })
        .collect()
}

/// The names the profile's jobs store as their method (one per sweep
/// method, `mfmc-trace` for a trace).
fn method_names(spec: &ExperimentSpec, profile: &Profile) -> Vec<String> {
    match spec.kind {
        Kind::Sweep => spec
            .methods(profile)
            .iter()
            .map(|m| m.name().to_string())
            .collect(),
        Kind::MfmcTrace => vec!["mfmc-trace".to_string()],
    }
}

fn condition_of(conditions: &[(f64, String)], x: f64) -> &str {
    conditions
        .iter()
        .find(|(v, _)| v.to_bits() == x.to_bits())
        .map(|(_, c)| c.as_str())
        .expect("every value's condition is built")
}

/// A stored job computed under other settings than the file gives it.
fn stale(store: &Path, key: &str, what: &str) -> anyhow::Error {
    anyhow::anyhow!(
        "{}: job `{key}` is stored from a run with other settings than the experiment gives it \
         now ({what}); report the store with the experiment file it was run with, or run the \
         changed experiment into a new store",
        store.display()
    )
}

/// The records of `records` that are jobs of the profile as the experiment
/// file gives them now, and how many others it holds (of values, seeds or
/// methods the file no longer lists); an error if a job is stored under
/// other settings than the file gives it, as for a run into the store.
pub fn current_records(
    registry: &Registry,
    spec: &ExperimentSpec,
    profile_name: &str,
    records: Vec<Record>,
    store: &Path,
) -> Result<(Vec<Record>, usize)> {
    let profile = spec.profile(profile_name)?;
    let conditions = conditions(registry, spec, profile)?;
    let methods = method_names(spec, profile);
    let mut jobs = std::collections::HashMap::new();
    for &(x, ref condition) in &conditions {
        for &seed in &profile.seeds {
            for m in &methods {
                jobs.insert(
                    record_key(spec, profile_name, x, m, seed),
                    condition.as_str(),
                );
            }
        }
    }
    let (mut kept, mut others) = (Vec::new(), 0);
    for r in records {
        match jobs.get(r.key.as_str()) {
            None => others += 1,
            Some(condition) => {
                if let Some(what) = changed(&r.condition, condition) {
                    return Err(stale(store, &r.key, &what));
                }
                kept.push(r);
            }
        }
    }
    Ok((kept, others))
}

/// What a run did.
pub struct RunSummary {
    pub ran: usize,
    /// Jobs already stored.
    pub skipped: usize,
    /// Jobs left to another live run on the store, which claimed them.
    pub elsewhere: usize,
    pub failed: usize,
}

pub fn run(
    registry: &Registry,
    spec: &ExperimentSpec,
    profile_name: &str,
    store_path: &Path,
    shard: Option<Shard>,
    quiet: bool,
) -> Result<RunSummary> {
    let profile = spec.profile(profile_name)?;
    // Check every condition's settings before any work (or store).
    let conditions = conditions(registry, spec, profile)?;
    let condition_at = |x: f64| condition_of(&conditions, x);
    let mut store = Store::open(store_path)?;
    let methods = method_names(spec, profile);
    let groups: Vec<Group> = profile
        .values
        .iter()
        .flat_map(|&x| profile.seeds.iter().map(move |&seed| Group { x, seed }))
        .enumerate()
        .filter(|(g, _)| shard.is_none_or(|s| g % s.count == s.index))
        .map(|(_, g)| g)
        .collect();
    let total = groups.len() * methods.len();
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total as u64)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{msg:30} [{bar:30}] {pos}/{len} jobs, {elapsed} elapsed, ETA {eta}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    let mut summary = RunSummary {
        ran: 0,
        skipped: 0,
        elsewhere: 0,
        failed: 0,
    };
    // Resume: the methods of each group not yet in the store.
    let mut work: Vec<(&Group, Vec<&String>)> = Vec::new();
    for group in &groups {
        let mut pending = Vec::new();
        for m in &methods {
            let key = record_key(spec, profile_name, group.x, m, group.seed);
            match store.condition(&key)? {
                None => pending.push(m),
                Some(stored) => {
                    if let Some(what) = changed(&stored, condition_at(group.x)) {
                        return Err(stale(store_path, &key, &what));
                    }
                }
            }
        }
        summary.skipped += methods.len() - pending.len();
        bar.inc((methods.len() - pending.len()) as u64);
        if !pending.is_empty() {
            work.push((group, pending));
        }
    }
    // Largest training sets first (a stable sort, so ties keep the
    // profile's order): a figure's run then ends on small groups rather
    // than leaving one core idle beside its largest. Records are read back
    // in key order, so the order changes no result.
    work.sort_by_key(|(group, _)| std::cmp::Reverse(spec.episodes(profile, group.x)));
    let pending: usize = work.iter().map(|(_, methods)| methods.len()).sum();
    if pending > 0 && !quiet {
        // Said before any job runs, so a user who stops a long run knows
        // that nothing finished is lost.
        bar.suspend(|| {
            eprintln!(
                "{}: {pending} of {total} jobs to run into {}; stop it at any time, \
                 and the same command resumes",
                spec.name,
                store_path.display()
            )
        });
    }
    // Groups are independent: one worker thread per rayon thread takes
    // groups in turn (their jobs' parallel loops share the rayon pool), so
    // at most that many groups are in flight. This thread is the store's
    // only writer and commits each record as it arrives; on an error it
    // raises `stop`, and the workers end after their current job. Results
    // do not depend on the order or the thread count.
    let workers = rayon::current_num_threads().clamp(1, work.len().max(1));
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let (records, received) = mpsc::channel::<Result<Record>>();
    // Jobs skipped because another run on the store claimed them.
    let elsewhere = AtomicUsize::new(0);
    let ran = std::thread::scope(|scope| -> Result<()> {
        for _ in 0..workers {
            let records = records.clone();
            let (work, next, stop) = (&work, &next, &stop);
            let run = RunContext {
                registry,
                spec,
                profile_name,
                profile,
                bar: &bar,
                stop,
            };
            let elsewhere = &elsewhere;
            scope.spawn(move || {
                // Claim each group's jobs just before running them, so runs
                // sharing the store split the work; each worker has its own
                // connection for that.
                let worked = (|| -> Result<()> {
                    let mut claims = Store::open(store_path)?;
                    while !stop.load(Ordering::Relaxed) {
                        let Some((group, pending)) = work.get(next.fetch_add(1, Ordering::Relaxed))
                        else {
                            break;
                        };
                        let keys: Vec<String> = pending
                            .iter()
                            .map(|m| record_key(spec, profile_name, group.x, m, group.seed))
                            .collect();
                        let claimed = claims.claim(&keys)?;
                        let mine: Vec<&String> = pending
                            .iter()
                            .zip(claimed)
                            .filter_map(|(&m, c)| c.then_some(m))
                            .collect();
                        elsewhere.fetch_add(pending.len() - mine.len(), Ordering::Relaxed);
                        run.bar.inc((pending.len() - mine.len()) as u64);
                        if !mine.is_empty() {
                            run.group(group, &mine, &records)?;
                        }
                    }
                    Ok(())
                })();
                if let Err(e) = worked {
                    let _ = records.send(Err(e));
                }
            });
        }
        drop(records);
        let mut write = || -> Result<()> {
            for record in &received {
                let record = record?;
                if record.status != Status::Ok {
                    summary.failed += 1;
                }
                store.insert(&record)?;
                summary.ran += 1;
                bar.inc(1);
            }
            Ok(())
        };
        let written = write();
        if written.is_err() {
            stop.store(true, Ordering::Relaxed);
        }
        written
    });
    // Jobs claimed but not finished (after an error) are free again.
    let released = store.release_claims();
    ran?;
    released?;
    bar.finish_and_clear();
    summary.elsewhere = elsewhere.into_inner();
    Ok(summary)
}

/// What every group of one run shares.
struct RunContext<'a> {
    registry: &'a Registry,
    spec: &'a ExperimentSpec,
    profile_name: &'a str,
    profile: &'a Profile,
    bar: &'a ProgressBar,
    /// Raised by the writer when it stops on an error.
    stop: &'a AtomicBool,
}

impl RunContext<'_> {
    /// Run one group's pending methods on one training dataset, sending each
    /// record as it completes, until `stop` is raised. A failing job is a
    /// failed record, not an error.
    fn group(
        &self,
        group: &Group,
        pending: &[&String],
        records: &mpsc::Sender<Result<Record>>,
    ) -> Result<()> {
        let RunContext {
            registry,
            spec,
            profile_name,
            profile,
            bar,
            stop,
        } = *self;
        let settings = spec.condition_settings(profile, group.x);
        let built = registry.build(&spec.domain, from_toml(settings)?)?;
        let domain = built.domain.as_ref();
        let episodes = spec.episodes(profile, group.x);
        let condition = condition(spec, profile, group.x, &built);
        let data = training_data(domain, episodes, group.seed)?;
        // ML's fit of the group's data, shared by the methods that need it.
        let learner = Learner::new(domain, &data);
        for &method in pending {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            bar.set_message(format!(
                "{} = {} {method} seed {}",
                spec.x,
                x_key(group.x),
                group.seed
            ));
            let started = std::time::Instant::now();
            let mut record = Record {
                key: record_key(spec, profile_name, group.x, method, group.seed),
                experiment: spec.name.clone(),
                profile: profile_name.to_string(),
                condition: condition.clone(),
                x: group.x,
                method: method.clone(),
                seed: group.seed,
                theta: None,
                true_return: None,
                true_se: None,
                mean_steps: None,
                mfmc: None,
                evaluations: None,
                transitions: data.len() as i64,
                wall_seconds: 0.0,
                code_version: env!("RBMS_CODE_VERSION").to_string(),
                status: Status::Ok,
                error: None,
                extra: None,
                host: Some(host_name()),
                threads: Some(rayon::current_num_threads() as i64),
                finished: None,
            };
            let outcome = match spec.kind {
                Kind::Sweep => {
                    let m = Method::parse(method).expect("validated method names");
                    let job = JobSettings {
                        rollouts: profile.rollouts,
                        methods: MethodSettings {
                            rbms: profile.rbms.clone(),
                            ..MethodSettings::default()
                        },
                    };
                    run_job(&learner, m, group.seed, &job, &|_| {})
                        .map(|o| fill_from_outcome(&mut record, &o))
                        .map_err(anyhow::Error::from)
                }
                Kind::MfmcTrace => trace_job(domain, &data, group.seed, profile, &mut record),
            };
            if let Err(e) = outcome {
                record.status = Status::Failed;
                record.error = Some(format!("{e:#}"));
            }
            record.wall_seconds = started.elapsed().as_secs_f64();
            record.finished = Some(utc_timestamp(std::time::SystemTime::now()));
            if records.send(Ok(record)).is_err() {
                break; // the writer has stopped
            }
        }
        Ok(())
    }
}

fn fill_from_outcome(r: &mut Record, o: &JobOutcome) {
    r.theta = o
        .theta
        .as_ref()
        .map(|t| serde_json::to_string(t).expect("JSON"));
    r.true_return = Some(o.evaluation.mean_return);
    r.true_se = Some(o.evaluation.standard_error);
    r.mean_steps = Some(o.evaluation.mean_steps());
    r.mfmc = o.mfmc.as_ref().map(|m| m.mean_return);
    r.evaluations = o.evaluations.map(|e| e as i64);
    // What the columns do not hold: how many of the MFMC episodes ran out
    // of data, and how RBMS chose its answer.
    r.extra = Some(
        serde_json::json!({
            "mfmc_exhausted_episodes": o.mfmc.as_ref().map(|m| m.exhausted_episodes),
            "selection": o.selection,
        })
        .to_string(),
    );
}

/// Fig. 2: the true-model policy's MFMC episodes, with the data's states.
fn trace_job(
    domain: &dyn Domain,
    data: &rbms_core::Dataset,
    seed: u64,
    profile: &Profile,
    r: &mut Record,
) -> Result<()> {
    if data.dim() < 2 {
        bail!("a phase plot needs at least two state dimensions");
    }
    let est = mfmc_trace(domain, data, profile.rbms.episodes_p, seed)?;
    let points: Vec<[f64; 2]> = (0..data.len())
        .map(|i| [data.state(i)[0], data.state(i)[1]])
        .collect();
    let matches: Vec<serde_json::Value> = est
        .trace
        .iter()
        .map(|m| {
            let (s, n) = (data.state(m.transition), data.next_state(m.transition));
            serde_json::json!([m.episode, s[0], s[1], n[0], n[1], m.distance])
        })
        .collect();
    r.mfmc = Some(est.mean_return);
    r.extra = Some(serde_json::json!({ "data_points": points, "matches": matches }).to_string());
    Ok(())
}
