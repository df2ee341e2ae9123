//! `armrt run`: one run's plant, controller and supervisor as three processes over iceoryx2 (or the
//! roles of this host, with a link to the others), placed for real time when this user may, watched
//! until they end, with the report, the figures and an exit status that names the outcome.

mod children;
mod options;
mod placement;

use super::pipeline::sibling;
use armrt::cli::{exit, Failure};
use children::{Ended, Process, Watched};
use clap::Parser;
use options::{Args, Launched, Plan, Role};
use placement::Placement;
use std::ffi::OsString;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// One line on the launcher's stderr. Never a panic on a closed stderr (`armrt run 2>&1 | head`): the
/// children must still be stopped.
fn say(line: &str) {
    let _ = writeln!(std::io::stderr(), "armrt run: {line}");
}

pub fn main(argv: Vec<OsString>) -> ExitCode {
    let args = match Args::try_parse_from(argv) {
        Ok(args) => args,
        Err(e) if e.use_stderr() => {
            let _ = e.print();
            let _ = writeln!(std::io::stderr(), "(armrt run --help lists the options)");
            return ExitCode::from(exit::BAD_INPUT);
        }
        Err(e) => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
    };
    // A closed stdout or stderr must not kill the launcher before it has stopped its children.
    // SAFETY: sets one signal's disposition before any child or thread is started.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_IGN) };
    match launch(&args) {
        Ok(code) => ExitCode::from(code),
        Err(failure) => {
            say(&failure.message);
            ExitCode::from(failure.code)
        }
    }
}

/// What every process of the run is started with.
struct Start {
    plan: Plan,
    placement: Placement,
    /// The scenario, θ0, θd and config the run uses (for `--join`, the run's own unless given).
    chosen: Launched,
    /// The folder of the pipeline's executables.
    bin: PathBuf,
}

fn launch(args: &Args) -> Result<u8, Failure> {
    let plan = options::plan(args)?;
    let placement = Placement::choose(plan.rt)?;
    let chosen = chosen_options(args, &plan);
    let bin = pipeline_folder()?;
    let start = Start {
        plan,
        placement,
        chosen,
        bin,
    };
    check_options(args, &start)?;
    say(&start.placement.describe());
    let resume = start.placement.resume_latency();
    let code = run_processes(args, &start);
    if let Some(resume) = &resume {
        resume.restore();
    }
    code
}

/// `--join`: the run's own choices from its launch file, unless given again.
fn chosen_options(args: &Args, plan: &Plan) -> Launched {
    let given = Launched::of(args);
    if !plan.join {
        return given;
    }
    let file = launch_file(args, plan);
    match std::fs::read_to_string(&file) {
        Ok(text) => given.or(Launched::from_text(&text)),
        Err(_) => {
            say(&format!(
                "no {} (was run {} started by armrt run with --out {}?): the controller gets only the options given here",
                file.display(),
                plan.run,
                args.out.display()
            ));
            given
        }
    }
}

fn launch_file(args: &Args, plan: &Plan) -> PathBuf {
    args.out.join(format!("{}.launch", plan.run))
}

/// Where armrt-plant and the others are: beside this executable (a build, or an installed copy).
fn pipeline_folder() -> Result<PathBuf, Failure> {
    let plant = sibling(Role::Plant.program()).ok_or_else(|| {
        Failure::bad_input(
            "armrt-plant is neither beside this executable nor on PATH (cargo build --release, or scripts/run.sh)",
        )
    })?;
    Ok(plant.parent().map(Path::to_path_buf).unwrap_or_default())
}

/// Options the launcher hands on, checked by the built-in processes' own parsers before anything starts:
/// a bad value is refused once, not by each process as it starts.
fn check_options(args: &Args, start: &Start) -> Result<(), Failure> {
    let mut checks: Vec<(Role, Vec<String>)> = Vec::new();
    if start.plan.is_here(Role::Supervisor) {
        checks.push((Role::Supervisor, supervisor_args(args, start)));
    }
    if start.plan.is_here(Role::Controller) && args.controller.is_none() {
        checks.push((Role::Controller, builtin_controller_args(args, start)));
    }
    if start.plan.is_here(Role::Plant) && args.plant.is_none() {
        checks.push((Role::Plant, builtin_plant_args(args, start)));
    }
    for (role, options) in checks {
        let out = Command::new(start.bin.join(role.program()))
            .args(&options)
            .arg("--check")
            .stdin(Stdio::null())
            .output()
            .map_err(|e| Failure::bad_input(format!("cannot run {}: {e}", role.program())))?;
        if !out.status.success() {
            let said = String::from_utf8_lossy(&out.stderr);
            let said = said
                .lines()
                .find_map(|l| l.split_once("error: ").map(|(_, why)| why))
                .unwrap_or("refused its options")
                .trim();
            return Err(Failure::bad_input(format!(
                "{}: {said}; nothing was started (armrt run --help lists the options)",
                role.program()
            )));
        }
    }
    Ok(())
}

fn supervisor_args(args: &Args, start: &Start) -> Vec<String> {
    let mut list = vec![
        "--run".to_owned(),
        start.plan.run.clone(),
        "--out".to_owned(),
        path_text(&args.out),
    ];
    push(
        &mut list,
        "--config",
        start.chosen.config.as_deref().map(path_text),
    );
    push(&mut list, "--duration", args.duration.clone());
    push(&mut list, "--max-misses", args.max_misses.clone());
    push(&mut list, "--live", args.live.clone());
    push(
        &mut list,
        "--steer-from",
        args.steer_from.as_deref().map(path_text),
    );
    if start.plan.across {
        // A peer elsewhere lives while its samples come (docs/distributed.md).
        for role in [Role::Plant, Role::Controller] {
            if !start.plan.is_here(role) {
                list.extend(["--remote".to_owned(), role.name().to_owned()]);
            }
        }
    }
    list
}

/// --run, --config, --scenario, --theta0, --theta-d as given (the built-in processes' defaults otherwise).
fn common_args(start: &Start) -> Vec<String> {
    let mut list = vec!["--run".to_owned(), start.plan.run.clone()];
    push(
        &mut list,
        "--config",
        start.chosen.config.as_deref().map(path_text),
    );
    push(&mut list, "--scenario", start.chosen.scenario.clone());
    push(&mut list, "--theta0", start.chosen.theta0.clone());
    push(&mut list, "--theta-d", start.chosen.theta_d.clone());
    list
}

/// The plant's own options: rate, mode, fallback, deadline, and the torque clock across hosts.
fn plant_choices(args: &Args, start: &Start) -> Vec<String> {
    let mut list = Vec::new();
    push(&mut list, "--rate", args.rate.clone());
    push(&mut list, "--mode", args.mode.clone());
    push(&mut list, "--fallback", args.fallback.clone());
    push(&mut list, "--deadline-us", args.deadline_us.clone());
    // A controller elsewhere has a clock of its own: the plant judges each torque by when it arrives.
    if start.plan.across && !start.plan.is_here(Role::Controller) {
        list.extend(["--torque-clock".to_owned(), "arrival".to_owned()]);
    }
    list
}

fn builtin_plant_args(args: &Args, start: &Start) -> Vec<String> {
    let mut list = common_args(start);
    list.extend(plant_choices(args, start));
    list.extend(start.placement.plant_options());
    list.extend(words(args.plant_args.as_deref()));
    list
}

fn builtin_controller_args(args: &Args, start: &Start) -> Vec<String> {
    let mut list = common_args(start);
    list.extend(start.placement.controller_options());
    list.extend(words(args.controller_args.as_deref()));
    list
}

/// Another plant or controller gets every choice spelled out, defaults included, so it needs no armrt
/// defaults of its own: the defaults, then the config's section (checked against the built-in process's
/// options), then the command line's choices; where an option repeats, the last one counts. Real-time
/// options are not added: give them in --plant-args/--controller-args if the process takes them.
fn spelled_out(args: &Args, start: &Start, role: Role) -> Result<Vec<String>, Failure> {
    let mut list = words(Some(&format!("--run {} --scenario i", start.plan.run)));
    if role == Role::Plant {
        list.extend(words(Some("--rate 1000 --mode realtime --fallback hold")));
    }
    if let Some(config) = &start.chosen.config {
        let out = Command::new(start.bin.join(role.program()))
            .args(["--run", &start.plan.run, "--config"])
            .arg(config)
            .arg("--config-as-args")
            .stdin(Stdio::null())
            .output()
            .map_err(|e| Failure::bad_input(format!("cannot run {}: {e}", role.program())))?;
        if !out.status.success() {
            return Err(Failure::bad_input(format!(
                "cannot read [{}] of {}: {}",
                role.name(),
                config.display(),
                String::from_utf8_lossy(&out.stderr).trim()
            )));
        }
        list.extend(
            String::from_utf8_lossy(&out.stdout)
                .lines()
                .map(str::to_owned),
        );
    }
    push(&mut list, "--scenario", start.chosen.scenario.clone());
    push(&mut list, "--theta0", start.chosen.theta0.clone());
    push(&mut list, "--theta-d", start.chosen.theta_d.clone());
    if role == Role::Plant {
        list.extend(plant_choices(args, start));
    }
    let extra = match role {
        Role::Plant => args.plant_args.as_deref(),
        _ => args.controller_args.as_deref(),
    };
    list.extend(words(extra));
    Ok(list)
}

/// A `--plant`/`--controller` command line, run by bash as the user typed it, with `options` after it.
fn user_command(command_line: &str, role: Role, options: &[String]) -> Command {
    let mut command = Command::new("bash");
    command
        .arg("-c")
        .arg(format!("exec {command_line} \"$@\""))
        .arg(role.name())
        .args(options);
    command
}

fn run_processes(args: &Args, start: &Start) -> Result<u8, Failure> {
    let interrupted = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&interrupted))
            .map_err(|e| Failure::bad_input(format!("cannot handle signal {signal}: {e}")))?;
    }
    if start.plan.join {
        await_leaving_controller(&start.plan.run, &interrupted);
    }
    let mut link = start_link(args, start)?;
    let mut children: Vec<Process> = Vec::new();
    let started = match start_roles(args, start, &mut children) {
        Ok(started) => started,
        Err(failure) => {
            children::stop_all(&mut children);
            stop_link(&mut link);
            return Err(failure);
        }
    };
    let mut pids: Vec<String> = children
        .iter()
        .map(|c| format!("{} pid {}", c.name, c.pid()))
        .collect();
    if let Some(link) = &link {
        pids.push(format!("link pid {}", link.pid()));
    }
    say(&format!("run {}: {}", start.plan.run, pids.join(", ")));
    let watched = children::watch(&mut children, &start.plan.run, &started, &interrupted, &say);
    stop_link(&mut link);
    let (code, failed) = children::status(&children);
    let log = args.out.join(format!("{}.mcap", start.plan.run));
    if start.plan.is_here(Role::Supervisor) {
        after_the_run(args, start, &children, &log);
    }
    if code != 0 {
        let how = if watched == Watched::Interrupted {
            " (interrupted)"
        } else {
            ""
        };
        say(&format!(
            "run {} failed{how}: {}",
            start.plan.run,
            failed.join(", ")
        ));
    }
    Ok(code)
}

/// How long `--join` waits for the run's controller to leave: a SIGTERMed controller waits up to 1 s for a
/// Stop before it exits.
const JOIN_WAIT: std::time::Duration = std::time::Duration::from_secs(3);

/// `--join` right after the old controller was killed or told to stop: wait for it to leave (saying so);
/// one that stays is refused by the new controller itself ("another controller is already in run …").
fn await_leaving_controller(run: &str, interrupted: &AtomicBool) {
    let Some(pid) = armrt::protocol::role_holder("controller", run) else {
        return;
    };
    let pid = pid.map_or("pid unknown".to_owned(), |pid| format!("pid {pid}"));
    say(&format!(
        "run {run}'s controller ({pid}) is still there: waiting up to {} s for it to leave",
        JOIN_WAIT.as_secs()
    ));
    let began = std::time::Instant::now();
    while began.elapsed() < JOIN_WAIT && !interrupted.load(std::sync::atomic::Ordering::SeqCst) {
        if armrt::protocol::role_holder("controller", run).is_none() {
            say("it has left: starting the new controller");
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// The supervisor, the controller and the plant that run here, in that order; returns the flag that
/// says when the supervisor has started the run.
fn start_roles(
    args: &Args,
    start: &Start,
    children: &mut Vec<Process>,
) -> Result<Arc<AtomicBool>, Failure> {
    let mut started = Arc::new(AtomicBool::new(false));
    if start.plan.is_here(Role::Supervisor) {
        let launched = std::fs::create_dir_all(&args.out)
            .and_then(|()| std::fs::write(launch_file(args, &start.plan), start.chosen.to_text()));
        if let Err(e) = launched {
            say(&format!(
                "cannot write {} ({e}): a later --join gets only the options given to it",
                launch_file(args, &start.plan).display()
            ));
        }
        let mut command = Command::new(start.bin.join(Role::Supervisor.program()));
        command.args(supervisor_args(args, start));
        let mut supervisor = children::spawn(
            "supervisor",
            command,
            start.placement.supervisor_cpu(),
            Stdio::piped(),
        )?;
        started = children::forward_supervisor(&mut supervisor, &start.plan.run);
        children.push(supervisor);
    }
    if start.plan.is_here(Role::Controller) {
        let command = match &args.controller {
            Some(line) => user_command(
                line,
                Role::Controller,
                &spelled_out(args, start, Role::Controller)?,
            ),
            None => {
                let mut command = Command::new(start.bin.join(Role::Controller.program()));
                command.args(builtin_controller_args(args, start));
                command
            }
        };
        children.push(children::spawn(
            "controller",
            command,
            None,
            Stdio::inherit(),
        )?);
    }
    if start.plan.is_here(Role::Plant) {
        let command = match &args.plant {
            Some(line) => user_command(line, Role::Plant, &spelled_out(args, start, Role::Plant)?),
            None => {
                let mut command = Command::new(start.bin.join(Role::Plant.program()));
                command.args(builtin_plant_args(args, start));
                command
            }
        };
        children.push(children::spawn("plant", command, None, Stdio::inherit())?);
    }
    Ok(started)
}

/// The link to the other hosts' roles, before anything of the run starts.
fn start_link(args: &Args, start: &Start) -> Result<Option<Process>, Failure> {
    if !start.plan.across {
        return Ok(None);
    }
    let here: Vec<&str> = start.plan.here.iter().map(|r| r.name()).collect();
    let mut command = Command::new(start.bin.join("armrt-link"));
    command.args([
        "--run",
        &start.plan.run,
        "--here",
        &here.join(","),
        "--mode",
        &args.link_mode,
    ]);
    if let Some(endpoint) = &args.link_listen {
        command.args(["--listen", endpoint]);
    }
    if let Some(endpoint) = &args.link_connect {
        command.args(["--connect", endpoint]);
    }
    Ok(Some(children::spawn(
        "link",
        command,
        None,
        Stdio::inherit(),
    )?))
}

/// SIGINT, then SIGKILL after 2 s.
fn stop_link(link: &mut Option<Process>) {
    if let Some(process) = link.take() {
        children::stop_with(&mut [process], libc::SIGINT);
    }
}

/// What a user needs after the processes have ended: how to recover the log of a killed supervisor,
/// and the figures.
fn after_the_run(args: &Args, start: &Start, children: &[Process], log: &Path) {
    let supervisor_killed = children
        .iter()
        .any(|c| c.name == "supervisor" && matches!(c.ended, Some(Ended::Signal(_))));
    if supervisor_killed && log.exists() {
        say(&format!(
            "the supervisor did not close the log: `armrt recover {} --out {}` copies what it holds into a complete log",
            log.display(),
            args.out
                .join(format!("{}.recovered.mcap", start.plan.run))
                .display()
        ));
    }
    // A killed supervisor's log has no summary yet: its figures come from the recovered copy.
    if !args.no_plot && !supervisor_killed && log.exists() {
        let figures = args.out.join(format!("{}-figures", start.plan.run));
        if let Err(failure) = super::plot::figures_of(log, &figures) {
            let _ = writeln!(std::io::stderr(), "armrt plot: error: {failure}");
            say("figures could not be rendered");
        }
    }
}

fn push(list: &mut Vec<String>, flag: &str, value: Option<String>) {
    if let Some(value) = value {
        list.push(flag.to_owned());
        list.push(value);
    }
}

fn words(text: Option<&str>) -> Vec<String> {
    text.map(|t| t.split_whitespace().map(str::to_owned).collect())
        .unwrap_or_default()
}

fn path_text(path: &Path) -> String {
    path.to_string_lossy().into_owned()
}
