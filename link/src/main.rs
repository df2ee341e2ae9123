//! armrt-link: carries one run's iceoryx2 services to and from the other hosts over Zenoh, so a plant,
//! controller or supervisor on another machine is a peer like a local one (docs/distributed.md).
//!
//! Each host runs one link next to its armrt processes and says which roles are here. From the protocol's
//! topic table the link knows which topics this host publishes for a role elsewhere (it subscribes to them
//! in iceoryx2 and puts them on Zenoh) and which it receives (it subscribes on Zenoh and publishes them
//! into iceoryx2, ringing the topic's event). Only `armrt/<run>/<topic>` keys of that table cross: nothing
//! else of the host's iceoryx2. The armrt processes stay unchanged; a local plant/controller pair stays
//! pure shared memory and never waits on the network.

mod pingpong;
mod routes;
mod wire;

use armrt::cli::{exit, Failure, RunArgs};
use armrt::node::transport::Iceoryx2;
use clap::Parser;
use routes::{Role, Route, ROUTES};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use wire::{Exporter, Importer};
use zenoh::Wait;

#[derive(Debug, Parser)]
#[command(
    name = "armrt-link",
    about = "Carries one armrt run between hosts over Zenoh",
    after_help = "armrt-link pingpong ping|pong [--listen EP] [--connect EP]: raw Zenoh's round trip, the baseline"
)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// The roles that run on this host (comma-separated): the others are reached over the link.
    #[arg(long, value_delimiter = ',', required = true)]
    here: Vec<Role>,
    /// Zenoh endpoint this link listens on, e.g. tcp/10.0.0.1:7447 (repeatable).
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh endpoint of another host's link, e.g. tcp/10.0.0.1:7447 (repeatable).
    #[arg(long)]
    connect: Vec<String>,
    /// Zenoh's role for this link. Two hosts: peers. Three or more: the host the others connect to is the
    /// router (it carries samples between the others too), the others are its clients.
    #[arg(long, value_enum, default_value_t = Mode::Peer)]
    mode: Mode,
    /// A Zenoh config file (JSON5) for everything else: TLS, authentication, router mode
    /// (docs/distributed.md). --listen/--connect add to it.
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
    /// How often the topics without an event (control, hello, progress) are looked at, ms.
    #[arg(long, default_value_t = 1.0)]
    poll_ms: f64,
    /// Run the link's outbound thread under SCHED_FIFO at this priority (root or CAP_SYS_NICE); the
    /// inbound side runs on Zenoh's receive thread.
    #[arg(long, value_name = "PRIORITY")]
    fifo: Option<i32>,
    /// Pin the link to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Mode {
    Peer,
    Router,
    Client,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Router => "router",
            Mode::Client => "client",
        }
    }
}

fn main() -> ExitCode {
    // `armrt-link pingpong …`: the baseline Zenoh round trip, without armrt on the path.
    if std::env::args_os().nth(1).is_some_and(|a| a == "pingpong") {
        return pingpong::main(std::env::args_os().skip(1));
    }
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("armrt-link: error: {f}");
            ExitCode::from(f.code)
        }
    }
}

fn zenoh_config(args: &Args) -> Result<zenoh::Config, Failure> {
    let mut config = match &args.zenoh_config {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| Failure::bad_input(format!("--zenoh-config {}: {e}", path.display())))?,
        None => {
            let mut config = zenoh::Config::default();
            // Peers find each other by the endpoints given, not by multicast on whatever network is there.
            set(&mut config, "scouting/multicast/enabled", "false")?;
            config
        }
    };
    let list = |endpoints: &[String]| {
        let quoted: Vec<String> = endpoints.iter().map(|e| format!("{e:?}")).collect();
        format!("[{}]", quoted.join(","))
    };
    // Nothing listens unless asked: Zenoh's default would be a port on every interface.
    if !args.listen.is_empty() || args.zenoh_config.is_none() {
        set(&mut config, "listen/endpoints", &list(&args.listen))?;
    }
    if args.zenoh_config.is_none() || args.mode != Mode::Peer {
        set(&mut config, "mode", &format!("{:?}", args.mode.name()))?;
    }
    if args.mode == Mode::Client {
        // A client has no session without its router: wait for it, however late it starts.
        set(&mut config, "connect/timeout_ms", "-1")?;
    }
    if !args.connect.is_empty() {
        set(&mut config, "connect/endpoints", &list(&args.connect))?;
        // Any start order: a link started before the one it connects to keeps trying, once a second.
        set(&mut config, "connect/exit_on_failure", "false")?;
        set(
            &mut config,
            "connect/retry",
            "{ period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2 }",
        )?;
    }
    Ok(config)
}

fn set(config: &mut zenoh::Config, key: &str, value: &str) -> Result<(), Failure> {
    config
        .insert_json5(key, value)
        .map_err(|e| Failure::bad_input(format!("Zenoh config {key} = {value}: {e}")))
}

/// Where the other hosts are, and a poll interval the loop can keep.
fn check(args: &Args) -> Result<(), Failure> {
    if args.listen.is_empty() && args.connect.is_empty() && args.zenoh_config.is_none() {
        return Err(Failure::bad_input(
            "give --listen or --connect (or a --zenoh-config): the link must know where the other hosts are",
        ));
    }
    if !(args.poll_ms.is_finite() && args.poll_ms > 0.0 && args.poll_ms <= 1000.0) {
        return Err(Failure::bad_input(format!(
            "--poll-ms must be in (0, 1000], got {}",
            args.poll_ms
        )));
    }
    Ok(())
}

/// "run R, here: …; out: …; in: …": what this link carries each way.
fn say_routes(run: &str, here: &[Role], exports: &[&Route], imports: &[&Route]) {
    let names = |routes: &[&Route]| {
        routes
            .iter()
            .map(|r| r.topic)
            .collect::<Vec<_>>()
            .join(", ")
    };
    eprintln!(
        "armrt-link: run {run:?}, here: {}; out: {}; in: {}",
        here.iter().map(|r| r.name()).collect::<Vec<_>>().join(", "),
        if exports.is_empty() {
            "-".into()
        } else {
            names(exports)
        },
        if imports.is_empty() {
            "-".into()
        } else {
            names(imports)
        },
    );
}

fn run(args: &Args) -> Result<(), Failure> {
    check(args)?;
    let here = &args.here;
    let exports: Vec<&'static Route> = ROUTES.iter().filter(|r| r.exported(here)).collect();
    let imports: Vec<&'static Route> = ROUTES.iter().filter(|r| r.imported(here)).collect();
    if exports.is_empty() && imports.is_empty() {
        return Err(Failure::bad_input(
            "with every role on this host there is nothing to carry: a one-host run needs no link",
        ));
    }
    let config = zenoh_config(args)?;
    let run = args.run.run.clone();
    if let Some(cpu) = args.cpu {
        armrt::rt::pin_to_cpu(cpu)?;
    }
    let session = zenoh::open(config)
        .wait()
        .map_err(|e| Failure::transport(format!("cannot open the Zenoh session: {e}")))?;
    // After the session is open: until then (a client waiting for its router) a signal ends the process.
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .map_err(|e| Failure::transport(format!("cannot install the signal handler: {e}")))?;
    }

    say_routes(&run, here, &exports, &imports);
    let poll = Duration::from_secs_f64(args.poll_ms / 1000.0);
    let fifo = args.fifo;
    std::thread::scope(|scope| -> Result<(), Failure> {
        let outbound = {
            let (session, stop, run) = (&session, &stop, &run);
            let exports = exports.clone();
            scope.spawn(move || {
                ending_both(stop, || {
                    realtime(fifo)?;
                    let transport = Iceoryx2::open("link-out", run).map_err(Failure::open_ports)?;
                    let exporter = Exporter::open(&transport, session, run, &exports)?;
                    exporter.run(poll, stop)
                })
            })
        };
        let inbound = {
            let (session, stop, run) = (&session, &stop, &run);
            let imports = imports.clone();
            scope.spawn(move || {
                ending_both(stop, || {
                    let importer = Importer::open(session, run, &imports, Arc::clone(stop))?;
                    importer.run(stop)
                })
            })
        };
        let sent = join(outbound)?;
        let received = join(inbound)?;
        eprintln!("armrt-link: run {run:?}: {sent} samples sent, {received} received");
        Ok(())
    })?;
    // Undeclares everything so the other hosts see this link leave at once.
    session
        .close()
        .wait()
        .map_err(|e| Failure::transport(format!("closing the Zenoh session: {e}")))?;
    Ok(())
}

/// One direction's work: if it fails or panics, the other direction stops too (the link is no use half
/// open, and the other thread would otherwise run on while its sibling is joined).
fn ending_both(
    stop: &AtomicBool,
    work: impl FnOnce() -> Result<u64, Failure>,
) -> Result<u64, Failure> {
    struct StopOnExit<'a>(&'a AtomicBool, bool);
    impl Drop for StopOnExit<'_> {
        fn drop(&mut self) {
            if !self.1 {
                self.0.store(true, Ordering::Relaxed);
            }
        }
    }
    let mut guard = StopOnExit(stop, false);
    let result = work();
    guard.1 = result.is_ok();
    result
}

/// One direction's result (a panic is a transport failure).
fn join(handle: std::thread::ScopedJoinHandle<'_, Result<u64, Failure>>) -> Result<u64, Failure> {
    handle.join().unwrap_or_else(|_| {
        Err(Failure {
            code: exit::TRANSPORT,
            message: "a forwarding thread panicked".into(),
        })
    })
}

fn realtime(fifo: Option<i32>) -> Result<(), Failure> {
    match fifo {
        Some(priority) => armrt::rt::set_fifo_priority(priority),
        None => Ok(()),
    }
}
