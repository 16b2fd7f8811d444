//! End-to-end tests of the `rbms` binary: the happy path, determinism, and
//! that every bad input fails with one clean `error:` line naming the file
//! and the line or field at fault, and never with a panic.
//!
//! Every command runs with its working directory in a fresh temp dir and
//! relative file names, so messages and JSON reports are comparable.

use std::ffi::OsStr;
use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_rbms");

/// The dataset header of the mountain-car domain.
const HEADER: &str = "episode,step,x,v,action,reward,next_x,next_v,terminated,truncated";
/// A valid transition row.
const ROW: &str = "0,0,-0.5,0.01,1,-1,-0.49,0.011,0,0";
/// The same episode's next two steps.
const ROW1: &str = "0,1,-0.5,0.01,1,-1,-0.49,0.011,0,0";
const ROW2: &str = "0,2,-0.5,0.01,1,-1,-0.49,0.011,0,0";
/// The domain setting used by the happy-path tests.
const ROCK: &str = "rock=0.005";

/// Run `rbms args...` in `dir` with extra environment variables.
fn rbms_env<S: AsRef<OsStr>>(dir: &Path, args: &[S], env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(BIN);
    cmd.args(args).current_dir(dir);
    // Keep the child's behaviour independent of the caller's environment.
    cmd.env_remove("RUST_BACKTRACE")
        .env_remove("RAYON_NUM_THREADS");
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("failed to spawn the rbms binary")
}

fn rbms<S: AsRef<OsStr>>(dir: &Path, args: &[S]) -> Output {
    rbms_env(dir, args, &[])
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8(bytes.to_vec()).expect("output is not UTF-8")
}

fn describe(args: &str, out: &Output) -> String {
    format!(
        "`rbms {args}`: {}\n--- stdout ---\n{}\n--- stderr ---\n{}",
        out.status,
        text(&out.stdout),
        text(&out.stderr)
    )
}

fn assert_no_panic(what: &str, stderr: &str) {
    assert!(
        !stderr.contains("panicked") && !stderr.contains("RUST_BACKTRACE"),
        "{what}: the binary panicked:\n{stderr}"
    );
}

/// Run and expect success; returns stdout.
#[track_caller]
fn ok<S: AsRef<OsStr>>(dir: &Path, args: &[S]) -> String {
    ok_env(dir, args, &[])
}

#[track_caller]
fn ok_env<S: AsRef<OsStr>>(dir: &Path, args: &[S], env: &[(&str, &str)]) -> String {
    let out = rbms_env(dir, args, env);
    let what = describe(&join(args), &out);
    assert_no_panic(&what, &text(&out.stderr));
    assert!(out.status.success(), "expected success: {what}");
    text(&out.stdout)
}

fn join<S: AsRef<OsStr>>(args: &[S]) -> String {
    args.iter()
        .map(|a| a.as_ref().to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join(" ")
}

/// Check a failed run: non-zero exit (not a signal), no panic, nothing on
/// stdout, and stderr is exactly one line `error: ...` containing every
/// needle. Returns that line.
#[track_caller]
fn assert_error(args: &str, out: &Output, needles: &[&str]) -> String {
    let what = describe(args, out);
    let stderr = text(&out.stderr);
    assert_no_panic(&what, &stderr);
    assert!(!out.status.success(), "expected failure: {what}");
    assert!(
        out.status.code().is_some(),
        "killed by a signal instead of exiting: {what}"
    );
    assert!(out.stdout.is_empty(), "stdout should be empty: {what}");
    assert!(
        stderr.starts_with("error: "),
        "stderr should start with `error: `: {what}"
    );
    assert!(
        stderr.ends_with('\n') && stderr.lines().count() == 1,
        "the error should be exactly one line: {what}"
    );
    let line = stderr.trim_end().to_string();
    for n in needles {
        assert!(line.contains(n), "error should contain {n:?}: {what}");
    }
    line
}

/// Run, expect failure, and check the message (see [`assert_error`]).
#[track_caller]
fn fails<S: AsRef<OsStr>>(dir: &Path, args: &[S], needles: &[&str]) -> String {
    let out = rbms(dir, args);
    assert_error(&join(args), &out, needles)
}

/// The message must not repeat itself, e.g. `a: b: b` (a cause printed
/// both in a `Display` and again as the error's `source`).
#[track_caller]
fn assert_no_repeated_cause(line: &str) {
    let parts: Vec<&str> = line.split(": ").collect();
    for len in 1..=parts.len() / 2 {
        for i in 0..=parts.len() - 2 * len {
            assert!(
                parts[i..i + len] != parts[i + len..i + 2 * len],
                "the message repeats `{}`: {line}",
                parts[i..i + len].join(": ")
            );
        }
    }
}

fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().expect("cannot create a temp dir")
}

fn write(dir: &Path, name: &str, content: &str) {
    std::fs::write(dir.join(name), content).expect("cannot write a test file");
}

fn read(dir: &Path, name: &str) -> Vec<u8> {
    std::fs::read(dir.join(name)).unwrap_or_else(|e| panic!("cannot read {name}: {e}"))
}

/// Names of the entries of `dir`, sorted.
fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn json(stdout: &str) -> Value {
    serde_json::from_str(stdout).unwrap_or_else(|e| panic!("stdout is not JSON ({e}):\n{stdout}"))
}

/// `collect` a small dataset `name` in `dir` (seed 3, 20 episodes).
fn collect_small(dir: &Path, name: &str) {
    ok(
        dir,
        &[
            "collect",
            "--set",
            ROCK,
            "--episodes",
            "20",
            "--seed",
            "3",
            "--out",
            name,
        ],
    );
}

/// `fit --json` from `data` into `model`; returns stdout.
fn fit_json(dir: &Path, data: &str, method: &str, model: &str, env: &[(&str, &str)]) -> String {
    ok_env(
        dir,
        &[
            "fit", "--set", ROCK, "--data", data, "--method", method, "--out", model, "--json",
        ],
        env,
    )
}

fn evaluate_json(dir: &Path, model: &str, env: &[(&str, &str)]) -> String {
    ok_env(
        dir,
        &[
            "evaluate",
            "--set",
            ROCK,
            "--model",
            model,
            "--rollouts",
            "5",
            "--json",
        ],
        env,
    )
}

/// A dataset and an ML model fitted to it, in a fresh dir.
fn dir_with_model() -> tempfile::TempDir {
    let dir = tempdir();
    collect_small(dir.path(), "data.csv");
    fit_json(dir.path(), "data.csv", "ml", "model.json", &[]);
    dir
}

/// A fit detail of a `fit --json` report: at the top level, or (in the
/// newer layout) in the `fit` object.
fn fit_field<'a>(report: &'a Value, name: &str) -> &'a Value {
    match &report[name] {
        Value::Null => &report["fit"][name],
        v => v,
    }
}

fn check_fit_report(stdout: &str, method: &str, model_path: &Path) {
    let report = json(stdout);
    assert_eq!(report["method"], method, "{report}");
    let params = report["parameters"]
        .as_object()
        .unwrap_or_else(|| panic!("no parameters object: {report}"));
    let mut names: Vec<&str> = params.keys().map(String::as_str).collect();
    names.sort_unstable();
    assert_eq!(names, ["theta1", "theta2"], "{report}");
    let t1 = params["theta1"].as_f64().unwrap();
    let t2 = params["theta2"].as_f64().unwrap();
    assert!((-0.03..=0.0).contains(&t1), "theta1 outside its box: {t1}");
    assert!((1.0..=5.0).contains(&t2), "theta2 outside its box: {t2}");
    let mse = fit_field(&report, "mse")
        .as_f64()
        .unwrap_or_else(|| panic!("no mse: {report}"));
    assert!(mse.is_finite() && mse >= 0.0, "mse = {mse}");
    assert!(
        fit_field(&report, "transitions").as_u64().unwrap() > 0,
        "{report}"
    );

    // The model file agrees with the report.
    let model: Value = serde_json::from_slice(&std::fs::read(model_path).unwrap()).unwrap();
    assert_eq!(model["format"], "rbms-model/2");
    assert_eq!(model["domain"], "mountain-car");
    assert_eq!(model["model_class"], "standard-mountain-car");
    assert_eq!(model["method"], method);
    assert_eq!(model["parameters"], report["parameters"]);
    assert_eq!(model["domain_config"]["rock"], 0.005);
}

fn check_evaluate_report(stdout: &str, model: &str) {
    let report = json(stdout);
    assert_eq!(report["model"], model, "{report}");
    assert_eq!(report["rollouts"], 5, "{report}");
    let r = report["mean_return"]
        .as_f64()
        .unwrap_or_else(|| panic!("no mean_return: {report}"));
    assert!(
        (-500.0..=0.0).contains(&r),
        "mean_return {r} not in [-500, 0]"
    );
}

// ---------------------------------------------------------------- 1. happy path

#[test]
fn collect_fit_evaluate_happy_path() {
    let dir = tempdir();
    let d = dir.path();

    let out = ok(
        d,
        &[
            "collect",
            "--set",
            ROCK,
            "--episodes",
            "20",
            "--seed",
            "3",
            "--out",
            "data.csv",
            "--json",
        ],
    );
    let report = json(&out);
    assert_eq!(report["episodes"], 20, "{report}");
    assert_eq!(report["seed"], 3, "{report}");
    let transitions = report["transitions"].as_u64().unwrap();
    let csv = text(&read(d, "data.csv"));
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("# actions = [-0.001, 0.001]"));
    assert_eq!(lines.next(), Some(HEADER));
    assert_eq!(
        lines.count() as u64,
        transitions,
        "rows vs reported transitions"
    );

    let out = fit_json(d, "data.csv", "ml", "model.json", &[]);
    check_fit_report(&out, "ml", &d.join("model.json"));
    assert_eq!(
        fit_field(&json(&out), "transitions").as_u64(),
        Some(transitions)
    );

    let out = fit_json(d, "data.csv", "ml-trimmed", "trimmed.json", &[]);
    check_fit_report(&out, "ml-trimmed", &d.join("trimmed.json"));
    let trimmed = fit_field(&json(&out), "transitions").as_u64().unwrap();
    assert!(
        trimmed > 0 && trimmed <= transitions,
        "trimmed fit used {trimmed} of {transitions} transitions"
    );

    check_evaluate_report(&evaluate_json(d, "model.json", &[]), "model.json");
    check_evaluate_report(&evaluate_json(d, "trimmed.json", &[]), "trimmed.json");
    check_evaluate_report(&evaluate_json(d, "true", &[]), "true");

    // The text (non-JSON) outputs work too.
    let out = ok(
        d,
        &[
            "evaluate",
            "--set",
            ROCK,
            "--model",
            "model.json",
            "--rollouts",
            "2",
        ],
    );
    assert!(out.contains("mean return"), "{out}");
}

/// The README's demo claim, at its settings (`demo --set rock=0.005`, 500
/// episodes): the true-model planner near -104, ML on all data at -500
/// (its policy never reaches the goal), trimmed ML near -103.
#[test]
fn demo_shows_ml_failing_where_trimmed_ml_and_the_true_model_succeed() {
    let dir = tempdir();
    let out = ok(
        dir.path(),
        &["demo", "--set", ROCK, "--rollouts", "20", "--json"],
    );
    let rows = json(&out);
    let ret = |method: &str| {
        rows.as_array()
            .unwrap()
            .iter()
            .find(|r| r["method"] == method)
            .unwrap_or_else(|| panic!("demo lacks {method}: {out}"))["mean_return"]
            .as_f64()
            .unwrap()
    };
    assert!((-110.0..=-98.0).contains(&ret("true-model")), "{out}");
    assert_eq!(
        ret("ml"),
        -500.0,
        "ML's policy never reaches the goal: {out}"
    );
    assert!((-110.0..=-98.0).contains(&ret("ml-trimmed")), "{out}");
}

/// A domain without true-model dynamics (the hydrodynamic cart-pole's
/// fluid state is hidden) demos its fits alone rather than failing.
#[test]
fn demo_of_a_domain_without_a_true_model_shows_its_fits() {
    let dir = tempdir();
    let args = [
        "demo",
        "--domain",
        "hydro-cart-pole",
        "--episodes",
        "10",
        "--rollouts",
        "2",
    ];
    let rows = json(&ok(dir.path(), &[&args[..], &["--json"]].concat()));
    let methods: Vec<&str> = rows
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["method"].as_str().unwrap())
        .collect();
    assert_eq!(methods, ["ml"]);
}

// ---------------------------------------------------------------- 2. determinism

#[test]
fn same_seed_gives_identical_files_and_reports() {
    let dir = tempdir();
    let d = dir.path();
    collect_small(d, "a.csv");
    collect_small(d, "b.csv");
    assert!(
        read(d, "a.csv") == read(d, "b.csv"),
        "collect is not deterministic"
    );

    let first = fit_json(d, "a.csv", "ml", "m.json", &[]);
    let model1 = read(d, "m.json");
    let second = fit_json(d, "a.csv", "ml", "m.json", &[]);
    assert_eq!(first, second, "fit --json is not deterministic");
    assert!(
        model1 == read(d, "m.json"),
        "the model file is not deterministic"
    );

    // A different seed gives different data (the seed is actually used).
    ok(
        d,
        &[
            "collect",
            "--set",
            ROCK,
            "--episodes",
            "20",
            "--seed",
            "4",
            "--out",
            "c.csv",
        ],
    );
    assert!(
        read(d, "a.csv") != read(d, "c.csv"),
        "the seed has no effect"
    );
}

/// Several methods in one `fit` write one model file each into the `--out`
/// directory, byte for byte the files the methods write alone (they share
/// the read and ML's fit, which changes no number), and `--json` lists
/// them. A method given twice, or a file as the directory, is refused.
#[test]
fn fit_of_several_methods_writes_each_methods_own_file() {
    let dir = tempdir();
    let d = dir.path();
    collect_small(d, "data.csv");
    let small = [
        "--set",
        ROCK,
        "--set",
        "grid_x=60",
        "--set",
        "grid_v=30",
        "--budget",
        "6",
        "--restarts",
        "0",
        "--data",
        "data.csv",
        "--json",
    ];
    let fit = |methods: &str, out: &str| {
        let mut args = vec!["fit", "--method", methods, "--out", out];
        args.extend(small);
        json(&ok(d, &args))
    };
    let listed = fit("ml,rbms", "models");
    let listed = listed.as_array().expect("a JSON list for several methods");
    let names: Vec<&str> = listed
        .iter()
        .map(|f| f["method"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["ml", "rbms"]);
    for method in ["ml", "rbms"] {
        let alone = fit(method, &format!("{method}-alone.json"));
        assert_eq!(alone["method"], method, "one method prints one object");
        assert!(
            read(d, &format!("models/{method}.json")) == read(d, &format!("{method}-alone.json")),
            "{method}'s model file differs when fitted beside another method"
        );
    }
    let mut twice = vec!["fit", "--method", "rbms", "--method", "rbms", "--out", "m"];
    twice.extend(small);
    fails(d, &twice, &["--method rbms is given twice"]);
    let mut onto_file = vec!["fit", "--method", "ml,rbms", "--out", "data.csv"];
    onto_file.extend(small);
    fails(d, &onto_file, &["--out data.csv is a file", "2 methods"]);
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let run = |threads: &str| {
        let dir = tempdir();
        let d = dir.path();
        let env = [("RAYON_NUM_THREADS", threads)];
        ok_env(
            d,
            &[
                "collect",
                "--set",
                ROCK,
                "--episodes",
                "20",
                "--seed",
                "3",
                "--out",
                "data.csv",
            ],
            &env,
        );
        let fit = fit_json(d, "data.csv", "ml", "model.json", &env);
        let eval = evaluate_json(d, "model.json", &env);
        (read(d, "data.csv"), fit, read(d, "model.json"), eval)
    };
    let one = run("1");
    let two = run("2");
    assert!(one.0 == two.0, "collect output depends on the thread count");
    assert_eq!(one.1, two.1, "fit --json depends on the thread count");
    assert!(one.2 == two.2, "the model file depends on the thread count");
    assert_eq!(one.3, two.3, "evaluate --json depends on the thread count");
}

// ---------------------------------------------------------------- 3. bad datasets

/// Write `content` to `name` and run `fit` on it; the error must name the
/// file and contain every needle, and no model file may appear.
#[track_caller]
fn fit_fails(dir: &Path, name: &str, content: &str, needles: &[&str]) -> String {
    write(dir, name, content);
    let before = entries(dir);
    let mut all = vec![name];
    all.extend_from_slice(needles);
    let line = fails(dir, &["fit", "--data", name, "--out", "model.json"], &all);
    assert_eq!(entries(dir), before, "fit on {name} left files behind");
    line
}

#[test]
fn fit_rejects_bad_datasets_with_file_line_and_column() {
    let dir = tempdir();
    let d = dir.path();

    fit_fails(d, "empty.csv", "", &["empty"]);
    fit_fails(
        d,
        "header-only.csv",
        &format!("{HEADER}\n"),
        &["no transitions"],
    );
    fit_fails(
        d,
        "truncated.csv",
        &format!("{HEADER}\n{ROW}\n{ROW1}\n0,2,-0.5,0.01,1,-1,-0.49"),
        &["line 4", "expected 10 columns, found 7"],
    );
    fit_fails(
        d,
        "non-numeric.csv",
        &format!("{HEADER}\n{ROW}\n0,1,-0.5,fast,1,-1,-0.49,0.011,0,0\n"),
        &["line 3", "`v`", "`fast`", "not a number"],
    );
    fit_fails(
        d,
        "nan.csv",
        &format!("{HEADER}\n{ROW}\n{ROW1}\n0,2,NaN,0.01,1,-1,-0.49,0.011,0,0\n"),
        &["line 4", "`x`", "not finite"],
    );
    fit_fails(
        d,
        "inf.csv",
        &format!("{HEADER}\n{ROW}\n0,1,-0.5,0.01,1,-1,inf,0.011,0,0\n"),
        &["line 3", "`next_x`", "not finite"],
    );
    fit_fails(
        d,
        "neg-inf-reward.csv",
        &format!("{HEADER}\n0,0,-0.5,0.01,1,-inf,-0.49,0.011,0,0\n"),
        &["line 2", "`reward`", "not finite"],
    );
    fit_fails(
        d,
        "action2.csv",
        &format!("{HEADER}\n{ROW}\n0,1,-0.5,0.01,2,-1,-0.49,0.011,0,0\n"),
        &["line 3", "`action`", "out of range", "2 actions"],
    );
    fit_fails(
        d,
        "negative-action.csv",
        &format!("{HEADER}\n{ROW}\n{ROW1}\n{ROW2}\n0,3,-0.5,0.01,-1,-1,-0.49,0.011,0,0\n"),
        &["line 5", "`action`", "`-1`"],
    );
    // A line given twice (a copy-paste, two logs merged) would be two
    // transitions; a step out of order is refused the same way.
    fit_fails(
        d,
        "twice.csv",
        &format!("{HEADER}\n{ROW}\n{ROW1}\n{ROW1}\n"),
        &[
            "line 4",
            "`step`",
            "step 1 comes after its step 1",
            "given twice",
        ],
    );
    fit_fails(
        d,
        "backwards.csv",
        &format!("{HEADER}\n{ROW}\n{ROW2}\n1,0,-0.5,0.01,1,-1,-0.49,0.011,0,0\n{ROW1}\n"),
        &[
            "line 5",
            "`step`",
            "episode 0's step 1 comes after its step 2",
        ],
    );
    fit_fails(
        d,
        "bad-flag.csv",
        &format!("{HEADER}\n0,0,-0.5,0.01,1,-1,-0.49,0.011,0,yes\n"),
        &["line 2", "`truncated`", "`yes`"],
    );
    fit_fails(
        d,
        "extra-state.csv",
        "episode,step,x,v,w,action,reward,next_x,next_v,next_w,terminated,truncated\n\
         0,0,-0.5,0.01,0,1,-1,-0.49,0.011,0,0,0\n",
        &["line 1", "header", HEADER, "next_w"],
    );
    // Numbers beyond f64 overflow to infinity: refused, not clamped.
    fit_fails(
        d,
        "overflow.csv",
        &format!("{HEADER}\n{ROW}\n0,1,1e400,0.01,1,-1,-0.49,0.011,0,0\n"),
        &["line 3", "`x`"],
    );
    fit_fails(
        d,
        "negative-episode.csv",
        &format!("{HEADER}\n-1,0,-0.5,0.01,1,-1,-0.49,0.011,0,0\n"),
        &["line 2", "`episode`", "`-1`"],
    );
    fit_fails(
        d,
        "huge-episode.csv",
        &format!("{HEADER}\n4294967296,0,-0.5,0.01,1,-1,-0.49,0.011,0,0\n"),
        &["line 2", "`episode`", "4294967296 is too large"],
    );
    fit_fails(
        d,
        "fractional-step.csv",
        &format!("{HEADER}\n0,0.5,-0.5,0.01,1,-1,-0.49,0.011,0,0\n"),
        &["line 2", "`step`", "`0.5`"],
    );
    fit_fails(
        d,
        "empty-field.csv",
        &format!("{HEADER}\n0,0,,0.01,1,-1,-0.49,0.011,0,0\n"),
        &["line 2", "`x`"],
    );
    fit_fails(
        d,
        "trailing-comma.csv",
        &format!("{HEADER}\n0,0,-0.5,0.01,1,-1,-0.49,0.011,0,0,\n"),
        &["line 2", "expected 10 columns, found 11"],
    );
    write(d, "binary.csv", "");
    std::fs::write(
        d.join("binary.csv"),
        [
            HEADER.as_bytes(),
            b"\n0,0,\xff\xfe,0.01,1,-1,-0.49,0.011,0,0\n",
        ]
        .concat(),
    )
    .unwrap();
    fails(
        d,
        &["fit", "--data", "binary.csv", "--out", "model.json"],
        &["binary.csv", "line 2"],
    );
    fit_fails(
        d,
        "bad-actions-declaration.csv",
        &format!("# actions = [1, oops]\n{HEADER}\n{ROW}\n"),
        &["line 1", "actions"],
    );
    // CRLF files are read (the line number is checked in
    // `fit_line_numbers_count_blank_lines_and_crlf`).
    fit_fails(
        d,
        "crlf.csv",
        &format!("{HEADER}\r\n{ROW}\r\n0,1,-0.5,abc,1,-1,-0.49,0.011,0,0\r\n"),
        &["line ", "`v`", "`abc`"],
    );
}

#[test]
fn fit_on_a_missing_file_names_it() {
    let dir = tempdir();
    let line = fails(
        dir.path(),
        &["fit", "--data", "does-not-exist.csv", "--out", "model.json"],
        &["does-not-exist.csv", "No such file"],
    );
    assert!(!dir.path().join("model.json").exists(), "{line}");
}

/// `csv` reports the line of the first record after a blank line as the
/// blank line's (BurntSushi/rust-csv#208), and with CRLF line ends every
/// record's line as one less than it is; `dataset_file::parse` passes those
/// numbers on, so the message points at the wrong line.
#[test]
fn fit_line_numbers_count_blank_lines_and_crlf() {
    let dir = tempdir();
    let d = dir.path();
    let bad = "0,1,-0.5,abc,1,-1,-0.49,0.011,0,0";
    // Today: "line 3".
    fit_fails(
        d,
        "blank.csv",
        &format!("{HEADER}\n{ROW}\n\n\n\n{bad}\n"),
        &["line 6", "`v`"],
    );
    // Today: "line 1" (the header's line).
    fit_fails(
        d,
        "crlf2.csv",
        &format!("{HEADER}\r\n{bad}\r\n"),
        &["line 2", "`v`"],
    );
    // Today: "line 4".
    fit_fails(
        d,
        "crlf5.csv",
        &format!("{HEADER}\r\n{ROW}\r\n{ROW1}\r\n{ROW2}\r\n{bad}\r\n"),
        &["line 5", "`v`"],
    );
}

/// The `{path}: {source}` messages are printed and then the same `source`
/// again by anyhow's `{:#}` (the field named `source` is also the error's
/// `source()`), giving e.g. `x.csv: No such file ... (os error 2): No such
/// file ... (os error 2)`.
#[test]

fn error_causes_are_not_repeated() {
    let dir = dir_with_model();
    let d = dir.path();
    let line = fails(
        d,
        &["fit", "--data", "nope.csv", "--out", "m.json"],
        &["nope.csv"],
    );
    assert_no_repeated_cause(&line);
    let line = fails(d, &["evaluate", "--model", "nope.json"], &["nope.json"]);
    assert_no_repeated_cause(&line);
    write(d, "not-json.json", "this is not json\n");
    let line = fails(
        d,
        &["evaluate", "--model", "not-json.json"],
        &["not-json.json"],
    );
    assert_no_repeated_cause(&line);
    edit_model(d, "oob.json", |m| m["parameters"]["theta1"] = 0.5.into());
    let line = fails(d, &["evaluate", "--model", "oob.json"], &["oob.json"]);
    assert_no_repeated_cause(&line);
    let line = fails(
        d,
        &[
            "collect",
            "--set",
            "rock=-1",
            "--episodes",
            "1",
            "--out",
            "x.csv",
        ],
        &["rock", ">= 0"],
    );
    assert_no_repeated_cause(&line);
    std::fs::write(d.join("bad-utf8.csv"), b"\xff\xfe,x\n").unwrap();
    let line = fails(
        d,
        &["fit", "--data", "bad-utf8.csv", "--out", "m.json"],
        &["bad-utf8.csv"],
    );
    assert_no_repeated_cause(&line);
}

// ---------------------------------------------------------------- 4. bad models

/// Copy `model.json` to `name` with `f` applied to its JSON.
fn edit_model(dir: &Path, name: &str, f: impl FnOnce(&mut Value)) {
    let mut model: Value = serde_json::from_slice(&read(dir, "model.json")).unwrap();
    f(&mut model);
    write(dir, name, &serde_json::to_string_pretty(&model).unwrap());
}

#[track_caller]
fn evaluate_fails(dir: &Path, name: &str, needles: &[&str]) -> String {
    let mut all = vec![name];
    all.extend_from_slice(needles);
    fails(
        dir,
        &[
            "evaluate",
            "--set",
            ROCK,
            "--model",
            name,
            "--rollouts",
            "2",
        ],
        &all,
    )
}

#[test]
fn evaluate_rejects_bad_model_files() {
    let dir = dir_with_model();
    let d = dir.path();
    // The unedited model is fine (so each failure below is the edit's doing).
    check_evaluate_report(&evaluate_json(d, "model.json", &[]), "model.json");

    write(d, "not-json.json", "theta1 = -0.0025\n");
    evaluate_fails(d, "not-json.json", &["not a valid model file"]);

    edit_model(d, "cart-pole.json", |m| m["domain"] = "cart-pole".into());
    evaluate_fails(d, "cart-pole.json", &["`cart-pole`", "`mountain-car`"]);

    edit_model(d, "missing.json", |m| {
        m["parameters"].as_object_mut().unwrap().remove("theta2");
    });
    evaluate_fails(d, "missing.json", &["`theta2`", "missing"]);

    edit_model(d, "extra.json", |m| m["parameters"]["theta3"] = 1.0.into());
    evaluate_fails(d, "extra.json", &["`theta3`", "unknown parameter"]);

    edit_model(d, "outside.json", |m| {
        m["parameters"]["theta1"] = 0.5.into()
    });
    evaluate_fails(d, "outside.json", &["`theta1`", "0.5", "[-0.03, 0]"]);

    // Two values for one parameter (serde_json alone would keep the last).
    let text = String::from_utf8(read(d, "model.json")).unwrap();
    let twice = text.replacen(
        "\"parameters\": {",
        "\"parameters\": {\n    \"theta1\": -0.001,",
        1,
    );
    assert_ne!(twice, text, "the edit applies");
    write(d, "twice.json", &twice);
    evaluate_fails(d, "twice.json", &["duplicate key `theta1`", "line"]);

    edit_model(d, "class.json", |m| m["model_class"] = "linear".into());
    evaluate_fails(d, "class.json", &["`linear`", "`standard-mountain-car`"]);

    edit_model(d, "format.json", |m| m["format"] = "rbms-model/9".into());
    evaluate_fails(
        d,
        "format.json",
        &["`rbms-model/9`", "schema version 9", "newer rbms", "1 to 2"],
    );

    // A version-1 file (non-finite numbers as `null`) still reads.
    edit_model(d, "version1.json", |m| m["format"] = "rbms-model/1".into());
    let args = [
        "evaluate",
        "--set",
        ROCK,
        "--model",
        "version1.json",
        "--rollouts",
        "2",
    ];
    let out = rbms(d, &args);
    assert!(out.status.success(), "{}", describe(&args.join(" "), &out));

    edit_model(d, "string-param.json", |m| {
        m["parameters"]["theta1"] = "small".into()
    });
    evaluate_fails(d, "string-param.json", &["not a valid model file"]);

    evaluate_fails(d, "no-such-model.json", &["No such file"]);
}

/// Policy search writes a policy file (`rbms-policy/2`) that `evaluate`
/// and `mfmc` read like a model file, and that is checked the same way.
#[test]
fn policy_files_are_written_read_and_checked() {
    let dir = dir_with_model();
    let d = dir.path();
    let out = ok(
        d,
        &[
            "fit",
            "--set",
            ROCK,
            "--data",
            "data.csv",
            "--method",
            "rbms-ps",
            "--accept",
            "always",
            "--budget",
            "12",
            "--restarts",
            "1",
            "--out",
            "policy.json",
            "--json",
        ],
    );
    let report = json(&out);
    let policy: Value = serde_json::from_slice(&read(d, "policy.json")).unwrap();
    assert_eq!(policy["format"], "rbms-policy/2", "{policy}");
    assert_eq!(policy["model_class"], "switching-line");
    assert_eq!(policy["method"], "rbms-ps");
    assert_eq!(policy["parameters"], report["parameters"]);
    check_evaluate_report(&evaluate_json(d, "policy.json", &[]), "policy.json");
    let estimate = ok(
        d,
        &[
            "mfmc",
            "--set",
            ROCK,
            "--data",
            "data.csv",
            "--model",
            "policy.json",
            "--against",
            "model.json",
            "--episodes-p",
            "2",
            "--json",
        ],
    );
    assert!(
        json(&estimate)["against"]["difference"].is_f64(),
        "{estimate}"
    );
    // Twenty episodes hold fewer than the p T = 15,000 transitions of each
    // action that 30 full-horizon episodes can need: alpha_pT and its bound
    // are infinite, written as model files write them, not as `null`
    // (which reads as "not computed").
    let sparse = json(&ok(
        d,
        &[
            "mfmc",
            "--set",
            ROCK,
            "--data",
            "data.csv",
            "--model",
            "true",
            "--episodes-p",
            "30",
            "--on-exhausted",
            "pessimistic",
            "--lipschitz",
            "1",
            "--json",
        ],
    ));
    assert_eq!(sparse["sparsity_alpha_pT"], "Infinity", "{sparse}");
    assert_eq!(sparse["bias_bound"], "Infinity", "{sparse}");

    let edit = |name: &str, f: &dyn Fn(&mut Value)| {
        let mut p = policy.clone();
        f(&mut p);
        write(d, name, &serde_json::to_string_pretty(&p).unwrap());
    };
    edit("outside.json", &|p| p["parameters"]["slope"] = 9.0.into());
    evaluate_fails(d, "outside.json", &["`slope`", "9", "outside its box"]);
    edit("class.json", &|p| {
        p["model_class"] = "standard-mountain-car".into()
    });
    evaluate_fails(
        d,
        "class.json",
        &["`standard-mountain-car`", "`switching-line`"],
    );
    edit("extra.json", &|p| p["parameters"]["gain"] = 1.0.into());
    evaluate_fails(
        d,
        "extra.json",
        &["`gain`", "unknown parameter", "`switching-line`"],
    );
    edit("missing.json", &|p| {
        p["parameters"].as_object_mut().unwrap().remove("offset");
    });
    evaluate_fails(d, "missing.json", &["`offset`", "missing"]);
    edit("method.json", &|p| p["method"] = "ml".into());
    evaluate_fails(d, "method.json", &["policy file", "rbms-ps", "`ml`"]);
    edit("format.json", &|p| p["format"] = "rbms-policy/9".into());
    evaluate_fails(
        d,
        "format.json",
        &[
            "`rbms-policy/9`",
            "schema version 9",
            "newer rbms",
            "1 to 2",
        ],
    );
    edit("kind.json", &|p| p["format"] = "rbms-dataset/1".into());
    evaluate_fails(d, "kind.json", &["unsupported format `rbms-dataset/1`"]);
}

/// `rbms ... | head` closes the pipe before the output is written: the
/// process ends (by SIGPIPE, as any Unix tool) without a panic.
#[test]
fn a_closed_stdout_pipe_is_not_a_panic() {
    let dir = tempdir();
    let mut child = Command::new(BIN)
        .args(["evaluate", "--model", "true", "--rollouts", "20", "--json"])
        .current_dir(dir.path())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("failed to spawn the rbms binary");
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    assert_no_panic("evaluate into a closed pipe", &text(&out.stderr));
}

// ---------------------------------------------------------------- 5. --set

#[test]
fn set_errors_name_the_key() {
    let dir = tempdir();
    let d = dir.path();
    let collect = |set: &str| -> Output {
        rbms(
            d,
            &["collect", "--episodes", "1", "--out", "x.csv", "--set", set],
        )
    };
    // These print more than one line today (see `set_errors_are_one_line`),
    // so check everything else here.
    for (set, needle) in [("rok=1", "`rok`"), ("rock=abc", "rock")] {
        let out = collect(set);
        let stderr = text(&out.stderr);
        let what = describe(&format!("collect --set {set}"), &out);
        assert_no_panic(&what, &stderr);
        assert!(
            !out.status.success() && out.status.code().is_some(),
            "{what}"
        );
        assert!(
            stderr.starts_with("error: ") && stderr.contains(needle),
            "{what}"
        );
    }
    let args = |set: &'static str| -> [&'static str; 7] {
        ["collect", "--episodes", "1", "--out", "x.csv", "--set", set]
    };
    fails(d, &args("rock=-1"), &["`rock`", ">= 0"]);
    fails(d, &args("rock"), &["`rock`", "key=value"]);
    fails(d, &args("=1"), &["key is empty"]);
    fails(d, &args("horizon=0"), &["`horizon`"]);
    fails(
        d,
        &[
            "collect", "--out", "x.csv", "--set", "rock=1", "--set", "rock=2",
        ],
        &["`rock`", "twice"],
    );
    fails(
        d,
        &["collect", "--out", "x.csv", "--domain", "pendulum"],
        &["`pendulum`", "mountain-car", "cart-pole"],
    );
    // The same checks apply to every command.
    fails(
        d,
        &["evaluate", "--model", "true", "--set", "rock=-1"],
        &["`rock`"],
    );
    fails(
        d,
        &[
            "fit", "--data", "x.csv", "--out", "m.json", "--set", "rock=-1",
        ],
        &["`rock`"],
    );
    fails(d, &["demo", "--domain", "pendulum"], &["`pendulum`"]);
    assert_eq!(entries(d), Vec::<String>::new(), "failed runs left files");
}

/// toml's deserialisation errors end in "\nin `key`\n", so the message is
/// several lines (the `rok` one ends in a blank line).
#[test]

fn set_errors_are_one_line() {
    let dir = tempdir();
    for (set, needle) in [
        ("rok=1", "`rok`"),
        ("rock=abc", "rock"),
        ("horizon=1.5", "horizon"),
    ] {
        fails(
            dir.path(),
            &["collect", "--episodes", "1", "--out", "x.csv", "--set", set],
            &[needle],
        );
    }
}

// ---------------------------------------------------------------- 6. outputs

#[test]
fn unwritable_output_fails_cleanly_and_leaves_no_file() {
    let dir = tempdir();
    let d = dir.path();
    let target = "/nonexistent-dir/x.csv";
    fails(
        d,
        &["collect", "--episodes", "1", "--out", target],
        &[target],
    );
    assert!(!Path::new(target).exists());
    assert!(!Path::new("/nonexistent-dir").exists());

    // The output path is a directory: the rename fails, and the temporary
    // file beside it is cleaned up.
    std::fs::create_dir(d.join("out")).unwrap();
    fails(d, &["collect", "--episodes", "1", "--out", "out"], &["out"]);
    assert_eq!(entries(d), ["out"], "a temporary file was left behind");
    assert!(entries(&d.join("out")).is_empty());
}

#[test]
fn failed_commands_do_not_create_or_clobber_outputs() {
    let dir = tempdir();
    let d = dir.path();
    write(
        d,
        "bad.csv",
        &format!("{HEADER}\n{ROW}\n0,1,-0.5,abc,1,-1,-0.49,0.011,0,0\n"),
    );
    fails(
        d,
        &["fit", "--data", "bad.csv", "--out", "model.json"],
        &["bad.csv", "line 3"],
    );
    assert!(!d.join("model.json").exists(), "fit created its output");
    assert_eq!(entries(d), ["bad.csv"]);

    // An existing output is kept as it was.
    write(d, "model.json", "old model\n");
    write(d, "data.csv", "old data\n");
    fails(
        d,
        &["fit", "--data", "bad.csv", "--out", "model.json"],
        &["bad.csv"],
    );
    fails(
        d,
        &["collect", "--out", "data.csv", "--set", "rock=-1"],
        &["`rock`"],
    );
    fails(
        d,
        &["collect", "--out", "data.csv", "--episodes", "0"],
        &["--episodes"],
    );
    assert_eq!(read(d, "model.json"), b"old model\n");
    assert_eq!(read(d, "data.csv"), b"old data\n");
    assert_eq!(entries(d), ["bad.csv", "data.csv", "model.json"]);
}

// ---------------------------------------------------------------- 7. help

#[test]
fn help_works_for_every_subcommand() {
    let dir = tempdir();
    let d = dir.path();
    let top = ok(d, &["--help"]);
    // Every subcommand the help lists (so new ones are covered too).
    let listed: Vec<String> = top
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .filter(|c| c != "help")
        .collect();
    for sub in ["collect", "fit", "evaluate", "mfmc", "sensitivity", "demo"] {
        assert!(
            listed.iter().any(|c| c == sub),
            "top-level help lacks {sub}:\n{top}"
        );
    }
    for sub in &listed {
        let sub = sub.as_str();
        let out = ok(d, &[sub, "--help"]);
        assert!(out.contains("Usage"), "{sub} --help:\n{out}");
        // Domain commands take the domain options; `experiment` has its own
        // subcommands, each with help.
        if sub == "experiment" {
            for inner in ["run", "report", "merge", "list", "show"] {
                let out = ok(d, &[sub, inner, "--help"]);
                assert!(out.contains("Usage"), "{sub} {inner} --help:\n{out}");
            }
        } else {
            assert!(out.contains("--domain") && out.contains("--set"), "{out}");
        }
        let out = ok(d, &["help", sub]);
        assert!(out.contains("Usage"), "help {sub}:\n{out}");
    }
    assert!(ok(d, &["--version"]).contains("rbms"));
}

/// Settings flags reach the core by name: a bad value is an error naming
/// the flag or the setting, never a silent default (a NaN or an infinity
/// would otherwise read as "not given").
#[test]
fn bad_settings_flags_name_what_is_wrong() {
    let dir = tempdir();
    let d = dir.path();
    ok(d, &["collect", "--episodes", "3", "--out", "data.csv"]);
    let fit = |extra: &[&str]| {
        let mut args = vec![
            "fit", "--data", "data.csv", "--method", "rbms", "--out", "m.json",
        ];
        args.extend_from_slice(extra);
        args.iter().map(|s| s.to_string()).collect::<Vec<_>>()
    };
    // Refused by the argument parser (clap's own error format).
    for (flag, value) in [("--confidence", "nan"), ("--lipschitz", "inf")] {
        let out = rbms(d, &fit(&[flag, value]));
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(
            err.contains(flag) && err.contains("must be a finite number"),
            "{err}"
        );
    }
    fails(d, &fit(&["--confidence", "1.5"]), &["confidence", "(0, 1)"]);
    fails(d, &fit(&["--budget", "0"]), &["budget", ">= 1"]);
    fails(d, &fit(&["--accept", "margin"]), &["lipschitz", "margin"]);
    assert!(!d.join("m.json").exists());
}

/// The defaults the help shows are the core's (written once, in its
/// settings' `Default`), per command: a changed default cannot leave a
/// stale help text behind, and `fit` and `mfmc` show their own.
#[test]
fn help_shows_the_cores_defaults() {
    use rbms_core::method::{MethodSettings, MfmcSettings};
    let dir = tempdir();
    let d = dir.path();
    // Each flag's help paragraph, on one line.
    let paragraph = |help: &str, flag: &str| -> String {
        let start = help
            .find(&format!("--{flag} <"))
            .unwrap_or_else(|| panic!("no --{flag}:\n{help}"));
        let rest = &help[start..];
        let end = rest[1..].find("\n      --").map_or(rest.len(), |e| e + 1);
        rest[..end].split_whitespace().collect::<Vec<_>>().join(" ")
    };
    let fit = ok(d, &["fit", "--help"]);
    let m = MethodSettings::default();
    for (flag, value) in [
        ("starts", m.ml.starts.to_string()),
        ("restarts", m.rbms.restarts.to_string()),
        ("budget", m.rbms.budget.to_string()),
        ("episodes-p", m.rbms.episodes_p.to_string()),
        ("on-exhausted", m.rbms.on_exhausted.name().to_string()),
        ("accept", m.rbms.accept.name().to_string()),
        ("bootstrap", m.rbms.bootstrap.to_string()),
        ("confidence", m.rbms.confidence.to_string()),
        (
            "finalist-replicates",
            m.rbms.finalist_replicates.to_string(),
        ),
        ("coarsen", m.rbms.coarsen.to_string()),
        ("refine-budget", m.rbms.refine_budget.to_string()),
    ] {
        let p = paragraph(&fit, flag);
        assert!(
            p.contains(&format!("[default: {value}]")),
            "fit --{flag}: {p}"
        );
        assert_eq!(p.matches("[default:").count(), 1, "fit --{flag}: {p}");
    }
    let mfmc = ok(d, &["mfmc", "--help"]);
    let s = MfmcSettings::default();
    for (flag, value) in [
        ("on-exhausted", s.on_exhausted.name().to_string()),
        ("bootstrap", s.bootstrap.to_string()),
        ("episodes-p", s.episodes_p.to_string()),
    ] {
        let p = paragraph(&mfmc, flag);
        assert!(
            p.contains(&format!("[default: {value}]")),
            "mfmc --{flag}: {p}"
        );
    }
    // A default that depends on the method says so instead.
    assert!(paragraph(&fit, "finalists").contains("10 for rbms-ps"));
}

/// A coarse grid and short horizon keep RBMS runs in tests to a second.
const SMALL: [&str; 6] = [
    "--set",
    "grid_x=60",
    "--set",
    "grid_v=30",
    "--set",
    "horizon=200",
];

fn small_args(mut args: Vec<&str>) -> Vec<&str> {
    args.extend_from_slice(&SMALL);
    args
}

#[test]
fn rbms_fit_reports_its_search_and_is_deterministic() {
    let dir = tempdir();
    let d = dir.path();
    ok(
        d,
        &small_args(vec![
            "collect",
            "--episodes",
            "40",
            "--seed",
            "2",
            "--out",
            "data.csv",
        ]),
    );
    let fit = |threads: &str| {
        ok_env(
            d,
            &small_args(vec![
                "fit",
                "--data",
                "data.csv",
                "--method",
                "rbms",
                "--budget",
                "12",
                "--restarts",
                "1",
                "--out",
                "rbms.json",
                "--json",
            ]),
            &[("RAYON_NUM_THREADS", threads)],
        )
    };
    let one = fit("1");
    assert_eq!(one, fit("2"), "RBMS output depends on the thread count");
    let report = json(&one);
    let f = &report["fit"];
    assert_eq!(report["method"], "rbms");
    let evals = f["evaluations"].as_u64().unwrap();
    assert!((1..=12).contains(&evals), "{evals}");
    let trace = f["trace"].as_array().unwrap();
    assert!(!trace.is_empty());
    // The default rule is `guarded`: the answer is the trace's best point
    // if the class misses structure in the data, the bootstrap bound
    // accepted it and model-corrected MFMC confirmed it, else ML's fit;
    // never below ML's J.
    let selection = &f["selection"];
    assert_eq!(selection["rule"], "guarded");
    let best = f["J"].as_f64().unwrap();
    let max = trace
        .iter()
        .filter_map(|t| t["J"].as_f64())
        .fold(f64::NEG_INFINITY, f64::max);
    let accepted = selection["accepted"].as_bool().unwrap();
    let is_ml = selection["reason"] == "the search's best point is ML's fit";
    let lower = selection["improvement_lower_bound"].as_f64();
    let corrected = selection["corrected_improvement_lower_bound"].as_f64();
    let full_horizon =
        selection["smallest_pool"].as_u64() >= selection["full_horizon_need"].as_u64();
    let misspecified = f["lack_of_fit"]["verdict"] == "misspecified";
    assert_eq!(
        accepted,
        is_ml
            || (misspecified
                && lower.is_some_and(|l| l > 0.0)
                && full_horizon
                && corrected.is_some_and(|c| c > 0.0)),
        "{selection}"
    );
    assert!(f["J_ml_corrected"].as_f64().is_some(), "{f}");
    if accepted {
        assert_eq!(best, max);
    } else {
        assert_eq!(best, f["J_ml"].as_f64().unwrap());
        assert_eq!(report["parameters"], f["ml_parameters"]);
    }
    assert!(best >= f["J_ml"].as_f64().unwrap());
    // The model file evaluates, and mfmc reports diagnostics for it.
    let e = json(&ok(
        d,
        &small_args(vec![
            "evaluate",
            "--model",
            "rbms.json",
            "--rollouts",
            "3",
            "--json",
        ]),
    ));
    assert!(e["mean_return"].as_f64().unwrap() <= 0.0);
    let m = json(&ok(
        d,
        &small_args(vec![
            "mfmc",
            "--data",
            "data.csv",
            "--model",
            "rbms.json",
            "--on-exhausted",
            "pessimistic",
            "--json",
        ]),
    ));
    assert!(m["transitions_used"].as_u64().unwrap() > 0);
    assert!(
        m["max_match_distance"].as_f64().unwrap() >= m["mean_match_distance"].as_f64().unwrap()
    );
    // p T with p = 10 and the horizon of 200; mountain car matches its two
    // actions exactly, so the smallest pool is at most half of the data.
    assert_eq!(m["full_horizon_need"], 2000);
    let pool = m["smallest_pool"].as_u64().unwrap();
    let total = m["dataset_transitions"].as_u64().unwrap();
    assert!(pool > 0 && 2 * pool <= total, "{pool} of {total}");
}

#[test]
fn mfmc_out_of_data_is_a_clear_error() {
    let dir = tempdir();
    let d = dir.path();
    ok(
        d,
        &small_args(vec![
            "collect",
            "--episodes",
            "2",
            "--seed",
            "2",
            "--out",
            "data.csv",
        ]),
    );
    fails(
        d,
        &small_args(vec!["mfmc", "--data", "data.csv", "--model", "true"]),
        &["ran out of data", "pessimistic"],
    );
    // With the pessimistic fill it estimates, and warns that two episodes
    // cannot hold p = 10 episodes of the whole horizon.
    let args = small_args(vec![
        "mfmc",
        "--data",
        "data.csv",
        "--model",
        "true",
        "--on-exhausted",
        "pessimistic",
    ]);
    let out = rbms(d, &args);
    assert!(out.status.success(), "{}", describe(&join(&args), &out));
    let stderr = text(&out.stderr);
    assert!(
        stderr.starts_with("warning: some action can be matched to only")
            && stderr.contains("p T = 2000"),
        "{stderr}"
    );
}

#[test]
fn tabular_models_fit_evaluate_and_detect_changed_data() {
    let dir = tempdir();
    let d = dir.path();
    ok(
        d,
        &small_args(vec![
            "collect",
            "--episodes",
            "30",
            "--seed",
            "4",
            "--out",
            "data.csv",
        ]),
    );
    let fit = json(&ok(
        d,
        &small_args(vec![
            "fit", "--data", "data.csv", "--method", "tabular", "--out", "tab.json", "--json",
        ]),
    ));
    // `tabular` is an alias: the canonical name is written.
    assert_eq!(fit["method"], "ml-tabular");
    assert_eq!(fit["fit"]["unvisited"], "pessimistic");
    assert!(fit["fit"]["visited_pairs"].as_u64().unwrap() > 0);
    let e = json(&ok(
        d,
        &small_args(vec![
            "evaluate",
            "--model",
            "tab.json",
            "--rollouts",
            "3",
            "--json",
        ]),
    ));
    assert!(e["mean_return"].as_f64().unwrap() >= -200.0);
    // A model in a folder of its own finds its data from any working
    // directory: the data path is recorded relative to the model's folder.
    std::fs::create_dir(d.join("models")).unwrap();
    ok(
        d,
        &small_args(vec![
            "fit",
            "--data",
            "data.csv",
            "--method",
            "tabular",
            "--out",
            "models/tab.json",
        ]),
    );
    let recorded: Value = serde_json::from_slice(&read(d, "models/tab.json")).unwrap();
    assert_eq!(
        recorded["data"]["path"],
        d.canonicalize().unwrap().join("data.csv").to_str().unwrap()
    );
    let elsewhere = tempdir();
    let model = d.join("models/tab.json");
    let moved = json(&ok(
        elsewhere.path(),
        &small_args(vec![
            "evaluate",
            "--model",
            model.to_str().unwrap(),
            "--rollouts",
            "3",
            "--json",
        ]),
    ));
    assert_eq!(moved["mean_return"], e["mean_return"]);
    // Data under the model's folder are recorded relative to it.
    std::fs::copy(d.join("data.csv"), d.join("models/data.csv")).unwrap();
    ok(
        d,
        &small_args(vec![
            "fit",
            "--data",
            "models/data.csv",
            "--method",
            "tabular",
            "--out",
            "models/t.json",
        ]),
    );
    let recorded: Value = serde_json::from_slice(&read(d, "models/t.json")).unwrap();
    assert_eq!(recorded["data"]["path"], "data.csv");
    let model = d.join("models/t.json");
    let args = [
        "evaluate",
        "--model",
        model.to_str().unwrap(),
        "--rollouts",
        "3",
        "--json",
    ];
    assert_eq!(
        json(&ok(elsewhere.path(), &small_args(args.to_vec())))["mean_return"],
        e["mean_return"]
    );
    // Changing the dataset invalidates the model, loudly.
    ok(
        d,
        &small_args(vec![
            "collect",
            "--episodes",
            "30",
            "--seed",
            "5",
            "--out",
            "data.csv",
        ]),
    );
    fails(
        d,
        &small_args(vec!["evaluate", "--model", "tab.json", "--rollouts", "3"]),
        &["tab.json", "has changed"],
    );
    fails(
        d,
        &small_args(vec![
            "fit",
            "--data",
            "data.csv",
            "--method",
            "tabular",
            "--set",
            "unvisited=optimistic",
            "--out",
            "t2.json",
        ]),
        &["unvisited", "optimistic"],
    );
}

// ------------------------------------------------- rig data with its own actions

/// A rig's logs with a 5-command set: the file's `# actions` line
/// configures the hydrodynamic domain for `fit` and `mfmc` without any
/// `--set`; a model fitted that way refuses a domain with another set, and
/// a file whose declared set disagrees with the domain is an error.
#[test]
fn rig_data_declares_its_own_action_set() {
    let dir = tempdir();
    let d = dir.path();
    let set = "actions=[-1, -0.5, 0, 0.5, 1]";
    ok(
        d,
        &[
            "collect",
            "--domain",
            "hydro-cart-pole",
            "--set",
            set,
            "--episodes",
            "15",
            "--seed",
            "4",
            "--out",
            "rig.csv",
        ],
    );
    let file = text(&read(d, "rig.csv"));
    let mut lines = file.lines();
    assert_eq!(
        lines.next(),
        Some("# actions = [-1.0, -0.5, 0.0, 0.5, 1.0]")
    );
    // Columns: episode, step, x, psi, xdot, psidot, action, ...
    let used: std::collections::BTreeSet<u32> = lines
        .skip(1)
        .map(|l| l.split(',').nth(6).unwrap().parse().unwrap())
        .collect();
    assert_eq!(used.into_iter().collect::<Vec<_>>(), [0, 1, 2, 3, 4]);

    ok(
        d,
        &[
            "fit",
            "--domain",
            "hydro-cart-pole",
            "--data",
            "rig.csv",
            "--method",
            "ml",
            "--out",
            "ml.json",
            "--json",
        ],
    );
    let model: Value = serde_json::from_slice(&read(d, "ml.json")).unwrap();
    assert_eq!(
        model["domain_config"]["actions"],
        serde_json::json!([-1.0, -0.5, 0.0, 0.5, 1.0])
    );
    let report = json(&ok(
        d,
        &[
            "mfmc",
            "--domain",
            "hydro-cart-pole",
            "--data",
            "rig.csv",
            "--model",
            "ml.json",
            "--json",
        ],
    ));
    assert!(
        report["mean_return"].as_f64().unwrap().is_finite(),
        "{report}"
    );

    // The model remembers its action set.
    fails(
        d,
        &[
            "evaluate",
            "--domain",
            "hydro-cart-pole",
            "--model",
            "ml.json",
            "--rollouts",
            "2",
        ],
        &["ml.json", "actions", "[-1.0, -0.5, 0.0, 0.5, 1.0]"],
    );
    ok(
        d,
        &[
            "evaluate",
            "--domain",
            "hydro-cart-pole",
            "--set",
            set,
            "--model",
            "ml.json",
            "--rollouts",
            "2",
        ],
    );
    // An explicit --set that disagrees with the file, and a domain whose
    // action set is not a setting, both name the file's line 1.
    fails(
        d,
        &[
            "fit",
            "--domain",
            "hydro-cart-pole",
            "--set",
            "actions=[-1, 1]",
            "--data",
            "rig.csv",
            "--out",
            "x.json",
        ],
        &["rig.csv: line 1", "declares actions", "[-1.0, 1.0]"],
    );
    fit_fails(
        d,
        "car.csv",
        &format!("# actions = [-1.0, 0.0, 1.0]\n{HEADER}\n{ROW}\n"),
        &["car.csv: line 1", "declares actions", "[-0.001, 0.001]"],
    );
    // A declared set the domain refuses is the file's fault, not --set's.
    let body = file.split_once('\n').unwrap().1;
    write(d, "bad-rig.csv", &format!("# actions = [0, 2]\n{body}"));
    fails(
        d,
        &[
            "fit",
            "--domain",
            "hydro-cart-pole",
            "--data",
            "bad-rig.csv",
            "--out",
            "x.json",
        ],
        &[
            "bad-rig.csv: line 1",
            "declared actions [0.0, 2.0]",
            "[-1, 1]",
        ],
    );
    // A model file from before the setting existed was fitted under the
    // default set, and is refused under another.
    let mut old: Value = serde_json::from_slice(&read(d, "ml.json")).unwrap();
    old["domain_config"]
        .as_object_mut()
        .unwrap()
        .remove("actions");
    write(d, "old.json", &old.to_string());
    fails(
        d,
        &[
            "evaluate",
            "--domain",
            "hydro-cart-pole",
            "--set",
            set,
            "--model",
            "old.json",
            "--rollouts",
            "2",
        ],
        &["old.json", "fitted with actions [-1.0, -0.9"],
    );
    // An invalid command set is a config error naming the field.
    fails(
        d,
        &[
            "collect",
            "--domain",
            "hydro-cart-pole",
            "--set",
            "actions=[1, 0]",
            "--episodes",
            "1",
            "--out",
            "y.csv",
        ],
        &["actions", "increasing"],
    );
    assert!(!d.join("x.json").exists() && !d.join("y.csv").exists());
}

#[test]
fn sensitivity_reports_both_judges_writes_csv_and_plot_and_rejects_bad_input() {
    let dir = tempdir();
    let d = dir.path();
    ok(
        d,
        &small_args(vec![
            "collect",
            "--episodes",
            "60",
            "--seed",
            "2",
            "--out",
            "data.csv",
        ]),
    );
    let args = |extra: &[&'static str]| {
        let mut a = small_args(vec![
            "sensitivity",
            "--data",
            "data.csv",
            "--draws",
            "8",
            "--rollouts",
            "4",
            "--threshold",
            "-150",
        ]);
        a.extend_from_slice(extra);
        a
    };
    let report = json(&ok(
        d,
        &args(&["--json", "--csv", "draws.csv", "--plot", "hist"]),
    ));
    assert_eq!(report["draws"].as_array().unwrap().len(), 8);
    assert_eq!(report["return_range"], serde_json::json!([-200.0, 0.0]));
    for column in ["true_system", "mfmc", "corrected_mfmc"] {
        let c = &report[column];
        assert_eq!(c["scored"], 8, "{column}: {c}");
        // The quantiles are ordered and ML's score is the ML row's.
        let q: Vec<f64> = c["quantiles"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert!(q.windows(2).all(|w| w[0] <= w[1]), "{column}: {q:?}");
        let ml_key = match column {
            "true_system" => "true_return",
            other => other,
        };
        assert_eq!(c["ml"], report["ml"][ml_key]["mean"], "{column}");
    }
    assert!(report["ml"]["parameters"]["theta1"].is_number());
    // The rock car's class misses the rock, and the findings say so and
    // whether the two MFMC judges agree on ML's policy.
    assert_eq!(report["lack_of_fit"]["verdict"], "misspecified");
    // The findings word the report's own numbers by the command's
    // thresholds (75 % for "hardly matters", rho 0.5 for "a poor judge").
    let findings: Vec<&str> = report["findings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap())
        .collect();
    let share = report["true_system"]["poor_share"].as_f64().unwrap();
    let flat = findings[0].starts_with("the parameters hardly matter");
    assert_eq!(flat, share >= 0.75, "{share}: {findings:?}");
    assert!(findings[0].contains(&format!("{:.0} %", 100.0 * share)));
    let rho = report["rank_correlation"].as_f64().unwrap();
    let judged = findings
        .iter()
        .find(|f| f.starts_with("MFMC ranks"))
        .unwrap();
    assert_eq!(
        judged.contains("a poor judge"),
        rho < 0.5,
        "{rho}: {judged}"
    );
    assert!(judged.contains(&format!("rho = {rho:.2}")), "{judged}");
    assert!(
        findings
            .iter()
            .any(|f| f.starts_with("ML's fit: the class misses structure")),
        "{findings:?}"
    );
    // The judges disagree when they are 10 % of the return range apart.
    let (plain, corrected) = (
        report["ml"]["mfmc"]["mean"].as_f64().unwrap(),
        report["ml"]["corrected_mfmc"]["mean"].as_f64().unwrap(),
    );
    let apart = (plain - corrected).abs() / 200.0 > 0.1;
    assert!(
        findings.iter().any(|f| if apart {
            f.contains("not to be trusted")
        } else {
            f.starts_with("MFMC and model-corrected MFMC agree")
        }),
        "{plain} {corrected}: {findings:?}"
    );
    // Every draw and ML's fit are CSV rows with the class's parameters.
    let csv = text(&read(d, "draws.csv"));
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "draw,theta1,theta2,mfmc,mfmc_se,corrected_mfmc,corrected_mfmc_se,true_return,true_se,error"
    );
    assert!(lines.next().unwrap().starts_with("ml,"));
    assert_eq!(lines.count(), 8);
    assert!(read(d, "hist.png").starts_with(b"\x89PNG"));
    assert!(text(&read(d, "hist.svg")).contains("MFMC"));
    // The same seed gives the same report; the text names the findings.
    assert_eq!(
        json(&ok(d, &args(&["--json"]))),
        json(&ok(d, &args(&["--json", "--csv", "draws.csv"])))
    );
    let text_report = ok(d, &args(&["--quiet"]));
    assert!(text_report.contains("true system") && text_report.contains(">= -150"));
    // Policy draws name the policy class's parameters.
    let policies = json(&ok(d, &args(&["--json", "--policies"])));
    assert_eq!(policies["class"], "switching-line");
    assert!(policies["draws"][0]["parameters"]["offset"].is_number());
    // Bad input: one clean error naming the argument or file.
    fails(
        d,
        &small_args(vec!["sensitivity", "--data", "data.csv", "--draws", "0"]),
        &["`draws`"],
    );
    fails(
        d,
        &small_args(vec!["sensitivity", "--rollouts", "0"]),
        &["--rollouts 0 needs --data"],
    );
    fails(
        d,
        &small_args(vec!["sensitivity", "--data", "missing.csv"]),
        &["missing.csv"],
    );
    fails(
        d,
        &[
            "sensitivity",
            "--domain",
            "cart-pole",
            "--policies",
            "--episodes-p",
            "0",
        ],
        &["`episodes_p`"],
    );
}

/// `--out` at a FIFO (the `/dev/null` case: a device that must stay one)
/// writes the same bytes through it and leaves it a FIFO; it used to be
/// renamed over, which turned `/dev/null` into a plain file.
#[cfg(unix)]
#[test]
fn out_at_a_fifo_writes_through_and_keeps_it() {
    use std::io::Read;
    use std::os::unix::fs::FileTypeExt;
    let dir = tempfile::tempdir().unwrap();
    collect_small(dir.path(), "plain.csv");
    let fifo = dir.path().join("pipe.csv");
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || {
            let mut bytes = Vec::new();
            std::fs::File::open(fifo)
                .unwrap()
                .read_to_end(&mut bytes)
                .unwrap();
            bytes
        })
    };
    collect_small(dir.path(), "pipe.csv");
    // Checked before joining: a replaced FIFO would leave the reader waiting.
    let kind = std::fs::symlink_metadata(&fifo).unwrap().file_type();
    assert!(kind.is_fifo(), "--out replaced the FIFO: {kind:?}");
    let plain = std::fs::read(dir.path().join("plain.csv")).unwrap();
    assert_eq!(reader.join().unwrap(), plain);
}

/// An output that names the input dataset would replace it (writes are
/// atomic renames, so they always succeed): `fit --out` and `sensitivity
/// --csv` refuse it before any work, and the dataset is left as it was;
/// an output in a missing folder is refused before the work, not after.
#[test]
fn outputs_that_are_the_input_or_lie_in_missing_folders_are_refused_first() {
    let d = tempdir();
    collect_small(d.path(), "rig.csv");
    let before = read(d.path(), "rig.csv");
    let fit = |out: &str| format!("fit --set {ROCK} --data rig.csv --out {out}");
    for (args, says) in [
        (
            fit("./rig.csv"),
            "--out ./rig.csv is the input --data rig.csv",
        ),
        (
            format!("sensitivity --set {ROCK} --data rig.csv --draws 2 --csv rig.csv"),
            "--csv rig.csv is the input --data rig.csv",
        ),
        (
            fit("nodir/m.json"),
            "--out nodir/m.json: the folder nodir does not exist",
        ),
        (
            "collect --episodes 2 --out nodir/c.csv".to_string(),
            "--out nodir/c.csv: the folder nodir does not exist",
        ),
    ] {
        let args: Vec<&str> = args.split(' ').collect();
        fails(d.path(), &args, &[says]);
    }
    assert_eq!(read(d.path(), "rig.csv"), before, "the dataset was touched");
    assert_eq!(entries(d.path()), ["rig.csv"]);
}
