//! What `armrt run` takes: the options the launcher has always had, and the plan they make (which
//! roles run here, across hosts or not, the run's name).

use armrt::cli::Failure;
use std::path::PathBuf;

/// Launch one armrt run: plant, controller and supervisor as three processes over iceoryx2.
#[derive(Debug, clap::Parser)]
#[command(
    name = "armrt run",
    // As the bash launcher did: an option given again overrides (a script adds to a default line).
    args_override_self = true,
    version,
    after_help = "Examples:\n  \
  armrt run                                     scenario (i), 1 kHz, realtime, 3 s\n  \
  armrt run --scenario ii --mode lockstep --duration 5\n  \
  armrt run --plant \"python3 my_plant.py\"       another plant process (gets --run/--rate/--mode/... appended)\n  \
  armrt run --controller target/release/examples/pd_controller   another controller process\n  \
  armrt run --live --duration 120               watch and steer it in Foxglove at ws://127.0.0.1:8765\n  \
  armrt run --run R --here plant,supervisor --link-listen tcp/10.0.0.1:7447   host a of two (docs/distributed.md)\n  \
  armrt run --run R --here controller --link-connect tcp/10.0.0.1:7447         host b\n  \
  armrt run --join R --controller target/release/examples/pd_controller   replace run R's controller\n\n\
No child outlives it. On Ctrl-C or SIGTERM every child is stopped (SIGTERM, then SIGKILL after 2 s). A dead plant \
or controller stops nobody: the plant brakes in safe mode, the supervisor records and reports (docs/protocol.md, \
\"When a process dies\"). A supervisor that dies without ending the run stops the others at once. Exit status: \
docs/usage.md, \"Exit status\"."
)]
pub struct Args {
    /// Seed scenario: i or ii (default i).
    #[arg(long)]
    pub scenario: Option<String>,
    /// Initial joint angles A,B, rad (overrides the scenario).
    #[arg(long, value_name = "A,B", allow_negative_numbers = true)]
    pub theta0: Option<String>,
    /// Reference joint angles A,B, rad (overrides the scenario).
    #[arg(long = "theta-d", value_name = "A,B", allow_negative_numbers = true)]
    pub theta_d: Option<String>,
    /// Simulated seconds (default 3).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub duration: Option<String>,
    /// Tick rate, Hz (default 1000).
    #[arg(long, value_name = "HZ", allow_negative_numbers = true)]
    pub rate: Option<String>,
    /// realtime or lockstep (default realtime).
    #[arg(long)]
    pub mode: Option<String>,
    /// Torque deadline after its state, µs (default: one period).
    #[arg(long = "deadline-us", value_name = "US", allow_negative_numbers = true)]
    pub deadline_us: Option<String>,
    /// Torque when the answer is late or missing: hold or zero (default hold).
    #[arg(long)]
    pub fallback: Option<String>,
    /// Exit 6 if the run has more than N deadline misses.
    #[arg(long = "max-misses", value_name = "N", allow_negative_numbers = true)]
    pub max_misses: Option<String>,
    /// Serve the run live to Foxglove (WebSocket) and take setpoints and gains from it (default
    /// 127.0.0.1:8765, this host only; docs/live.md).
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub live: Option<String>,
    /// Apply the accepted changes of an earlier (steered) run's log at the same ticks.
    #[arg(long = "steer-from", value_name = "MCAP")]
    pub steer_from: Option<PathBuf>,
    /// TOML config with [plant], [controller], [supervisor] sections (see configs/); options given here
    /// override it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Folder for <run>.mcap and <run>.report.json.
    #[arg(long, value_name = "DIR", default_value = "runs")]
    pub out: PathBuf,
    /// Run name (default: a fresh one).
    #[arg(long, value_name = "NAME")]
    pub run: Option<String>,
    /// Start CMD instead of the built-in plant (gets the [plant] section of --config as options).
    #[arg(long, value_name = "CMD")]
    pub plant: Option<String>,
    /// More options for the plant, e.g. "--torque-limit 50,50 --payload 0.2".
    #[arg(long = "plant-args", value_name = "ARGS", allow_hyphen_values = true)]
    pub plant_args: Option<String>,
    /// Start CMD instead of the built-in controller (gets the [controller] section of --config as options,
    /// and --run/--scenario/--theta0/--theta-d).
    #[arg(long, value_name = "CMD")]
    pub controller: Option<String>,
    /// More options for the controller, e.g. "--law constrained --horizon 20 --torque-limit 50,50".
    #[arg(
        long = "controller-args",
        value_name = "ARGS",
        allow_hyphen_values = true
    )]
    pub controller_args: Option<String>,
    /// The recommended real-time configuration, and fail if it is not permitted: plant and controller on
    /// the last CPU under SCHED_FIFO 81 (plant, the clock master) and 80 (controller) with mlock and that
    /// CPU kept out of idle states beyond polling, supervisor on CPU 0. The default when the user may use
    /// SCHED_FIFO and mlock (root, or CAP_SYS_NICE + CAP_IPC_LOCK) and there are 2+ CPUs.
    #[arg(long, conflicts_with = "no_rt")]
    pub rt: bool,
    /// A plain run: normal priority, no pinning, no mlock.
    #[arg(long = "no-rt")]
    pub no_rt: bool,
    /// Start a controller into running run RUN, to take the place of its controller once that one has left
    /// (SIGTERM) or died (docs/usage.md, "Swap a controller"); the run's --scenario/--theta0/--theta-d/--config
    /// are taken from <out>/RUN.launch unless given.
    #[arg(long, value_name = "RUN", conflicts_with_all = ["run", "here"])]
    pub join: Option<String>,
    /// The roles that run on this host (comma-separated: plant,controller,supervisor; default all three);
    /// the others run on other hosts, reached through armrt-link (docs/distributed.md). Needs --run (the
    /// same on every host) and --link-listen or --link-connect.
    #[arg(long, value_name = "ROLES")]
    pub here: Option<String>,
    /// This host's link listens on the Zenoh endpoint EP (e.g. tcp/10.0.0.1:7447).
    #[arg(long = "link-listen", value_name = "EP")]
    pub link_listen: Option<String>,
    /// This host's link connects to another host's link at EP.
    #[arg(long = "link-connect", value_name = "EP")]
    pub link_connect: Option<String>,
    /// peer (two hosts), router (the host the others connect to, three or more hosts) or client (the others).
    #[arg(long = "link-mode", value_name = "MODE", default_value = "peer")]
    pub link_mode: String,
    /// Do not render the figures (armrt plot) after the run.
    #[arg(long = "no-plot")]
    pub no_plot: bool,
}

pub use armrt::protocol::Role;

/// Whether the real-time configuration is asked for, refused, or up to what this user may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtChoice {
    Auto,
    Insist,
    Off,
}

/// What the options make of a run, checked before anything starts.
#[derive(Debug)]
pub struct Plan {
    pub run: String,
    pub here: Vec<Role>,
    /// Some role runs on another host: a link carries the run's services.
    pub across: bool,
    /// `--join`: a controller into a running run.
    pub join: bool,
    pub rt: RtChoice,
}

impl Plan {
    pub fn is_here(&self, role: Role) -> bool {
        self.here.contains(&role)
    }
}

/// Checks the launcher's own options (the processes check theirs) and makes the plan.
pub fn plan(args: &Args) -> Result<Plan, Failure> {
    let join = args.join.is_some();
    let here = match (&args.here, join) {
        (_, true) => vec![Role::Controller],
        (None, false) => Role::ALL.to_vec(),
        (Some(list), false) => roles(list)?,
    };
    let across = !join && here.len() < Role::ALL.len();
    if across {
        if args.run.is_none() {
            return Err(Failure::bad_input(
                "--here needs --run NAME, the same on every host",
            ));
        }
        if args.link_listen.is_none() && args.link_connect.is_none() {
            return Err(Failure::bad_input(
                "--here needs --link-listen or --link-connect (docs/distributed.md)",
            ));
        }
    }
    let run = match args.join.as_ref().or(args.run.as_ref()) {
        Some(run) => run.clone(),
        None => fresh_run_name(),
    };
    let rt = match (args.rt, args.no_rt) {
        (true, _) => RtChoice::Insist,
        (_, true) => RtChoice::Off,
        _ => RtChoice::Auto,
    };
    Ok(Plan {
        run,
        here,
        across,
        join,
        rt,
    })
}

/// `--here plant,supervisor`.
fn roles(list: &str) -> Result<Vec<Role>, Failure> {
    let mut here = Vec::new();
    for name in list.split(',') {
        let role = Role::ALL
            .into_iter()
            .find(|r| r.name() == name)
            .ok_or_else(|| {
                Failure::bad_input(format!(
                    "--here: unknown role {name:?} (plant, controller, supervisor, separated by commas, no spaces)"
                ))
            })?;
        if !here.contains(&role) {
            here.push(role);
        }
    }
    // Started in the launcher's order whatever order they were given in.
    here.sort_by_key(|r| Role::ALL.iter().position(|a| a == r));
    Ok(here)
}

/// run-YYYYmmdd-HHMMSS-PID, in local time.
fn fresh_run_name() -> String {
    let mut stamp = [0u8; 32];
    // SAFETY: time, localtime_r and strftime write only into the buffers given.
    let written = unsafe {
        let now = libc::time(std::ptr::null_mut());
        let mut tm: libc::tm = std::mem::zeroed();
        libc::localtime_r(&now, &mut tm);
        libc::strftime(
            stamp.as_mut_ptr().cast(),
            stamp.len(),
            c"%Y%m%d-%H%M%S".as_ptr(),
            &tm,
        )
    };
    let stamp = String::from_utf8_lossy(&stamp[..written]);
    format!("run-{stamp}-{}", std::process::id())
}

/// What a `--join` controller is started with: the run's own choices, written by the launcher that
/// started the run (`<out>/<run>.launch`, one `key=value` a line).
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Launched {
    pub scenario: Option<String>,
    pub theta0: Option<String>,
    pub theta_d: Option<String>,
    pub config: Option<PathBuf>,
}

impl Launched {
    pub fn of(args: &Args) -> Self {
        Self {
            scenario: args.scenario.clone(),
            theta0: args.theta0.clone(),
            theta_d: args.theta_d.clone(),
            config: args.config.clone(),
        }
    }

    pub fn to_text(&self) -> String {
        let line = |key: &str, value: Option<&str>| format!("{key}={}\n", value.unwrap_or(""));
        [
            line("scenario", self.scenario.as_deref()),
            line("theta0", self.theta0.as_deref()),
            line("theta_d", self.theta_d.as_deref()),
            line("config", self.config.as_ref().and_then(|p| p.to_str())),
        ]
        .concat()
    }

    pub fn from_text(text: &str) -> Self {
        let mut launched = Self::default();
        for (key, value) in text.lines().filter_map(|l| l.split_once('=')) {
            let value = (!value.is_empty()).then(|| value.to_owned());
            match key {
                "scenario" => launched.scenario = value,
                "theta0" => launched.theta0 = value,
                "theta_d" => launched.theta_d = value,
                "config" => launched.config = value.map(PathBuf::from),
                _ => {}
            }
        }
        launched
    }

    /// The options given now, and the run's own where none is given.
    pub fn or(self, run: Launched) -> Self {
        Self {
            scenario: self.scenario.or(run.scenario),
            theta0: self.theta0.or(run.theta0),
            theta_d: self.theta_d.or(run.theta_d),
            config: self.config.or(run.config),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    fn args(list: &[&str]) -> Args {
        Args::try_parse_from(std::iter::once("armrt run").chain(list.iter().copied()))
            .expect("valid options")
    }

    #[test]
    fn the_roles_here_start_in_the_launchers_order_whatever_order_they_were_given_in() {
        let plan = plan(&args(&[
            "--here",
            "plant,supervisor",
            "--run",
            "r",
            "--link-listen",
            "tcp/127.0.0.1:7447",
        ]))
        .expect("a plan");
        assert_eq!(plan.here, [Role::Supervisor, Role::Plant]);
        assert!(plan.across);
    }

    #[test]
    fn a_run_across_hosts_needs_a_name_and_an_endpoint() {
        let no_name = plan(&args(&["--here", "plant", "--link-listen", "tcp/x:1"]));
        assert!(no_name.is_err_and(|f| f.message.contains("--run NAME")));
        let no_link = plan(&args(&["--here", "plant", "--run", "r"]));
        assert!(no_link.is_err_and(|f| f.message.contains("--link-listen")));
        let unknown = plan(&args(&["--here", "plant,arm", "--run", "r"]));
        assert!(unknown.is_err_and(|f| f.message.contains("unknown role \"arm\"")));
    }

    #[test]
    fn a_join_takes_the_runs_own_choices_unless_given_again() {
        let run = Launched {
            scenario: Some("ii".into()),
            theta0: Some("0.1,0.2".into()),
            theta_d: None,
            config: Some("configs/x.toml".into()),
        };
        assert_eq!(Launched::from_text(&run.to_text()), run);
        let given = Launched {
            scenario: Some("i".into()),
            ..Launched::default()
        };
        let joined = given.or(run);
        assert_eq!(joined.scenario.as_deref(), Some("i"));
        assert_eq!(joined.theta0.as_deref(), Some("0.1,0.2"));
    }

    #[test]
    fn a_fresh_run_name_is_dated_and_carries_the_pid() {
        let name = fresh_run_name();
        let parts: Vec<&str> = name.split('-').collect();
        assert_eq!(parts.len(), 4, "{name}");
        assert_eq!(
            (parts[0], parts[1].len(), parts[2].len()),
            ("run", 8, 6),
            "{name}"
        );
        assert_eq!(parts[3], std::process::id().to_string());
    }
}
