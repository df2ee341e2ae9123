//! The first `scripts/run.sh` builds what `scripts/test.sh` then reuses: every compilation unit of run.sh's
//! build (each crate with its features and profile) is one of the test build's, so a newcomer's tests compile
//! only what the run did not need (the link's Zenoh, the live view, the tests themselves). Cargo unifies a
//! crate's features over the packages of one build; run.sh builds `armrt-unify` (unify/Cargo.toml), whose
//! only job is to turn on in the one-host build what the others turn on.

use std::collections::BTreeSet;
use std::process::Command;

use crate::common;

/// The units of `cargo ARGS` (cargo's unit graph, behind -Z unstable-options): crate, target, mode, features
/// and profile, which with the units below them decide whether a built artifact is reused.
fn units(args: &[&str]) -> BTreeSet<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
    let out = Command::new(cargo)
        .args(args)
        .args(["--unit-graph", "-Z", "unstable-options"])
        .current_dir(common::repo_root())
        .env("RUSTC_BOOTSTRAP", "1")
        .output()
        .expect("run cargo");
    assert!(
        out.status.success(),
        "cargo {args:?} --unit-graph: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let graph: serde_json::Value = serde_json::from_slice(&out.stdout).expect("a unit graph");
    let units = graph["units"].as_array().expect("units");
    units
        .iter()
        .map(|u| {
            let package = u["pkg_id"].as_str().unwrap_or_default();
            let package = package.rsplit('#').next().unwrap_or(package);
            format!(
                "{package} {} {} {} {}",
                u["target"]["name"], u["mode"], u["features"], u["profile"]
            )
        })
        .collect()
}

/// The packages run.sh builds for a one-host run, from the script itself.
fn run_sh_packages() -> Vec<String> {
    let script =
        std::fs::read_to_string(common::repo_root().join("scripts/run.sh")).expect("run.sh");
    let line = script
        .lines()
        .find(|l| l.trim_start().starts_with("packages=("))
        .expect("run.sh's packages=(...) line");
    let inside = line.split_once('(').and_then(|(_, r)| r.split_once(')'));
    let inside = inside.expect("packages=(...)").0;
    inside.split_whitespace().map(str::to_owned).collect()
}

#[test]
fn every_unit_of_the_first_run_sh_build_is_reused_by_the_test_build() {
    let packages = run_sh_packages();
    assert!(packages.contains(&"armrt-plant".to_owned()), "{packages:?}");
    let mut run_sh = vec!["build", "--release"];
    run_sh.extend(packages.iter().map(String::as_str));
    let first_run = units(&run_sh);
    // scripts/test.sh's build, then its tests.
    let mut tests = units(&[
        "build",
        "--release",
        "--workspace",
        "--all-features",
        "--bins",
        "--examples",
    ]);
    tests.extend(units(&[
        "test",
        "--workspace",
        "--release",
        "--all-features",
        "--no-run",
    ]));
    // The supervisor's own binaries are built again with the live view; everything else must be reused.
    let rebuilt: Vec<&String> = first_run
        .iter()
        .filter(|u| !u.starts_with("armrt-supervisor@") && !tests.contains(*u))
        .collect();
    assert!(
        rebuilt.is_empty(),
        "{} of {} units of run.sh's build are built again by scripts/test.sh (turn their features on in \
         armrt's Cargo.toml): {rebuilt:#?}",
        rebuilt.len(),
        first_run.len()
    );
    assert!(first_run.len() > 100, "{} units", first_run.len());
}
