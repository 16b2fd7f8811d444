//! Experiment runs: resumable after `kill -9`, shardable and mergeable, and
//! independent of the thread count; reports write CSV and plots.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rusqlite::Connection;

const BIN: &str = env!("CARGO_BIN_EXE_rbms");

/// A small mountain-car experiment: coarse grid, short horizon, few jobs of
/// a fraction of a second each.
const SPEC: &str = r#"
name = "tiny"
title = "tiny test experiment"
domain = "mountain-car"
x = "rock"
x_label = "rock"
methods = ["true-model", "ml", "rbms", "ml-tabular"]

[settings]
grid_x = 60
grid_v = 30
horizon = 150

[profiles.quick]
values = [0.0, 0.01, 0.02, 0.03, 0.04]
episodes = 30
seeds = [1, 2, 3]
rollouts = 5
rbms = { budget = 6, restarts = 1 }
"#;

fn rbms(dir: &Path, args: &[&str], threads: &str) -> std::process::Output {
    Command::new(BIN)
        .args(args)
        .current_dir(dir)
        .env("RAYON_NUM_THREADS", threads)
        .output()
        .expect("run rbms")
}

fn run_ok(dir: &Path, args: &[&str], threads: &str) -> String {
    let out = rbms(dir, args, threads);
    assert!(
        out.status.success(),
        "rbms {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Every stored record without its timing, by key.
fn records(db: &Path) -> Vec<Vec<String>> {
    let conn = Connection::open(db).unwrap();
    let mut stmt = conn
        .prepare(
            "SELECT key, condition, x, method, seed, theta, true_return, true_se, mean_steps, mfmc, evaluations,
                    transitions, status, error FROM records ORDER BY key",
        )
        .unwrap();
    let rows = stmt
        .query_map([], |r| {
            (0..14)
                .map(|i| {
                    r.get::<_, rusqlite::types::Value>(i)
                        .map(|v| format!("{v:?}"))
                })
                .collect::<Result<Vec<_>, _>>()
        })
        .unwrap();
    rows.collect::<Result<_, _>>().unwrap()
}

const JOBS: usize = 5 * 3 * 4;

fn setup() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), SPEC).unwrap();
    dir
}

#[test]
fn killed_runs_resume_to_the_same_records_and_shards_merge() {
    let dir = setup();
    let d = dir.path();
    run_ok(
        d,
        &[
            "experiment",
            "run",
            "tiny.toml",
            "--store",
            "full.db",
            "--quiet",
        ],
        "2",
    );
    let full = records(&d.join("full.db"));
    assert_eq!(full.len(), JOBS);
    assert!(
        full.iter().all(|r| r[12].contains("ok")),
        "a job failed: {full:?}"
    );
    // Every record names the build that computed it: the package version,
    // plus the commit when built from a git checkout.
    let versions: Vec<String> = Connection::open(d.join("full.db"))
        .unwrap()
        .prepare("SELECT DISTINCT code_version FROM records")
        .unwrap()
        .query_map([], |r| r.get(0))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(versions, [env!("RBMS_CODE_VERSION")]);
    assert!(
        versions[0].starts_with(env!("CARGO_PKG_VERSION")),
        "{versions:?}"
    );
    // Built in a git checkout, the stamp names a real commit (not
    // necessarily HEAD: something may have been committed since).
    let git = |args: &[&str]| {
        Command::new("git")
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if git(&["rev-parse", "HEAD"]) {
        let commit = versions[0]
            .split_once('+')
            .map(|(_, c)| c.trim_end_matches(".dirty"))
            .unwrap_or_else(|| panic!("{versions:?} names no commit"));
        assert_eq!(commit.len(), 12, "{versions:?}");
        assert!(
            git(&["cat-file", "-e", &format!("{commit}^{{commit}}")]),
            "{versions:?}: not a commit of this repository"
        );
    }

    // kill -9 mid-run, then resume.
    let mut child = Command::new(BIN)
        .args([
            "experiment",
            "run",
            "tiny.toml",
            "--store",
            "killed.db",
            "--quiet",
        ])
        .current_dir(d)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let db = d.join("killed.db");
    let started = Instant::now();
    let count = || -> usize {
        Connection::open(&db)
            .and_then(|c| c.query_row("SELECT COUNT(*) FROM records", [], |r| r.get::<_, i64>(0)))
            .map(|n| n as usize)
            .unwrap_or(0)
    };
    while count() < 3 && started.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(10));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let at_kill = count();
    assert!(
        (3..JOBS).contains(&at_kill),
        "the kill did not land mid-run ({at_kill} of {JOBS})"
    );
    let resumed = rbms(
        d,
        &["experiment", "run", "tiny.toml", "--store", "killed.db"],
        "2",
    );
    let (said, told) = (
        String::from_utf8_lossy(&resumed.stdout),
        String::from_utf8_lossy(&resumed.stderr),
    );
    assert!(resumed.status.success(), "{told}");
    assert!(
        said.contains(&format!("{} jobs run, {at_kill} already", JOBS - at_kill)),
        "{said}"
    );
    // Before its first job a run says what it will do, and how to resume.
    assert!(
        told.contains(&format!(
            "{} of {JOBS} jobs to run into killed.db; stop it at any time, and the same command resumes",
            JOBS - at_kill
        )),
        "{told}"
    );
    assert_eq!(
        records(&db),
        full,
        "the resumed store differs from an uninterrupted run"
    );

    // Two shards, merged, equal the unsharded run.
    for k in ["0/2", "1/2"] {
        let store = format!("shard{}.db", &k[..1]);
        run_ok(
            d,
            &[
                "experiment",
                "run",
                "tiny.toml",
                "--store",
                &store,
                "--shard",
                k,
                "--quiet",
            ],
            "2",
        );
    }
    let (a, b) = (records(&d.join("shard0.db")), records(&d.join("shard1.db")));
    assert!(!a.is_empty() && !b.is_empty() && a.len() + b.len() == JOBS);
    run_ok(
        d,
        &[
            "experiment",
            "merge",
            "shard0.db",
            "shard1.db",
            "--into",
            "merged.db",
        ],
        "2",
    );
    assert_eq!(records(&d.join("merged.db")), full);
    // Merging again adds nothing and does not duplicate.
    let again = run_ok(
        d,
        &["experiment", "merge", "shard0.db", "--into", "merged.db"],
        "2",
    );
    assert!(again.contains("0 records added"), "{again}");
    assert_eq!(records(&d.join("merged.db")).len(), JOBS);

    // One thread gives the same stored numbers.
    run_ok(
        d,
        &[
            "experiment",
            "run",
            "tiny.toml",
            "--store",
            "one.db",
            "--quiet",
        ],
        "1",
    );
    assert_eq!(records(&d.join("one.db")), full, "1 and 2 threads differ");

    // The report writes CSV, PNG and SVG.
    let out = run_ok(
        d,
        &[
            "experiment",
            "report",
            "tiny.toml",
            "--store",
            "full.db",
            "--out",
            "res",
        ],
        "2",
    );
    assert!(out.contains("tiny.png"), "{out}");
    let csv = std::fs::read_to_string(d.join("res/tiny.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 5 * 4, "{csv}");
    assert!(std::fs::metadata(d.join("res/tiny.png")).unwrap().len() > 5_000);
    assert!(std::fs::read_to_string(d.join("res/tiny.svg"))
        .unwrap()
        .contains("rbms"));
}

#[test]
fn a_profile_runs_only_the_methods_it_lists() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let spec = SPEC.replace(
        "rollouts = 5",
        "rollouts = 5\nmethods = [\"ml\", \"true-model\"]",
    );
    std::fs::write(d.join("subset.toml"), spec).unwrap();
    run_ok(
        d,
        &[
            "experiment",
            "run",
            "subset.toml",
            "--store",
            "s.db",
            "--quiet",
        ],
        "2",
    );
    let methods: std::collections::BTreeSet<String> = records(&d.join("s.db"))
        .into_iter()
        .map(|r| r[3].clone())
        .collect();
    assert_eq!(
        methods.into_iter().collect::<Vec<_>>(),
        ["Text(\"ml\")", "Text(\"true-model\")"]
    );
}

/// The report of [`one_value`]'s experiment, written as `t.toml`, from
/// `s.db` into `rep`.
const REPORT_T: [&str; 7] = [
    "experiment",
    "report",
    "t.toml",
    "--store",
    "s.db",
    "--out",
    "rep",
];

/// [`SPEC`] cut to one value of `x`, the seeds `seeds` and three quick
/// methods (no search): a store of a few jobs in well under a second.
fn one_value(seeds: &[u64]) -> String {
    let seeds: Vec<String> = seeds.iter().map(u64::to_string).collect();
    SPEC.replace("values = [0.0, 0.01, 0.02, 0.03, 0.04]", "values = [0.0]")
        .replace(
            "seeds = [1, 2, 3]",
            &format!("seeds = [{}]", seeds.join(", ")),
        )
        .replace("\"rbms\", \"ml-tabular\"", "\"ml-tabular\"")
}

/// An experiment edited after a run (its episodes, grid, rollouts or RBMS
/// settings) and run again into the same store is refused, naming what
/// changed, rather than reporting the earlier settings' records under the
/// edited file; the unedited file still resumes.
#[test]
fn a_store_refuses_an_experiment_whose_settings_changed() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let spec = one_value(&[1]);
    std::fs::write(d.join("t.toml"), &spec).unwrap();
    let run = ["experiment", "run", "t.toml", "--store", "s.db", "--quiet"];
    run_ok(d, &run, "2");
    let stored = records(&d.join("s.db"));
    run_ok(d, &run, "2");
    assert_eq!(
        records(&d.join("s.db")),
        stored,
        "the unedited file resumes"
    );
    for (from, to, says) in [
        ("episodes = 30", "episodes = 40", "episodes 30 -> 40"),
        ("grid_x = 60", "grid_x = 70", "settings.grid_x 60 -> 70"),
        ("rollouts = 5", "rollouts = 6", "rollouts 5 -> 6"),
        ("budget = 6", "budget = 7", "rbms.budget 6 -> 7"),
    ] {
        std::fs::write(d.join("t.toml"), spec.replace(from, to)).unwrap();
        // Neither a run nor a report takes the old records for the new file.
        for command in [&run[..], &REPORT_T[..]] {
            let out = rbms(d, command, "2");
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(
                !out.status.success() && err.contains("other settings") && err.contains(says),
                "{to}: {err}"
            );
        }
    }
    // Seeds the file no longer lists are left out of its report, and said.
    std::fs::write(d.join("t.toml"), one_value(&[2])).unwrap();
    let out = rbms(d, &REPORT_T, "2");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "nothing of seed 2 is stored: {err}");
    assert!(
        err.contains("holds 3 records of profile `quick` that are not jobs of the experiment file"),
        "{err}"
    );
}

/// A report of a store that holds only part of a profile's jobs (here one
/// shard of two) says so on stderr, with the counts.
#[test]
fn a_report_of_an_incomplete_store_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let spec = one_value(&[1, 2]);
    std::fs::write(d.join("t.toml"), &spec).unwrap();
    let shard = [
        "experiment",
        "run",
        "t.toml",
        "--store",
        "s.db",
        "--shard",
        "0/2",
        "--quiet",
    ];
    run_ok(d, &shard, "2");
    let out = rbms(d, &REPORT_T, "2");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("warning: s.db holds 3 of the 6 jobs of profile `quick`"),
        "{err}"
    );
    run_ok(
        d,
        &["experiment", "run", "t.toml", "--store", "s.db", "--quiet"],
        "2",
    );
    let out = rbms(d, &REPORT_T, "2");
    assert!(
        !String::from_utf8_lossy(&out.stderr).contains("warning"),
        "complete now"
    );
}

/// Reading a store (a report, a merge's source) opens it read-only and
/// leaves nothing beside it; a merge whose source is bad makes no target.
#[test]
fn reading_a_store_writes_nothing_and_a_bad_merge_makes_no_target() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let spec = one_value(&[1]);
    std::fs::write(d.join("t.toml"), &spec).unwrap();
    run_ok(
        d,
        &["experiment", "run", "t.toml", "--store", "s.db", "--quiet"],
        "2",
    );
    let listing = || {
        let mut names: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    };
    let before = listing();
    let stored = records(&d.join("s.db"));
    run_ok(d, &REPORT_T, "2");
    let mut expected = before.clone();
    expected.push("rep".into());
    expected.sort();
    assert_eq!(listing(), expected, "a report adds its folder only");
    assert_eq!(records(&d.join("s.db")), stored);
    std::fs::write(d.join("junk.db"), "not a database").unwrap();
    let out = rbms(
        d,
        &["experiment", "merge", "s.db", "junk.db", "--into", "m.db"],
        "2",
    );
    assert!(!out.status.success(), "a bad source fails the merge");
    assert!(String::from_utf8_lossy(&out.stderr).contains("junk.db"));
    assert!(
        !d.join("m.db").exists() && !d.join("m.db.owners").exists(),
        "and makes no target"
    );
    run_ok(d, &["experiment", "merge", "s.db", "--into", "m.db"], "2");
    assert_eq!(records(&d.join("m.db")), stored);
}

/// The CSV columns that the records determine (all but the wall time), by
/// (x, method).
fn report_points(csv: &str) -> std::collections::BTreeMap<(String, String), Vec<String>> {
    csv.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<String> = l.split(',').map(String::from).collect();
            ((f[0].clone(), f[1].clone()), f[2..7].to_vec())
        })
        .collect()
}

#[test]
fn reports_of_methods_run_apart_merge_into_the_figure_of_one_run() {
    let dir = setup();
    let d = dir.path();
    let only =
        |methods: &str| SPEC.replace("\"true-model\", \"ml\", \"rbms\", \"ml-tabular\"", methods);
    std::fs::write(
        d.join("both.toml"),
        only("\"true-model\", \"ml\", \"ml-tabular\""),
    )
    .unwrap();
    std::fs::write(d.join("a.toml"), only("\"true-model\", \"ml\"")).unwrap();
    std::fs::write(d.join("b.toml"), only("\"ml\", \"ml-tabular\"")).unwrap();
    for (toml, out) in [("both.toml", "all"), ("a.toml", "a"), ("b.toml", "b")] {
        let store = format!("{out}.db");
        run_ok(
            d,
            &[
                "experiment",
                "run",
                toml,
                "--store",
                &store,
                "--quiet",
                "--report",
                out,
            ],
            "2",
        );
    }
    // ML is in both halves: its points must agree, and they are drawn once.
    // `experiment report both.toml` with these arguments.
    let report = |args: &[&str]| {
        let all: Vec<&str> = ["experiment", "report", "both.toml"]
            .into_iter()
            .chain(args.iter().copied())
            .collect();
        rbms(d, &all, "2")
    };
    let out = report(&[
        "--from-csv",
        "a/tiny.csv",
        "--from-csv",
        "b/tiny.csv",
        "--out",
        "merged",
        "--html",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let merged = String::from_utf8_lossy(&out.stdout);
    assert!(merged.contains("merged/tiny.png"), "{merged}");
    let read = |p: &str| std::fs::read_to_string(d.join(p)).unwrap();
    // Each report says where its numbers come from; the merged one carries
    // both inputs' runs, and so does its HTML page.
    let runs = |p: &str| read(p).matches("[[run]]").count();
    for input in ["a", "b"] {
        let provenance = read(&format!("{input}/tiny.provenance.toml"));
        for field in [
            "profile = \"quick\"",
            "code = [\"0.1.0+",
            "machines = [",
            "finished = \"",
            "jobs = ",
            "wall_seconds = ",
        ] {
            assert!(
                provenance.contains(field),
                "{input}: no `{field}` in\n{provenance}"
            );
        }
        assert_eq!(runs(&format!("{input}/tiny.provenance.toml")), 1);
    }
    assert_eq!(runs("merged/tiny.provenance.toml"), 2);
    let page = read("merged/tiny.html");
    assert!(
        page.contains("<svg") && page.matches("tiny, quick profile; code").count() == 2,
        "{page}"
    );
    let (whole, joined) = (read("all/tiny.csv"), read("merged/tiny.csv"));
    assert_eq!(report_points(&joined), report_points(&whole));
    assert_eq!(report_points(&joined).len(), 5 * 3);
    // In the spec's method order, as a report of one store writes them.
    let methods = |csv: &str| {
        csv.lines()
            .skip(1)
            .map(|l| l.split(',').nth(1).unwrap().to_string())
            .collect::<Vec<_>>()
    };
    assert_eq!(methods(&joined), methods(&whole));
    assert!(std::fs::metadata(d.join("merged/tiny.png")).unwrap().len() > 5_000);
    // A dot in the experiment's name stays in every output's name.
    std::fs::write(
        d.join("dotted.toml"),
        read("both.toml").replace("name = \"tiny\"", "name = \"tiny-b0.1\""),
    )
    .unwrap();
    run_ok(
        d,
        &[
            "experiment",
            "report",
            "dotted.toml",
            "--from-csv",
            "a/tiny.csv",
            "--out",
            "dotted",
        ],
        "2",
    );
    for ext in ["csv", "png", "svg"] {
        assert!(
            d.join(format!("dotted/tiny-b0.1.{ext}")).exists(),
            "no tiny-b0.1.{ext}"
        );
    }

    let fails = |csv: &str, needle: &str| {
        std::fs::write(d.join("bad.csv"), csv).unwrap();
        let out = report(&[
            "--from-csv",
            "a/tiny.csv",
            "--from-csv",
            "bad.csv",
            "--out",
            "bad",
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{needle}: succeeded");
        assert!(err.contains(needle), "`{needle}` not in {err}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(!d.join("bad").exists(), "a failed merge wrote output");
    };
    let b = read("b/tiny.csv");
    let header = b.lines().next().unwrap();
    let first_ml = b.lines().find(|l| l.contains(",ml,")).unwrap();
    let line = 1 + b.lines().position(|l| l == first_ml).unwrap();
    // One result changed: the same point with other results.
    let mut f: Vec<&str> = first_ml.split(',').collect();
    let changed = format!("{}1", f[2]);
    f[2] = &changed;
    fails(
        &b.replace(first_ml, &f.join(",")),
        &format!(
            "bad.csv: line {line}: (rock = {}, ml) disagrees with a/tiny.csv: line",
            f[0]
        ),
    );
    fails(
        &format!("{header}\n0.5,ml,1,0,3,0,,1\n"),
        "bad.csv: line 2: rock = 0.5 is in none of experiment `tiny`'s profiles",
    );
    fails(
        &format!("{header}\n0.01,rbms-ps,1,0,3,0,,1\n"),
        "bad.csv: line 2: method `rbms-ps` is not one of",
    );
    fails(
        &format!("{header}\n0.01,ml,high,0,3,0,,1\n"),
        "bad.csv: line 2: `mean_return` is not a finite number: `high`",
    );
    fails(
        &format!("{header}\n0.01,ml,NaN,0,3,0,,1\n"),
        "bad.csv: line 2: `mean_return` is not a finite number: `NaN`",
    );
    // Empty only where every seed failed.
    fails(
        &format!("{header}\n0.01,ml,,0,3,0,,1\n"),
        "bad.csv: line 2: `mean_return` is empty although 3 of its 3 seeds succeeded",
    );
    fails(
        &format!("{header}\n0.01,ml,1,0,-3,0,,1\n"),
        "bad.csv: line 2: `seeds` is not a count",
    );
    fails(&format!("{header}\n0.01,ml,1,0\n"), "bad.csv: line 2");
    fails(
        &header.replace("mean_return", "mean_seconds"),
        "bad.csv: line 1: expected the header of experiment `tiny`'s report",
    );
    let out = report(&["--from-csv", "a/tiny.csv", "--store", "all.db"]);
    assert!(
        !out.status.success()
            && String::from_utf8_lossy(&out.stderr).contains("cannot be used with")
    );
}

#[test]
fn bad_experiments_and_stores_are_clear_errors() {
    let dir = setup();
    let d = dir.path();
    let fails = |args: &[&str], needle: &str| {
        let out = rbms(d, args, "2");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(err.contains(needle), "{args:?}: `{needle}` not in {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(!err.contains("panicked"));
    };
    std::fs::write(
        d.join("unknown.toml"),
        SPEC.replace("episodes = 30", "episodes = 30\nepisodez = 3"),
    )
    .unwrap();
    fails(&["experiment", "run", "unknown.toml"], "episodez");
    std::fs::write(
        d.join("type.toml"),
        SPEC.replace("rollouts = 5", "rollouts = \"five\""),
    )
    .unwrap();
    fails(&["experiment", "run", "type.toml"], "rollouts");
    std::fs::write(d.join("method.toml"), SPEC.replace("\"ml\",", "\"mle\",")).unwrap();
    fails(&["experiment", "run", "method.toml"], "mle");
    std::fs::write(
        d.join("subset.toml"),
        SPEC.replace("rollouts = 5", "rollouts = 5\nmethods = [\"rbms-ps\"]"),
    )
    .unwrap();
    fails(
        &["experiment", "run", "subset.toml"],
        "`profiles.quick.methods`: `rbms-ps` is not one of the experiment's",
    );
    std::fs::write(
        d.join("setting.toml"),
        SPEC.replace("horizon = 150", "horizon = 150\nrok = 1"),
    )
    .unwrap();
    fails(&["experiment", "run", "setting.toml"], "rok");
    // A figure that cannot be drawn is refused before any job runs, not
    // after them with a half-written report: a log-scale x through 0, and
    // a time metric on a domain without a time step.
    std::fs::write(
        d.join("log.toml"),
        SPEC.replace("x_label = \"rock\"", "x_label = \"rock\"\nlog_x = true"),
    )
    .unwrap();
    fails(
        &[
            "experiment",
            "run",
            "log.toml",
            "--store",
            "log.db",
            "--report",
            "log",
        ],
        "a log-scale x (`log_x = true`) needs every value > 0",
    );
    std::fs::write(
        d.join("timed.toml"),
        SPEC.replace(
            "x_label = \"rock\"",
            "x_label = \"rock\"\nmetric = \"time-stabilised\"",
        ),
    )
    .unwrap();
    fails(
        &[
            "experiment",
            "run",
            "timed.toml",
            "--store",
            "timed.db",
            "--report",
            "timed",
        ],
        "needs a domain with a time step, and `mountain-car` has none",
    );
    assert!(!d.join("log").exists() && !d.join("timed.db").exists());
    fails(
        &["experiment", "run", "tiny.toml", "--profile", "huge"],
        "huge",
    );
    fails(&["experiment", "run", "nope"], "nope");
    // A report folder that cannot be made fails before any job runs.
    std::fs::write(d.join("a-file"), "").unwrap();
    fails(
        &[
            "experiment",
            "run",
            "tiny.toml",
            "--store",
            "r.db",
            "--report",
            "a-file",
        ],
        "cannot create the report folder a-file",
    );
    assert!(!d.join("r.db").exists(), "no store was opened, no job run");
    std::fs::write(d.join("garbage.db"), "this is not a database, just text").unwrap();
    fails(
        &["experiment", "run", "tiny.toml", "--store", "garbage.db"],
        "garbage.db",
    );
    // Argument errors come from clap, with its usage hint on further lines.
    let out = rbms(
        d,
        &["experiment", "run", "tiny.toml", "--shard", "2/2"],
        "2",
    );
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("K < N"));
    fails(
        &["experiment", "report", "tiny.toml", "--store", "missing.db"],
        "missing.db",
    );
}

/// Every built-in figure's quick profile runs end to end and plots. Fig.
/// 3(a), the README's main job, runs its seed-1 groups (`--shard 0/2`) to
/// check the story it tells; the other sweeps run their first (condition,
/// seed) group only (`--shard 0/64`): every method and code path, in a
/// third of the time (multi-point log-x plots are `plot`'s unit tests).
#[test]
fn quick_profiles_of_every_built_in_figure_run_and_plot() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let listed = run_ok(d, &["experiment", "list"], "2");
    let names: Vec<&str> = listed
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert_eq!(names, ["fig2", "fig3a", "fig3b", "fig4a", "fig4b", "fig5"]);
    for name in names {
        let mut args = vec![
            "experiment",
            "run",
            name,
            "--profile",
            "quick",
            "--store",
            "q.db",
            "--report",
            "res",
        ];
        match name {
            "fig2" => {}
            "fig3a" => args.extend(["--shard", "0/2"]),
            _ => args.extend(["--shard", "0/64"]),
        }
        let out = run_ok(d, &args, "2");
        assert!(out.contains(" 0 failed"), "{name}: {out}");
        let png = std::fs::read(d.join(format!("res/{name}.png"))).unwrap();
        assert!(
            png.starts_with(b"\x89PNG") && png.len() > 10_000,
            "{name}: PNG of {} bytes",
            png.len()
        );
        let svg = std::fs::read_to_string(d.join(format!("res/{name}.svg"))).unwrap();
        if name == "fig2" {
            assert!(
                svg.contains("jumps") && svg.contains("50 episodes"),
                "fig2 SVG lacks its legend or panels"
            );
            // Every matched transition is a CSV row with its distance.
            let csv = std::fs::read_to_string(d.join("res/fig2.csv")).unwrap();
            let mut lines = csv.lines();
            assert_eq!(
                lines.next().unwrap(),
                "data_episodes,seed,artificial_episode,step,x,v,next_x,next_v,match_distance"
            );
            let rows: Vec<Vec<f64>> = lines
                .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
                .collect();
            assert!(rows.len() > 10, "{csv}");
            assert!(rows.iter().all(|r| r.len() == 9 && r[8] >= 0.0), "{csv}");
            // Both data sizes, each episode's steps numbered from 0.
            assert!(rows.iter().any(|r| r[0] == 5.0) && rows.iter().any(|r| r[0] == 50.0));
            assert!(rows
                .windows(2)
                .all(|w| w[1][3] == 0.0 || w[1][3] == w[0][3] + 1.0));
        } else {
            let spec = run_ok(d, &["experiment", "show", name], "2");
            for method in ["ml", "rbms", "ml-tabular"] {
                assert!(
                    spec.contains(&format!("\"{method}\"")),
                    "{name} lacks {method}"
                );
                assert!(
                    svg.lines().any(|l| l.trim() == method),
                    "{name}: the legend lacks {method}"
                );
            }
            let csv = std::fs::read_to_string(d.join(format!("res/{name}.csv"))).unwrap();
            // A header and a row per method at least.
            assert!(csv.lines().count() > 4, "{name}: {csv}");
            if name == "fig3a" {
                readme_main_job_tells_the_papers_story(&d.join("q.db"));
                the_html_report_opens_in_a_browser(d);
            }
            // Fig. 5's y is the time stabilised: its returns come too.
            let header = csv.lines().next().unwrap();
            let expected = if name == "fig5" {
                "x,method,mean_seconds,standard_error,seeds,failed,mfmc_mean,mean_wall_seconds,mean_return,return_standard_error"
            } else {
                "x,method,mean_return,standard_error,seeds,failed,mfmc_mean,mean_wall_seconds"
            };
            assert_eq!(header, expected, "{name}");
            let width = expected.split(',').count();
            assert!(
                csv.lines().all(|l| l.split(',').count() == width),
                "{name}: {csv}"
            );
        }
    }
}

/// The first of `names` on the PATH.
fn on_path(names: &[&str]) -> Option<std::path::PathBuf> {
    let path = std::env::var_os("PATH")?;
    names.iter().find_map(|n| {
        std::env::split_paths(&path)
            .map(|dir| dir.join(n))
            .find(|p| p.is_file())
    })
}

/// The red, green and blue of every pixel of an 8-bit RGB or RGBA PNG.
fn pixels(png_file: &Path) -> Vec<[u8; 3]> {
    let decoder = png::Decoder::new(std::fs::File::open(png_file).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let step = match info.color_type {
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        other => panic!("a screenshot in {other:?}"),
    };
    assert_eq!(info.bit_depth, png::BitDepth::Eight);
    buf[..info.buffer_size()]
        .chunks(step)
        .map(|p| [p[0], p[1], p[2]])
        .collect()
}

/// The HTML report of fig3a's quick profile (from the store the test ran
/// into) is a page a real browser draws: headless Chromium's screenshot of
/// it is not blank (over 5 % of it not background, many colours)
/// and shows the inline SVG figure (ML's blue line). It is self-contained:
/// no `src=` or `href=` reaches for another file or the network. Without
/// a browser the check is skipped with the reason, except under CI
/// (`CI=true`), where it fails.
fn the_html_report_opens_in_a_browser(d: &Path) {
    let out = run_ok(
        d,
        &[
            "experiment",
            "report",
            "fig3a",
            "--profile",
            "quick",
            "--store",
            "q.db",
            "--out",
            "html",
            "--html",
        ],
        "2",
    );
    assert!(out.contains("wrote html/fig3a.html"), "{out}");
    let page = std::fs::read_to_string(d.join("html/fig3a.html")).unwrap();
    for needed in [
        "<svg",
        "Selection decisions",
        "guarded",
        "Provenance",
        "rbms-safe",
    ] {
        assert!(page.contains(needed), "the page lacks {needed:?}");
    }
    assert!(
        !page.contains("src=") && !page.contains("href=") && !page.contains("<script"),
        "the page reaches outside itself"
    );
    let Some(browser) = on_path(&["chromium", "chromium-browser", "google-chrome"]) else {
        let reason = "no chromium on the PATH (Debian: apt-get install chromium)";
        if std::env::var("CI").is_ok_and(|v| v == "true") {
            panic!("under CI the HTML report must be opened in a browser: {reason}");
        }
        eprintln!("skipped: opening the HTML report in a browser: {reason}");
        return;
    };
    let shot = d.join("html/screenshot.png");
    let profile = tempfile::tempdir().unwrap();
    let mut child = Command::new(&browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--window-size=1200,1600",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg(format!("--screenshot={}", shot.display()))
        .arg(format!("file://{}", d.join("html/fig3a.html").display()))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {}: {e}", browser.display()));
    let started = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > Duration::from_secs(180) {
            let _ = child.kill();
            panic!("{} took over 3 minutes for a screenshot", browser.display());
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let pixels = pixels(&shot);
    assert_eq!(pixels.len(), 1200 * 1600, "the screenshot's size");
    let mut counts = std::collections::HashMap::new();
    for p in &pixels {
        *counts.entry(*p).or_insert(0usize) += 1;
    }
    let background = counts.values().max().copied().unwrap_or(0);
    let drawn = 1.0 - background as f64 / pixels.len() as f64;
    assert!(
        drawn > 0.05,
        "the screenshot is blank: {:.1} % drawn",
        100.0 * drawn
    );
    assert!(
        counts.len() > 100,
        "only {} colours in the screenshot",
        counts.len()
    );
    let ml_blue = counts.get(&[0, 0, 255]).copied().unwrap_or(0);
    assert!(
        ml_blue > 200,
        "the figure's ML line is missing ({ml_blue} blue pixels)"
    );
}

/// The README's main job (fig3a's quick profile; this test runs seed 1 of
/// it): ML never reaches the goal, RBMS is within 10 of the true-model
/// planner for c <= 0.01 and beats trimmed ML where the rock matters.
fn readme_main_job_tells_the_papers_story(db: &Path) {
    let conn = Connection::open(db).unwrap();
    let at = |x: f64, method: &str| -> f64 {
        conn.query_row(
            "SELECT true_return FROM records WHERE experiment = 'fig3a' AND method = ?1 AND abs(x - ?2) < 1e-9 AND seed = 1",
            rusqlite::params![method, x],
            |r| r.get(0),
        )
        .unwrap_or_else(|e| panic!("no fig3a {method} record at c = {x}: {e}"))
    };
    for c in [0.0, 0.01, 0.03] {
        assert!(at(c, "ml") <= -450.0, "ML reaches the goal at c = {c}");
    }
    for c in [0.0, 0.01] {
        let (rbms, truth) = (at(c, "rbms"), at(c, "true-model"));
        assert!(
            rbms >= truth - 10.0,
            "c = {c}: RBMS {rbms}, true model {truth}"
        );
    }
    let (rbms, trimmed) = (at(0.03, "rbms"), at(0.03, "ml-trimmed"));
    assert!(
        rbms >= trimmed + 20.0,
        "c = 0.03: RBMS {rbms}, trimmed ML {trimmed}"
    );
}
