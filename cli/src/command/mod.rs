//! The subcommands, grouped as `armrt --help` lists them. Each tool parses its own options (so that its
//! `--help`, its config-file section and its errors are its own), under the name `armrt <command>`.

mod diff;
mod pipeline;
mod plot;
mod recover;
mod replay;
mod run;
mod sim;

use std::ffi::OsString;
use std::process::ExitCode;

/// What a subcommand runs: its arguments after the subcommand's name, with `armrt <name>` first.
type Execute = fn(Vec<OsString>) -> ExitCode;

/// One subcommand: its group in `--help`, its name, one line on what it does, and what runs it.
struct Subcommand {
    group: &'static str,
    name: &'static str,
    about: &'static str,
    execute: Execute,
}

const LIFECYCLE: &str = "Lifecycle (a run, and the pipeline's own programs it starts)";
const INSPECTION: &str = "Inspection (of a run's MCAP log)";
const STUDY: &str = "Study";

const SUBCOMMANDS: &[Subcommand] = &[
    Subcommand {
        group: LIFECYCLE,
        name: "run",
        about: "one run: plant, controller and supervisor as processes over iceoryx2, placed for real time",
        execute: run::main,
    },
    Subcommand {
        group: LIFECYCLE,
        name: "plant",
        about: "the plant simulator, the clock master (armrt-plant)",
        execute: pipeline::plant,
    },
    Subcommand {
        group: LIFECYCLE,
        name: "controller",
        about: "the FL + MPC controller (armrt-controller)",
        execute: pipeline::controller,
    },
    Subcommand {
        group: LIFECYCLE,
        name: "supervisor",
        about: "starts and stops a run, records its log, writes its report (armrt-supervisor)",
        execute: pipeline::supervisor,
    },
    Subcommand {
        group: LIFECYCLE,
        name: "link",
        about: "carries a run's services between hosts over Zenoh; `link pingpong` measures it (armrt-link)",
        execute: pipeline::link,
    },
    Subcommand {
        group: INSPECTION,
        name: "replay",
        about: "feeds a log's states to a controller and compares its torques with the recorded ones",
        execute: replay::main,
    },
    Subcommand {
        group: INSPECTION,
        name: "diff",
        about: "says where two logs first differ, channel by channel",
        execute: diff::main,
    },
    Subcommand {
        group: INSPECTION,
        name: "plot",
        about: "renders a log's figures (PNG) and the arm moving (GIF)",
        execute: plot::main,
    },
    Subcommand {
        group: INSPECTION,
        name: "recover",
        about: "copies what a killed supervisor's log holds into a complete log",
        execute: recover::main,
    },
    Subcommand {
        group: STUDY,
        name: "sim",
        about: "the in-process reference run: one point, a sweep's points, or a log's score",
        execute: sim::main,
    },
];

/// Runs `armrt ARGS…`: a subcommand, or the front door's own help and version.
pub fn dispatch(mut args: Vec<OsString>) -> ExitCode {
    let Some(first) = args.first().map(|a| a.to_string_lossy().into_owned()) else {
        eprint!("{}", help());
        return ExitCode::from(armrt::cli::exit::BAD_INPUT);
    };
    match first.as_str() {
        "-h" | "--help" | "help" => {
            print!("{}", help());
            return ExitCode::SUCCESS;
        }
        "-V" | "--version" => {
            println!("armrt {}", env!("CARGO_PKG_VERSION"));
            return ExitCode::SUCCESS;
        }
        _ => {}
    }
    let Some(subcommand) = SUBCOMMANDS.iter().find(|s| s.name == first) else {
        eprintln!(
            "armrt: error: no subcommand {first:?}{}; `armrt --help` lists them",
            suggestion(&first)
        );
        return ExitCode::from(armrt::cli::exit::BAD_INPUT);
    };
    args[0] = OsString::from(format!("armrt {}", subcommand.name));
    (subcommand.execute)(args)
}

/// " (did you mean plot?)" when one subcommand's name is one edit or a prefix away.
fn suggestion(given: &str) -> String {
    SUBCOMMANDS
        .iter()
        .find(|s| s.name.starts_with(given) || edits_apart(s.name, given) <= 1)
        .map_or_else(String::new, |s| format!(" (did you mean {}?)", s.name))
}

/// Levenshtein distance, for the suggestion.
fn edits_apart(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diagonal = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let above = row[j + 1];
            row[j + 1] = (above + 1)
                .min(row[j] + 1)
                .min(diagonal + usize::from(ca != *cb));
            diagonal = above;
        }
    }
    row[b.len()]
}

/// `armrt --help`: the subcommands in their groups.
fn help() -> String {
    let mut text = format!(
        "armrt {}: a real-time FL + MPC control pipeline over iceoryx2 shared memory\n\n\
         Usage: armrt <COMMAND> [ARGS]...   (armrt <COMMAND> --help for its options)\n",
        env!("CARGO_PKG_VERSION")
    );
    let mut group = "";
    for s in SUBCOMMANDS {
        if s.group != group {
            group = s.group;
            text.push_str(&format!("\n{group}:\n"));
        }
        text.push_str(&format!("  {:<11} {}\n", s.name, s.about));
    }
    text.push_str(
        "\nFrom a checkout, scripts/run.sh builds what is missing, then runs armrt run (docs/usage.md).\n",
    );
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn help_lists_every_subcommand_once_in_its_group() {
        let help = help();
        for s in SUBCOMMANDS {
            let line = format!("  {:<11} {}", s.name, s.about);
            assert_eq!(help.matches(&line).count(), 1, "{}", s.name);
        }
        for group in [LIFECYCLE, INSPECTION, STUDY] {
            assert_eq!(help.matches(&format!("\n{group}:\n")).count(), 1, "{group}");
        }
    }

    #[test]
    fn a_near_miss_is_answered_with_the_subcommand_meant() {
        assert_eq!(suggestion("plt"), " (did you mean plot?)");
        assert_eq!(suggestion("rec"), " (did you mean recover?)");
        assert_eq!(suggestion("xyzzy"), "");
    }
}
