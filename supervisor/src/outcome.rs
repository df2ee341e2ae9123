//! How a recorded run ends for the shell: every failure is printed, the exit status is the one that
//! explains the most.
//!
//! Precedence (docs/protocol.md, "Exit status"): a peer failure (3) explains missing samples and extra
//! misses, so it wins over a failure of the supervisor's own transport (5), which cut the run short and
//! explains an incomplete log (4), which wins over a blown deadline budget (6).

use crate::report::{EndedBy, Report};
use armrt::cli::{exit, Failure};

/// Every way the recorded run failed, in no particular order.
pub fn failures(report: &Report, max_misses: Option<u64>) -> Vec<Failure> {
    let mut failures = Vec::new();
    for (who, contract) in [
        ("plant", &report.plant_contract),
        ("controller", &report.controller_contract),
    ] {
        if contract.violations() > 0 {
            failures.push(Failure::peer(format!(
                "the {who} broke the contract of docs/protocol.md: {}",
                contract.summary()
            )));
        }
    }
    // A controller that died and was replaced by one that stayed to the end handed the run over: its death
    // is in the report, but the run did not fail by it.
    let controllers = &report.head.controllers;
    let handed_over = controllers.len() > 1 && controllers.last().is_some_and(|c| c.left.is_none());
    let dead: Vec<String> = report
        .head
        .dead_peers
        .iter()
        .filter(|d| !(handed_over && d.peer == crate::report::Peer::Controller))
        .map(|d| d.peer.to_string())
        .collect();
    if !dead.is_empty() {
        let mut peers = dead;
        peers.dedup();
        failures.push(Failure::peer(format!(
            "the {} died during the run (the log and the report are complete up to that point)",
            peers.join(" and the ")
        )));
    }
    if report.head.ended_by == EndedBy::PlantStopped {
        failures.push(Failure::peer(format!(
            "the plant stopped publishing after tick {} of {}",
            report.ticks_recorded, report.head.ticks_expected
        )));
    }
    if let Some(budget) = max_misses {
        if report.deadline_misses > budget {
            failures.push(Failure {
                code: exit::DEADLINE_BUDGET,
                message: format!(
                    "{} deadline misses exceed the budget --max-misses {budget}",
                    report.deadline_misses
                ),
            });
        }
    }
    failures
}

/// Lower ranks win: peer, transport, file I/O, deadline budget.
fn rank(code: u8) -> u8 {
    match code {
        exit::PEER => 0,
        exit::TRANSPORT => 1,
        exit::IO => 2,
        exit::DEADLINE_BUDGET => 3,
        _ => 4,
    }
}

/// Prints all but the failure that ranks first, and returns that one (Ok if there is none).
pub fn first_of(mut failures: Vec<Failure>) -> Result<(), Failure> {
    failures.sort_by_key(|f| rank(f.code));
    let mut failures = failures.into_iter();
    let Some(first) = failures.next() else {
        return Ok(());
    };
    for other in failures {
        eprintln!("armrt-supervisor: error: {other}");
    }
    Err(first)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_peer_failure_wins_over_an_incomplete_log_and_a_blown_budget() {
        let failures = vec![
            Failure {
                code: exit::DEADLINE_BUDGET,
                message: "budget".into(),
            },
            Failure::io("log"),
            Failure::peer("dead controller"),
        ];
        let first = first_of(failures).expect_err("a failure");
        assert_eq!(first.code, exit::PEER);
    }

    #[test]
    fn an_incomplete_log_wins_over_a_blown_budget() {
        let failures = vec![
            Failure {
                code: exit::DEADLINE_BUDGET,
                message: "budget".into(),
            },
            Failure::io("log"),
        ];
        assert_eq!(first_of(failures).expect_err("a failure").code, exit::IO);
    }

    #[test]
    fn a_transport_failure_wins_over_an_incomplete_log_but_not_over_a_peer_failure() {
        let transport = || Failure::transport("receiving tick reports");
        let with_log = vec![Failure::io("log"), transport()];
        assert_eq!(
            first_of(with_log).expect_err("a failure").code,
            exit::TRANSPORT
        );
        let with_peer = vec![transport(), Failure::peer("dead plant")];
        assert_eq!(first_of(with_peer).expect_err("a failure").code, exit::PEER);
    }

    #[test]
    fn no_failure_is_success() {
        assert!(first_of(Vec::new()).is_ok());
    }
}
