//! Deterministic misses for lockstep runs: which ticks' torques count as missed, so that what a miss costs
//! can be measured without the noise of a real clock. A forced miss goes the way a real one does: the plant
//! applies its fallback, the watchdog counts it, the tick report logs its outcome. The schedule is fixed
//! before the run (a list, a seeded draw per tick, or a recorded realtime run's outcomes); the tick loop only
//! reads it, so a forced miss allocates nothing and the same schedule gives the same bits.

use crate::cli::Failure;
use crate::log::read::read_recorded;
use crate::protocol::TorqueOutcome;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use std::path::Path;

/// Where a lockstep run's misses come from.
#[derive(Debug, Default)]
pub enum MissSchedule {
    /// No forced miss: every torque counts (lockstep's rule).
    #[default]
    None,
    /// The torques answering the states of these ticks count as missed (sorted, disjoint, inclusive ranges).
    Ticks {
        ranges: Vec<(u64, u64)>,
        kind: TorqueOutcome,
    },
    /// Each tick's torque misses with probability `rate`, one draw per tick from a seeded PCG.
    Bernoulli {
        rate: f64,
        kind: TorqueOutcome,
        seed: u64,
        rng: Pcg64,
    },
    /// A recorded run's outcome of the torque answering each state, by the state's seq (on time past its
    /// end). The log has it in the next tick's report, which applied (or missed) that torque.
    Recorded {
        outcomes: Vec<TorqueOutcome>,
        source: String,
    },
    /// Outcomes drawn tick by tick from a first-order Markov chain fitted to a recorded run's outcomes,
    /// so its bursts of misses keep their lengths on average: row i of `cumulative` is the cumulative
    /// distribution of the next outcome after outcome `CLASSES[i]`.
    Markov {
        cumulative: [[f64; 4]; 4],
        current: usize,
        seed: u64,
        rng: Pcg64,
        source: String,
    },
}

/// The outcomes a tick can have after tick 0, in the Markov chain's order.
const CLASSES: [TorqueOutcome; 4] = [
    TorqueOutcome::OnTime,
    TorqueOutcome::Late,
    TorqueOutcome::Missing,
    TorqueOutcome::PlantLate,
];

fn class_of(outcome: TorqueOutcome) -> usize {
    match outcome {
        TorqueOutcome::Initial | TorqueOutcome::OnTime => 0,
        TorqueOutcome::Late => 1,
        TorqueOutcome::Missing => 2,
        TorqueOutcome::PlantLate => 3,
    }
}

impl MissSchedule {
    /// `--miss-ticks "100,200-209"`: ticks and inclusive ranges, in any order.
    pub fn ticks(list: &str, kind: TorqueOutcome) -> Result<Self, Failure> {
        let bad = |why: String| Failure::bad_input(format!("--miss-ticks {list:?}: {why}"));
        let mut ranges = Vec::new();
        for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let tick = |s: &str| {
                s.trim()
                    .parse::<u64>()
                    .map_err(|_| bad(format!("{s:?} is not a tick number")))
            };
            let (first, last) = match item.split_once('-') {
                Some((a, b)) => (tick(a)?, tick(b)?),
                None => (tick(item)?, tick(item)?),
            };
            if last < first {
                return Err(bad(format!("{item:?}: a range runs upwards")));
            }
            ranges.push((first, last));
        }
        if ranges.is_empty() {
            return Err(bad("no tick given".into()));
        }
        ranges.sort_unstable();
        let mut merged: Vec<(u64, u64)> = Vec::with_capacity(ranges.len());
        for (first, last) in ranges {
            match merged.last_mut() {
                Some(prev) if first <= prev.1.saturating_add(1) => prev.1 = prev.1.max(last),
                _ => merged.push((first, last)),
            }
        }
        Ok(Self::Ticks {
            ranges: merged,
            kind,
        })
    }

    /// `--miss-rate P --miss-seed S`.
    pub fn bernoulli(rate: f64, kind: TorqueOutcome, seed: u64) -> Result<Self, Failure> {
        if !(0.0..=1.0).contains(&rate) {
            return Err(Failure::bad_input(format!(
                "--miss-rate {rate} must be a probability between 0 and 1"
            )));
        }
        Ok(Self::Bernoulli {
            rate,
            kind,
            seed,
            rng: Pcg64::seed_from_u64(seed),
        })
    }

    /// `--misses-from LOG`: the recorded run's outcomes tick by tick.
    pub fn recorded(log: &Path) -> Result<Self, Failure> {
        let outcomes = recorded_outcomes(log)?;
        Ok(Self::Recorded {
            outcomes,
            source: log.display().to_string(),
        })
    }

    /// `--misses-like LOG --miss-seed S`: outcomes drawn from the recorded run's, bursts and all.
    pub fn like(log: &Path, seed: u64) -> Result<Self, Failure> {
        let outcomes = recorded_outcomes(log)?;
        Ok(Self::markov(&outcomes, seed, log.display().to_string()))
    }

    fn markov(outcomes: &[TorqueOutcome], seed: u64, source: String) -> Self {
        let mut counts = [[0u64; 4]; 4];
        for pair in outcomes.windows(2) {
            counts[class_of(pair[0])][class_of(pair[1])] += 1;
        }
        let mut cumulative = [[0.0; 4]; 4];
        for (row, count) in cumulative.iter_mut().zip(counts) {
            let total: u64 = count.iter().sum();
            let mut sum = 0u64;
            for (c, n) in row.iter_mut().zip(count) {
                sum += n;
                // An outcome the log never left: the chain goes back to on time.
                *c = if total == 0 {
                    1.0
                } else {
                    sum as f64 / total as f64
                };
            }
            row[3] = 1.0;
        }
        Self::Markov {
            cumulative,
            current: 0,
            seed,
            rng: Pcg64::seed_from_u64(seed),
            source,
        }
    }

    /// The outcome forced on the torque answering state `k` (the plant applies it, or its fallback, at tick
    /// k + 1), or None: the answer as it came. Called once per tick, in order from tick 0, so the seeded
    /// schedules draw the same numbers for the same ticks.
    #[inline]
    pub fn forced(&mut self, k: u64) -> Option<TorqueOutcome> {
        match self {
            Self::None => None,
            Self::Ticks { ranges, kind } => {
                // Ranges are few; a binary search keeps a long list cheap without a cursor.
                let i = ranges.partition_point(|&(_, last)| last < k);
                ranges
                    .get(i)
                    .filter(|&&(first, _)| first <= k)
                    .map(|_| *kind)
            }
            Self::Bernoulli {
                rate, kind, rng, ..
            } => (rng.random::<f64>() < *rate).then_some(*kind),
            Self::Recorded { outcomes, .. } => usize::try_from(k)
                .ok()
                .and_then(|i| outcomes.get(i))
                .copied()
                .filter(|o| *o != TorqueOutcome::OnTime && *o != TorqueOutcome::Initial),
            Self::Markov {
                cumulative,
                current,
                rng,
                ..
            } => {
                let u = rng.random::<f64>();
                let next = cumulative[*current]
                    .iter()
                    .position(|&c| u < c)
                    .unwrap_or(0);
                *current = next;
                (next != 0).then_some(CLASSES[next])
            }
        }
    }

    /// One line for the plant's description (and so the log's metadata).
    pub fn describe(&self) -> Option<String> {
        let kind_name = |k: &TorqueOutcome| match k {
            TorqueOutcome::Late => "late",
            _ => "missing",
        };
        match self {
            Self::None => None,
            Self::Ticks { ranges, kind } => {
                let mut list: Vec<String> = ranges
                    .iter()
                    .take(8)
                    .map(|&(a, b)| {
                        if a == b {
                            a.to_string()
                        } else {
                            format!("{a}-{b}")
                        }
                    })
                    .collect();
                if ranges.len() > 8 {
                    list.push(format!("… ({} ranges)", ranges.len()));
                }
                Some(format!(
                    "forced misses ({}) at ticks {}",
                    kind_name(kind),
                    list.join(",")
                ))
            }
            Self::Bernoulli {
                rate, kind, seed, ..
            } => Some(format!(
                "forced misses ({}) at rate {rate} seed {seed}",
                kind_name(kind)
            )),
            Self::Recorded { outcomes, source } => Some(format!(
                "forced misses: the outcomes of {source} ({} ticks)",
                outcomes.len()
            )),
            Self::Markov { seed, source, .. } => {
                Some(format!("forced misses drawn like {source}'s seed {seed}"))
            }
        }
    }
}

/// A recorded run's outcomes by the state each torque answered: tick report k + 1's outcome at index k. A
/// tick absent from the log counts as on time.
fn recorded_outcomes(log: &Path) -> Result<Vec<TorqueOutcome>, Failure> {
    let recorded = read_recorded(log)
        .map_err(|e| Failure::bad_input(format!("miss pattern {}: {e}", log.display())))?;
    let Some(last) = recorded.ticks.iter().map(|t| t.seq).max() else {
        return Err(Failure::bad_input(format!(
            "miss pattern {}: the log has no tick reports (/armrt/tick)",
            log.display()
        )));
    };
    // A run's log numbers its ticks 0 … N−1 (the supervisor keeps no other); a seq far past the reports'
    // count is a damaged or foreign log, refused before a table that long is allocated.
    let reports = recorded.ticks.len() as u64;
    if last > reports.saturating_mul(2).saturating_add(1_000) {
        return Err(Failure::bad_input(format!(
            "miss pattern {}: a tick report numbered {last} among only {reports} reports: not a run's log",
            log.display()
        )));
    }
    let len = usize::try_from(last)
        .map_err(|_| Failure::bad_input(format!("miss pattern {}: tick {last}", log.display())))?;
    let mut outcomes = vec![TorqueOutcome::OnTime; len];
    for tick in &recorded.ticks {
        let outcome = TorqueOutcome::from_u32(u32::from(tick.outcome)).ok_or_else(|| {
            Failure::bad_input(format!(
                "miss pattern {}: tick {} has outcome {}, not one armrt knows",
                log.display(),
                tick.seq,
                tick.outcome
            ))
        })?;
        if tick.seq > 0 {
            outcomes[(tick.seq - 1) as usize] = outcome;
        }
    }
    Ok(outcomes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn forced_ticks(schedule: &mut MissSchedule, ticks: u64) -> Vec<u64> {
        (0..ticks)
            .filter(|&k| schedule.forced(k).is_some())
            .collect()
    }

    #[test]
    fn a_tick_list_forces_exactly_its_ticks_and_ranges() {
        let mut s = MissSchedule::ticks("7, 3-5,4,20-21,0", TorqueOutcome::Missing).unwrap();
        assert_eq!(forced_ticks(&mut s, 30), vec![0, 3, 4, 5, 7, 20, 21]);
    }

    #[test]
    fn a_tick_list_refuses_a_backwards_range_and_words() {
        for bad in ["5-3", "x", "", "3-", "-1"] {
            assert!(
                MissSchedule::ticks(bad, TorqueOutcome::Missing).is_err(),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn the_same_seed_forces_the_same_ticks_and_another_seed_others() {
        let draw = |seed| {
            let mut s = MissSchedule::bernoulli(0.1, TorqueOutcome::Late, seed).unwrap();
            forced_ticks(&mut s, 10_000)
        };
        assert_eq!(draw(7), draw(7));
        assert_ne!(draw(7), draw(8));
        let n = draw(7).len() as f64;
        assert!((800.0..1200.0).contains(&n), "rate 0.1 forced {n} of 10000");
    }

    #[test]
    fn outcomes_drawn_like_a_recording_keep_its_miss_rate_and_burst_length() {
        // Bursts of 5 controller misses every 100 ticks: a rate of 5 %, bursts 5 long on average.
        let recorded: Vec<TorqueOutcome> = (0..100_000u64)
            .map(|k| match k {
                k if k % 100 < 5 => TorqueOutcome::Late,
                _ => TorqueOutcome::OnTime,
            })
            .collect();
        let mut s = MissSchedule::markov(&recorded, 3, "test".into());
        let forced = forced_ticks(&mut s, 100_000);
        let bursts = 1 + forced.windows(2).filter(|w| w[1] != w[0] + 1).count();
        let rate = forced.len() as f64 / 100_000.0;
        let burst = forced.len() as f64 / bursts as f64;
        assert!((0.04..0.06).contains(&rate), "rate {rate}");
        assert!((4.0..6.0).contains(&burst), "mean burst {burst}");
    }

    #[test]
    fn a_rate_outside_zero_to_one_is_refused() {
        for rate in [-0.1, 1.5, f64::NAN] {
            assert!(MissSchedule::bernoulli(rate, TorqueOutcome::Missing, 1).is_err());
        }
    }
}
