//! The CLI as a library: a program that registers its own domain runs
//! every command on it, and an unregistered name is a clean error.

use rbms_core::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
use rbms_core::domains::registry::Registry;

/// A domain a program adds: mountain car on a coarse grid under its own
/// name (standing in for a user's system).
fn registry() -> Registry {
    let mut r = Registry::builtin();
    r.register::<MountainCarConfig, _>("coarse-car", "mountain car, coarse grid", |mut c| {
        c.grid_x = 80;
        c.grid_v = 40;
        MountainCarDomain::new(c)
    });
    r
}

fn run(registry: &Registry, args: &[&str]) -> i32 {
    rbms::run_from(
        registry,
        std::iter::once("rbms").chain(args.iter().copied()),
    )
}

#[test]
fn a_registered_domain_runs_collect_fit_evaluate_and_mfmc() {
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name).display().to_string();
    let (data, model) = (path("data.csv"), path("ml.json"));
    let r = registry();
    // `command` with the program's domain and its settings, then `args`.
    let call = |registry: &Registry, command: &str, args: &[&str]| {
        let mut all = vec![command, "--domain", "coarse-car", "--set", "horizon=200"];
        all.extend_from_slice(args);
        run(registry, &all)
    };
    assert_eq!(
        call(
            &r,
            "collect",
            &["--episodes", "30", "--out", &data, "--json"]
        ),
        0
    );
    assert_eq!(
        call(&r, "fit", &["--data", &data, "--out", &model, "--json"]),
        0
    );
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(file["domain"], "coarse-car");
    assert_eq!(file["domain_config"]["horizon"], 200);
    let evaluate = ["--model", model.as_str(), "--rollouts", "3", "--json"];
    assert_eq!(call(&r, "evaluate", &evaluate), 0);
    let mfmc = [
        "--data",
        &data,
        "--model",
        "true",
        "--on-exhausted",
        "pessimistic",
        "--json",
    ];
    assert_eq!(call(&r, "mfmc", &mfmc), 0);
    // The built-in registry does not know the program's domain.
    assert_eq!(call(&Registry::builtin(), "evaluate", &evaluate), 1);
}
