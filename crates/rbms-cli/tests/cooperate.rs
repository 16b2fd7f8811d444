//! Runs that share a store cooperate: two real processes running one
//! experiment on one store at the same time both succeed, and the store
//! holds every job exactly once, computed once; claims of dead runs are
//! taken over, claims of runs on other hosts are respected.

use std::path::Path;
use std::process::{Command, Output, Stdio};

use rusqlite::Connection;

const BIN: &str = env!("CARGO_BIN_EXE_rbms");

/// A small mountain-car experiment of a few seconds.
const SPEC: &str = r#"
name = "pair"
title = "two runs, one store"
domain = "mountain-car"
x = "rock"
x_label = "rock"
methods = ["true-model", "ml", "rbms", "ml-tabular"]

[settings]
grid_x = 60
grid_v = 30
horizon = 150

[profiles.quick]
values = [0.0, 0.01, 0.02]
episodes = 30
seeds = [1, 2, 3]
rollouts = 5
rbms = { budget = 6, restarts = 1 }
"#;

const JOBS: usize = 3 * 3 * 4;

fn run(dir: &Path) -> Command {
    let mut c = Command::new(BIN);
    c.args(["experiment", "run", "pair.toml", "--store", "same.db"])
        .current_dir(dir)
        .env("RAYON_NUM_THREADS", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

/// The `N jobs run` of a run's summary line.
fn jobs_run(out: &Output) -> usize {
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "a run failed: {stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
        .lines()
        .find_map(|l| l.strip_prefix("pair: ")?.split(' ').next()?.parse().ok())
        .unwrap_or_else(|| panic!("no summary line in {stdout}"))
}

fn count(db: &Path, sql: &str) -> usize {
    Connection::open(db)
        .unwrap()
        .query_row(sql, [], |r| r.get::<_, i64>(0))
        .unwrap() as usize
}

#[test]
fn two_concurrent_runs_on_one_store_split_the_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("pair.toml"), SPEC).unwrap();
    let (first, second) = (run(d).spawn().unwrap(), run(d).spawn().unwrap());
    let (a, b) = (
        jobs_run(&first.wait_with_output().unwrap()),
        jobs_run(&second.wait_with_output().unwrap()),
    );
    let db = d.join("same.db");
    assert_eq!(count(&db, "SELECT COUNT(*) FROM records"), JOBS);
    assert_eq!(
        count(&db, "SELECT COUNT(*) FROM records WHERE status = 'ok'"),
        JOBS
    );
    // Computed once: the two runs' jobs add up to the experiment.
    assert_eq!(a + b, JOBS, "runs computed {a} and {b} jobs");
    assert_eq!(count(&db, "SELECT COUNT(*) FROM claims"), 0);
}

#[test]
fn claims_of_dead_runs_are_taken_over_and_other_hosts_respected() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("pair.toml"), SPEC).unwrap();
    // Create the store (a shard with no groups), then plant two claims:
    // one by a process of this host that has ended, one by a run on
    // another host.
    let db = d.join("same.db");
    let created = Command::new(BIN)
        .args(["experiment", "run", "pair.toml", "--store", "same.db"])
        .args(["--shard", "999/1000", "--quiet"])
        .current_dir(d)
        .output()
        .unwrap();
    assert!(created.status.success());
    let mut ended = Command::new("true").spawn().unwrap();
    let pid = ended.id();
    ended.wait().unwrap();
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap();
    let conn = Connection::open(&db).unwrap();
    let plant = |key: &str, host: &str, pid: u32| {
        conn.execute(
            "INSERT INTO claims (key, host, pid, started) VALUES (?1, ?2, ?3, 'x')",
            rusqlite::params![key, host, pid],
        )
        .unwrap()
    };
    plant("pair/quick/0/ml/1", host.trim(), pid);
    plant("pair/quick/0/rbms/1", "elsewhere.invalid", 1);
    let out = run(d).output().unwrap();
    assert_eq!(jobs_run(&out), JOBS - 1);
    let stored = |key: &str| {
        count(
            &db,
            &format!("SELECT COUNT(*) FROM records WHERE key = '{key}'"),
        )
    };
    assert_eq!(
        stored("pair/quick/0/ml/1"),
        1,
        "the dead claim was not taken over"
    );
    assert_eq!(
        stored("pair/quick/0/rbms/1"),
        0,
        "the other host's claim was ignored"
    );
    assert_eq!(count(&db, "SELECT COUNT(*) FROM claims"), 1);
}

/// A live run's claim is known by the lock on its owner file, not by
/// `/proc`: a claim whose start time `/proc` cannot confirm (as on a system
/// without `/proc`) is respected while its owner file is locked, and taken
/// over once the lock is gone. (Judged by `/proc` alone, the locked claim
/// would be taken over and its job computed twice.)
#[test]
fn a_claim_whose_owner_file_is_locked_is_alive_without_proc() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("pair.toml"), SPEC).unwrap();
    let db = d.join("same.db");
    let created = Command::new(BIN)
        .args(["experiment", "run", "pair.toml", "--store", "same.db"])
        .args(["--shard", "999/1000", "--quiet"])
        .current_dir(d)
        .output()
        .unwrap();
    assert!(created.status.success());
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap();
    let host = host.trim();
    // This test process is the live owner, under a start-time token that
    // `/proc` knows nothing of.
    let pid = std::process::id();
    let owner_file = d
        .join("same.db.owners")
        .join(format!("{host}-{pid}-token_1.lock"));
    let owner = std::fs::File::create(&owner_file).unwrap();
    owner.lock().unwrap();
    let conn = Connection::open(&db).unwrap();
    conn.execute(
        "INSERT INTO claims (key, host, pid, started) VALUES ('pair/quick/0/ml/1', ?1, ?2, 'token:1')",
        rusqlite::params![host, pid],
    )
    .unwrap();
    let out = run(d).output().unwrap();
    assert_eq!(jobs_run(&out), JOBS - 1, "the live claim was taken over");
    drop(owner);
    let out = run(d).output().unwrap();
    assert_eq!(
        jobs_run(&out),
        1,
        "the ended owner's claim was not taken over"
    );
    assert_eq!(count(&db, "SELECT COUNT(*) FROM claims"), 0);
    assert!(!owner_file.exists(), "the dead owner file was left behind");
}
