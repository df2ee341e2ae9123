//! A controller leaving a running run and another taking its place: who answers now, each controller's
//! stretch of the run, and what a replacement must be told so that it answers as its predecessor would.

use crate::report::ControllerStretch;
use crate::steering::Change;
use armrt::protocol::Hello;

/// The run's controllers: the one answering now (or gone, and not yet replaced) and every stretch so far.
pub struct Controllers {
    pub hello: Hello,
    pub description: String,
    /// It says it applies gain changes.
    pub retunes: bool,
    /// False from the supervisor's noticing it left until a replacement is accepted.
    pub present: bool,
    pub stretches: Vec<ControllerStretch>,
    /// Every change sent to a controller, with the tick it applies from, in the order sent.
    sent: Vec<(u64, Change)>,
}

impl Controllers {
    pub fn new(hello: Hello, description: String, retunes: bool) -> Self {
        let first = ControllerStretch {
            pid: hello.pid,
            description: description.clone(),
            joined_after_s: 0.0,
            joined_after_tick: None,
            first_tick: None,
            last_tick: None,
            torques: 0,
            compute_ns: Default::default(),
            left: None,
        };
        Self {
            hello,
            description,
            retunes,
            present: true,
            stretches: vec![first],
            sent: Vec::new(),
        }
    }

    /// A change the controller was sent (before Start, replayed or live), `newest` the newest state so far.
    /// Of each kind only what a replacement needs is kept (the last applied, and those to come), so that a
    /// day of live steering does not grow the list.
    pub fn sent(&mut self, from_seq: u64, change: Change, newest: Option<u64>) {
        self.sent.push((from_seq, change));
        let Some(newest) = newest else {
            return;
        };
        let needed = self.needed(newest, true);
        let mut i = 0;
        self.sent.retain(|_| {
            i += 1;
            needed.contains(&(i - 1))
        });
    }

    /// The controller is gone (`how`); a replacement may take its place.
    pub fn left(&mut self, how: &str) {
        self.present = false;
        if let Some(stretch) = self.stretches.last_mut() {
            stretch.left.get_or_insert_with(|| how.to_owned());
        }
    }

    /// `hello` takes the place of the controller that left.
    pub fn joined(
        &mut self,
        hello: Hello,
        description: String,
        retunes: bool,
        after_s: f64,
        after_tick: Option<u64>,
    ) {
        self.stretches.push(ControllerStretch {
            pid: hello.pid,
            description: description.clone(),
            joined_after_s: after_s,
            joined_after_tick: after_tick,
            first_tick: None,
            last_tick: None,
            torques: 0,
            compute_ns: Default::default(),
            left: None,
        });
        (self.hello, self.description, self.retunes, self.present) =
            (hello, description, retunes, true);
    }

    /// What a replacement is sent before its Start, so that it holds the reference and the gains its
    /// predecessor held: of each kind, the last change already applied by `next_tick` (the state it will
    /// answer first), and every change still to come. Gain changes only for a controller that takes them.
    /// At most one applied change per kind plus those pending: the controller's queues hold them.
    pub fn for_replacement(&self, next_tick: u64, retunes: bool) -> Vec<(u64, Change)> {
        self.needed(next_tick, retunes)
            .into_iter()
            .map(|i| self.sent[i])
            .collect()
    }

    /// The places in `sent` of [`Self::for_replacement`]'s changes, in the order it gives them.
    fn needed(&self, next_tick: u64, retunes: bool) -> Vec<usize> {
        let is_gains = |c: &Change| matches!(c, Change::Gains { .. });
        let mut needed = Vec::new();
        for gains in [false, true] {
            if gains && !retunes {
                continue;
            }
            let of_kind = || {
                self.sent
                    .iter()
                    .enumerate()
                    .filter(move |(_, (_, c))| is_gains(c) == gains)
            };
            // The controller applies changes by tick, and those of one tick in the order they came.
            let applied = of_kind()
                .filter(|(_, (at, _))| *at <= next_tick)
                .max_by_key(|(i, (at, _))| (*at, *i))
                .map(|(i, _)| i);
            needed.extend(applied);
            needed.extend(
                of_kind()
                    .filter(|(_, (at, _))| *at > next_tick)
                    .map(|(i, _)| i),
            );
        }
        needed
    }

    /// Whether the run changed the gains (a replacement that takes none answers with its own).
    pub fn gains_changed(&self) -> bool {
        self.sent
            .iter()
            .any(|(_, c)| matches!(c, Change::Gains { .. }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use armrt::Gains;

    fn gains(k1: f64) -> Change {
        Change::Gains {
            gains: Gains::direct(k1, 1.0, k1).unwrap(),
            // Finite, so that two changes compare equal (a direct change has NaN here).
            zeta: 1.0,
            omega0: k1,
        }
    }

    fn controllers() -> Controllers {
        let mut c = Controllers::new(Hello::default(), "first".into(), true);
        c.sent(10, Change::Setpoint([0.1, 0.2]), None);
        c.sent(20, Change::Setpoint([0.3, 0.4]), None);
        c.sent(15, gains(4.0), None);
        c.sent(500, Change::Setpoint([0.5, 0.6]), None);
        c.sent(600, gains(9.0), None);
        c
    }

    #[test]
    fn a_replacement_gets_the_last_applied_change_of_each_kind_and_all_to_come() {
        let sent = controllers().for_replacement(100, true);
        assert_eq!(
            sent,
            vec![
                (20, Change::Setpoint([0.3, 0.4])),
                (500, Change::Setpoint([0.5, 0.6])),
                (15, gains(4.0)),
                (600, gains(9.0)),
            ]
        );
    }

    #[test]
    fn the_applied_change_is_the_latest_by_tick_not_by_sending() {
        let mut c = Controllers::new(Hello::default(), "first".into(), true);
        c.sent(30, Change::Setpoint([0.3, 0.3]), None);
        c.sent(10, Change::Setpoint([0.1, 0.1]), None);
        assert_eq!(
            c.for_replacement(50, true),
            vec![(30, Change::Setpoint([0.3, 0.3]))]
        );
    }

    #[test]
    fn changes_no_replacement_needs_are_not_kept() {
        let mut c = Controllers::new(Hello::default(), "first".into(), true);
        for k in 0..10_000u64 {
            // A live change every 50 ticks, applying 20 ticks after it was decided.
            c.sent(k * 50 + 20, Change::Setpoint([k as f64, 0.0]), Some(k * 50));
        }
        assert!(c.sent.len() <= 2, "{}", c.sent.len());
        assert_eq!(
            c.for_replacement(10_000 * 50, true),
            vec![(9_999 * 50 + 20, Change::Setpoint([9_999.0, 0.0]))]
        );
    }

    #[test]
    fn a_direct_gain_change_is_kept_though_its_response_is_nan() {
        let mut c = Controllers::new(Hello::default(), "first".into(), true);
        let direct = Change::Gains {
            gains: Gains::direct(7.0, 2.0, 7.0).unwrap(),
            zeta: f64::NAN,
            omega0: f64::NAN,
        };
        c.sent(100, direct, Some(50));
        c.sent(200, Change::Setpoint([0.1, 0.1]), Some(150));
        let sent = c.for_replacement(300, true);
        assert_eq!(sent.len(), 2);
        assert!(
            matches!(sent[1], (100, Change::Gains { gains, .. }) if gains.k1 == 7.0),
            "{sent:?}"
        );
    }

    #[test]
    fn a_change_due_at_the_replacements_first_state_counts_as_applied() {
        let sent = controllers().for_replacement(20, true);
        assert_eq!(sent[0], (20, Change::Setpoint([0.3, 0.4])));
    }

    #[test]
    fn a_replacement_that_takes_no_gain_changes_is_sent_none() {
        let sent = controllers().for_replacement(100, false);
        assert!(sent.iter().all(|(_, c)| matches!(c, Change::Setpoint(_))));
        assert_eq!(sent.len(), 2);
    }

    #[test]
    fn a_stretch_ends_with_how_its_controller_left_and_the_next_begins() {
        let mut c = controllers();
        c.left("killed");
        assert!(!c.present);
        let hello = Hello {
            pid: 42,
            ..Hello::default()
        };
        c.joined(hello, "second".into(), false, 1.25, Some(1200));
        assert!(c.present && !c.retunes);
        assert_eq!(c.stretches.len(), 2);
        assert_eq!(c.stretches[0].left.as_deref(), Some("killed"));
        assert_eq!(
            (c.stretches[1].pid, c.stretches[1].joined_after_tick),
            (42, Some(1200))
        );
    }
}
