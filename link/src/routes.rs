//! Which topic goes where: the protocol's publishers and subscribers by role (docs/protocol.md,
//! "Services"). A host exports a topic that one of its roles publishes and a role elsewhere reads, and
//! imports one that a role elsewhere publishes and one of its roles reads.

use armrt::protocol::{
    EVENT_STATE, EVENT_TORQUE, TOPIC_CONTROL, TOPIC_CONTROLLER_STATS, TOPIC_HELLO, TOPIC_INFO,
    TOPIC_LOGGED, TOPIC_STATE, TOPIC_TICK, TOPIC_TORQUE,
};

pub use armrt::protocol::Role;

#[derive(Debug)]
pub struct Route {
    pub topic: &'static str,
    pub publishers: &'static [Role],
    pub subscribers: &'static [Role],
    /// Rung after each sample, so a peer sleeping on it wakes.
    pub event: Option<&'static str>,
}

use Role::{Controller, Plant, Supervisor};

/// Every topic of a run, in the protocol's causal order: commands, the handshake and the logger's progress
/// come before the states they let the plant publish, a state before its torque. The link sends what it
/// has in this order.
pub const ROUTES: &[Route] = &[
    Route {
        topic: TOPIC_CONTROL,
        publishers: &[Supervisor],
        subscribers: &[Plant, Controller],
        event: None,
    },
    Route {
        topic: TOPIC_INFO,
        publishers: &[Plant, Controller],
        subscribers: &[Supervisor],
        event: None,
    },
    Route {
        topic: TOPIC_HELLO,
        publishers: &[Plant, Controller],
        subscribers: &[Supervisor],
        event: None,
    },
    Route {
        topic: TOPIC_LOGGED,
        publishers: &[Supervisor],
        subscribers: &[Plant],
        event: None,
    },
    Route {
        topic: TOPIC_STATE,
        publishers: &[Plant],
        subscribers: &[Controller, Supervisor],
        event: Some(EVENT_STATE),
    },
    Route {
        topic: TOPIC_TICK,
        publishers: &[Plant],
        subscribers: &[Supervisor],
        event: None,
    },
    Route {
        topic: TOPIC_TORQUE,
        publishers: &[Controller],
        subscribers: &[Plant, Supervisor],
        event: Some(EVENT_TORQUE),
    },
    Route {
        topic: TOPIC_CONTROLLER_STATS,
        publishers: &[Controller],
        subscribers: &[Supervisor],
        event: None,
    },
];

impl Route {
    /// A role here publishes it and a role elsewhere reads it.
    pub fn exported(&self, here: &[Role]) -> bool {
        self.publishers.iter().any(|r| here.contains(r))
            && self.subscribers.iter().any(|r| !here.contains(r))
    }

    /// A role elsewhere publishes it and a role here reads it.
    pub fn imported(&self, here: &[Role]) -> bool {
        self.publishers.iter().any(|r| !here.contains(r))
            && self.subscribers.iter().any(|r| here.contains(r))
    }

    /// The Zenoh key: the same name as the iceoryx2 service.
    pub fn key(&self, run: &str) -> String {
        armrt::protocol::service_name(run, self.topic)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn topics(here: &[Role], f: impl Fn(&Route, &[Role]) -> bool) -> Vec<&'static str> {
        ROUTES
            .iter()
            .filter(|r| f(r, here))
            .map(|r| r.topic)
            .collect()
    }

    #[test]
    fn a_peers_description_crosses_before_its_hello() {
        // A peer sends PeerInfo, then Hello; the supervisor takes both hellos as the end of the
        // handshake, so a description behind its hello could arrive too late to be read.
        let at = |topic| ROUTES.iter().position(|r| r.topic == topic);
        assert!(at(TOPIC_INFO) < at(TOPIC_HELLO));
    }

    #[test]
    fn a_host_never_both_exports_and_imports_a_topic() {
        let all = [Plant, Controller, Supervisor];
        for mask in 1..8u8 {
            let here: Vec<Role> = (0..3)
                .filter(|i| mask & (1 << i) != 0)
                .map(|i| all[i])
                .collect();
            for route in ROUTES {
                assert!(
                    !(route.exported(&here) && route.imported(&here)),
                    "{} with {here:?}",
                    route.topic
                );
            }
        }
    }

    #[test]
    fn the_controller_host_sends_torques_and_takes_states_and_commands() {
        let here = [Controller];
        assert_eq!(
            topics(&here, Route::exported),
            [
                TOPIC_INFO,
                TOPIC_HELLO,
                TOPIC_TORQUE,
                TOPIC_CONTROLLER_STATS
            ]
        );
        assert_eq!(topics(&here, Route::imported), [TOPIC_CONTROL, TOPIC_STATE]);
    }

    #[test]
    fn the_plant_and_supervisor_host_sends_states_and_commands_to_the_controller_only() {
        let here = [Plant, Supervisor];
        assert_eq!(topics(&here, Route::exported), [TOPIC_CONTROL, TOPIC_STATE]);
        assert_eq!(
            topics(&here, Route::imported),
            [
                TOPIC_INFO,
                TOPIC_HELLO,
                TOPIC_TORQUE,
                TOPIC_CONTROLLER_STATS
            ]
        );
    }

    #[test]
    fn a_lone_supervisor_takes_everything_and_sends_commands_and_progress() {
        let here = [Supervisor];
        assert_eq!(
            topics(&here, Route::exported),
            [TOPIC_CONTROL, TOPIC_LOGGED]
        );
        assert_eq!(
            topics(&here, Route::imported),
            [
                TOPIC_INFO,
                TOPIC_HELLO,
                TOPIC_STATE,
                TOPIC_TICK,
                TOPIC_TORQUE,
                TOPIC_CONTROLLER_STATS
            ]
        );
    }
}
