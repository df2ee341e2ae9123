//! The README's quick start is what CI runs.

use crate::common;

/// The command lines of the README's first code block under "## Quick start".
fn quick_start_commands() -> Vec<String> {
    let readme = std::fs::read_to_string(common::repo_root().join("README.md")).expect("README.md");
    let section = readme
        .split("## Quick start")
        .nth(1)
        .expect("Quick start section");
    let block = section.split("```").nth(1).expect("a code block");
    block
        .lines()
        .map(|l| l.split('#').next().unwrap_or("").trim().to_owned())
        .filter(|l| !l.is_empty())
        .collect()
}

#[test]
fn quick_start_has_two_commands_and_ci_runs_exactly_them() {
    let commands = quick_start_commands();
    assert_eq!(commands, ["scripts/run.sh", "scripts/test.sh"]);
    let ci = std::fs::read_to_string(common::repo_root().join(".ci/run")).expect(".ci/run");
    let ci_lines: Vec<&str> = ci.lines().map(str::trim).collect();
    for command in &commands {
        assert!(
            ci_lines.contains(&command.as_str()),
            ".ci/run does not run {command:?}"
        );
    }
}
