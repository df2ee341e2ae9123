//! The roles of a run: the wire codes of a hello, and one process per role.

use super::*;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use std::fmt::Debug;

/// A role of a run. A run has exactly one process of each: a second plant or controller would publish a
/// second stream of states or torques into the run, a second supervisor would start and stop it.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    Plant,
    Controller,
    Supervisor,
}

/// [`Hello::role`] of a plant.
pub const ROLE_PLANT: u32 = 1;
/// [`Hello::role`] of a controller.
pub const ROLE_CONTROLLER: u32 = 2;

impl Role {
    /// In the order a launcher starts them: the supervisor first, to hear the others' hellos.
    pub const ALL: [Role; 3] = [Role::Supervisor, Role::Controller, Role::Plant];

    /// "plant": in node names (`armrt-<role>-<run>`), options (`--here`) and the report.
    pub const fn name(self) -> &'static str {
        match self {
            Role::Plant => "plant",
            Role::Controller => "controller",
            Role::Supervisor => "supervisor",
        }
    }

    /// armrt's own program of this role.
    pub const fn program(self) -> &'static str {
        match self {
            Role::Plant => "armrt-plant",
            Role::Controller => "armrt-controller",
            Role::Supervisor => "armrt-supervisor",
        }
    }

    /// The role a hello says (the supervisor sends none).
    pub const fn from_wire(code: u32) -> Option<Role> {
        match code {
            ROLE_PLANT => Some(Role::Plant),
            ROLE_CONTROLLER => Some(Role::Controller),
            _ => None,
        }
    }

    pub fn from_name(name: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.name() == name)
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Another live process has this role in the run already: the process that found it must not join.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{0}")]
pub struct RoleTaken(pub String);

/// Fails with [`RoleTaken`] if another live process has `node`'s name, `armrt-<role>-<run>`, in iceoryx2's
/// node list (a run has one plant, one controller and one supervisor). A dead one (SIGKILL) does not count:
/// a restarted process takes its place. A node list that cannot be read refuses nothing.
pub fn claim_role<S: iceoryx2::service::Service>(
    node: &Node<S>,
    role: &str,
    run: &str,
) -> Result<(), Error> {
    match live_holder::<S>(&node.name().to_string(), Some(node.id().value())) {
        None => Ok(()),
        Some(pid) => Err(Box::new(RoleTaken(format!(
            "another {role} is already in run {run} ({}): a run has one {role}; end that process first, or \
             give this one another --run",
            pid.map_or("pid unknown".to_owned(), |pid| format!("pid {pid}"))
        )))),
    }
}

/// The live process that holds `role` in `run`, if any (Some(its pid, when iceoryx2 knows it)): the
/// launcher's `--join` waits for a leaving controller with it.
pub fn role_holder(role: &str, run: &str) -> Option<Option<i32>> {
    set_log_level(LogLevel::Error);
    live_holder::<ipc::Service>(&format!("armrt-{role}-{run}"), None)
}

/// A live node named `name` other than `except`. A node list that cannot be read finds none.
fn live_holder<S: iceoryx2::service::Service>(
    name: &str,
    except: Option<u128>,
) -> Option<Option<i32>> {
    let mut holder: Option<Option<i32>> = None;
    let _ = Node::<S>::list(Config::global_config(), |state| {
        if let NodeState::Alive(view) = &state {
            let same_name = view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str() == name);
            if same_name && Some(view.id().value()) != except {
                holder = Some(view.id().pid::<S>().ok().map(|pid| pid.value()));
                return CallbackProgression::Stop;
            }
        }
        CallbackProgression::Continue
    });
    holder
}
