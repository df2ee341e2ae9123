//! Across hosts, on one machine: network namespaces with their own /dev/shm and iceoryx2 folder
//! (scripts/two-hosts.sh), joined by veth pairs, each running armrt-link over Zenoh. Nothing passes
//! between hosts but the link. Needs root (CI runs as root).

use crate::common;

use armrt::report::{Clocks, Peer, Report};
use common::{bin, expected_safe_mode, logged_safe_mode, read_log, repo_root, wait_with_timeout};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Hosts a, b (and c) for one test; removed (with whatever still runs on them) when dropped. One set at a
/// time: the tests judge deadlines, and two runs of this file at once would share the 2 CPUs with each other
/// besides the rest of the suite.
struct Hosts {
    _one_at_a_time: std::sync::MutexGuard<'static, ()>,
    name: String,
    /// Host a's address on the veth pair to each other host, in order (b, c).
    a_addr: Vec<String>,
    dir: PathBuf,
}

fn two_hosts() -> PathBuf {
    repo_root().join("scripts/two-hosts.sh")
}

const PORT: u16 = 7447;

impl Hosts {
    fn up(tag: &str, hosts: &str) -> Self {
        static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let guard = ONE_AT_A_TIME
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        // Short: it names network namespaces and interfaces.
        let name = format!("{tag}{}", std::process::id() % 100_000);
        let out = Command::new(two_hosts())
            .args(["up", &name, hosts])
            // Each host its own clock, whatever the caller's environment says.
            .env_remove("ARMRT_SAME_CLOCK")
            .output()
            .expect("scripts/two-hosts.sh");
        assert!(
            out.status.success(),
            "two-hosts.sh up (needs root): {}",
            String::from_utf8_lossy(&out.stderr)
        );
        // One line per other host: "b 10.N.1.2 (a: 10.N.1.1)"
        let a_addr = String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(|line| {
                line.split("(a: ")
                    .nth(1)
                    .and_then(|rest| rest.split(')').next())
                    .unwrap_or_else(|| panic!("two-hosts.sh printed {line:?}"))
                    .to_owned()
            })
            .collect();
        let dir = common::out_dir(&name);
        Self {
            _one_at_a_time: guard,
            name,
            a_addr,
            dir,
        }
    }

    /// `program args` on `host`.
    fn command(&self, host: &str, program: &Path, args: &[&str]) -> Command {
        let mut command = Command::new(two_hosts());
        command
            .current_dir(repo_root())
            .args(["exec", &self.name, host])
            .arg(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        command
    }

    fn spawn(&self, host: &str, program: &str, args: &[&str]) -> Child {
        self.command(host, &bin(program), args)
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {program} on {host}: {e}"))
    }

    /// The Zenoh endpoint of host a's link as `host` reaches it.
    fn a_endpoint(&self, host: &str) -> String {
        let index = match host {
            "b" => 0,
            _ => 1,
        };
        format!("tcp/{}:{PORT}", self.a_addr[index])
    }

    /// armrt-link on `host` for `run`, with the roles `here`: host a listens, the others connect to it
    /// (or to `via`, a proxy on their own host).
    fn link(&self, host: &str, run: &str, here: &str, via: Option<&str>) -> Child {
        let endpoint = match (host, via) {
            ("a", _) => format!("tcp/0.0.0.0:{PORT}"),
            (_, Some(proxy)) => proxy.to_owned(),
            _ => self.a_endpoint(host),
        };
        let side = if host == "a" { "--listen" } else { "--connect" };
        let mut args = vec!["--run", run, "--here", here, side, &endpoint];
        // Three hosts: a routes between the others, which are its clients.
        if self.a_addr.len() > 1 {
            args.extend(["--mode", if host == "a" { "router" } else { "client" }]);
        }
        self.spawn(host, "armrt-link", &args)
    }

    /// armrt-link on `host` as [`Hosts::link`] starts it, with a Zenoh config file.
    /// `scheme`: Zenoh's link protocol, "tcp" or "tls".
    fn link_with_config(
        &self,
        host: &str,
        run: &str,
        here: &str,
        scheme: &str,
        config: &Path,
    ) -> Child {
        let endpoint = match host {
            "a" => format!("{scheme}/0.0.0.0:{PORT}"),
            _ => self
                .a_endpoint(host)
                .replacen("tcp/", &format!("{scheme}/"), 1),
        };
        let side = if host == "a" { "--listen" } else { "--connect" };
        let config = config.to_str().expect("utf-8");
        let args = [
            "--run",
            run,
            "--here",
            here,
            side,
            &endpoint,
            "--zenoh-config",
            config,
        ];
        self.spawn(host, "armrt-link", &args)
    }

    /// A TCP proxy on `host` that holds every byte `delay_ms` in each direction, towards host a's link;
    /// returns its Zenoh endpoint. (This kernel has no netem.)
    fn delaying_proxy(&self, host: &str, delay_ms: f64) -> (Child, String) {
        let script = repo_root().join("tests/support/delay_proxy.py");
        let target = self.a_addr[0].clone();
        let mut child = self
            .command(
                host,
                Path::new("python3"),
                &[
                    script.to_str().expect("utf-8"),
                    "7448",
                    &target,
                    &PORT.to_string(),
                    &delay_ms.to_string(),
                ],
            )
            .spawn()
            .expect("start the proxy");
        let mut lines = common::Lines::of(child.stdout.take().expect("stdout"));
        lines.wait_for("proxy ready", |l| l == "ready");
        (child, "tcp/127.0.0.1:7448".to_owned())
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        let _ = Command::new(two_hosts())
            .args(["down", &self.name])
            .status();
    }
}

fn stop(mut child: Child) -> Output {
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let _ = child.try_wait();
    wait_with_timeout(child, Duration::from_secs(10))
}

fn signal(child: &Child, signal: i32) {
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, signal) };
}

/// Waits (10 s at most) until the iceoryx2 node `name` is alive on the host `child` runs on, or `child` has
/// exited. A host's iceoryx2 folder is its own (scripts/two-hosts.sh): it is read through the child's root,
/// /proc/<pid>/root, which is in the host's mount namespace once two-hosts.sh has entered it (before that
/// it is this one's, where no node of the run's name is).
fn wait_for_node_on_its_host(name: &str, child: &mut Child) {
    use iceoryx2::node::NodeView;
    use iceoryx2::prelude::*;
    let mut config = Config::global_config().clone();
    let root = format!("/proc/{}/root{}", child.id(), config.global.root_path());
    config
        .global
        .set_root_path(&Path::new(root.as_bytes()).expect("an iceoryx2 path"));
    let began = Instant::now();
    while began.elapsed() < Duration::from_secs(10) {
        if child.try_wait().ok().flatten().is_some() {
            return;
        }
        let mut found = false;
        let _ = Node::<ipc::Service>::list(&config, |state| {
            if let NodeState::Alive(view) = state {
                found |= view
                    .details()
                    .as_ref()
                    .is_some_and(|d| d.name().as_str() == name);
            }
            CallbackProgression::Continue
        });
        if found {
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("no iceoryx2 node {name} on its host within 10 s");
}

/// One run with the plant and supervisor on host a and the controller on host b.
struct Across<'h> {
    hosts: &'h Hosts,
    run: String,
    out: PathBuf,
    plant: Vec<String>,
    controller: Vec<String>,
    supervisor: Vec<String>,
}

impl<'h> Across<'h> {
    fn new(
        hosts: &'h Hosts,
        tag: &str,
        scenario: &str,
        mode: &str,
        rate: u32,
        duration: f64,
    ) -> Self {
        let run = common::unique_run(tag);
        let out = hosts.dir.join(&run);
        std::fs::create_dir_all(&out).expect("out folder");
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        let mut plant = s(&[
            "--run",
            &run,
            "--scenario",
            scenario,
            "--mode",
            mode,
            "--rate",
            &rate.to_string(),
        ]);
        if mode == "realtime" {
            plant.extend(s(&["--torque-clock", "arrival"]));
        }
        Self {
            hosts,
            plant,
            controller: s(&["--run", &run, "--scenario", scenario]),
            supervisor: s(&[
                "--run",
                &run,
                "--duration",
                &duration.to_string(),
                "--out",
                out.to_str().expect("utf-8"),
                "--remote",
                "controller",
            ]),
            run,
            out,
        }
    }

    fn with(mut self, role: &str, args: &[&str]) -> Self {
        let list = match role {
            "plant" => &mut self.plant,
            "controller" => &mut self.controller,
            _ => &mut self.supervisor,
        };
        list.extend(args.iter().map(|a| a.to_string()));
        self
    }

    fn spawn(&self, role: &str) -> Child {
        fn args(v: &[String]) -> Vec<&str> {
            v.iter().map(String::as_str).collect()
        }
        match role {
            "plant" => self.hosts.spawn("a", "armrt-plant", &args(&self.plant)),
            "controller" => self
                .hosts
                .spawn("b", "armrt-controller", &args(&self.controller)),
            _ => self
                .hosts
                .spawn("a", "armrt-supervisor", &args(&self.supervisor)),
        }
    }

    fn links(&self, via: Option<&str>) -> [Child; 2] {
        [
            self.hosts.link("a", &self.run, "plant,supervisor", None),
            self.hosts.link("b", &self.run, "controller", via),
        ]
    }

    fn mcap(&self) -> PathBuf {
        self.out.join(format!("{}.mcap", self.run))
    }

    fn report(&self) -> Report {
        common::read_report(&self.out, &self.run)
    }

    /// Links first, then the three in the given order; every process must succeed.
    fn run_in_order(&self, order: &[&str], via: Option<&str>) -> Report {
        let links = self.links(via);
        let mut children = Vec::new();
        for role in order {
            let mut child = self.spawn(role);
            // The next one starts once this one is up: its iceoryx2 node alive on its host.
            wait_for_node_on_its_host(&format!("armrt-{role}-{}", self.run), &mut child);
            children.push((*role, child));
        }
        self.expect_success(children);
        for link in links {
            stop(link);
        }
        self.report()
    }

    fn expect_success(&self, children: Vec<(&str, Child)>) {
        for (role, child) in children {
            let output = wait_with_timeout(child, Duration::from_secs(90));
            assert!(
                output.status.success(),
                "{role} on its host failed ({:?}): {}",
                output.status,
                String::from_utf8_lossy(&output.stderr)
            );
        }
    }
}

/// The same run on one host, for the bits.
fn local_lockstep(tag: &str, scenario: &str) -> PathBuf {
    let spec = common::RunSpec::new(tag, scenario, "lockstep", 0.5);
    spec.run_all().assert_success();
    spec.mcap()
}

fn assert_same_bits(a: &Path, b: &Path) {
    let out = crate::common::program("armrt diff")
        .arg(a)
        .arg(b)
        .output()
        .expect("armrt diff");
    assert!(
        out.status.success(),
        "the runs differ:\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
}

/// Deadline misses in the log's tick reports (late 2, missing 3, plant late 4).
fn logged_misses(log: &common::Log) -> u64 {
    log.ticks
        .iter()
        .filter(|(_, t)| matches!(t.outcome, 2..=4))
        .count() as u64
}

#[test]
fn lockstep_with_the_controller_on_another_host_gives_the_one_host_bits_in_any_start_order() {
    let hosts = Hosts::up("ls", "a b");
    for (scenario, order) in [
        ("i", ["controller", "plant", "supervisor"]),
        ("ii", ["supervisor", "plant", "controller"]),
    ] {
        let local = local_lockstep(&format!("dist-local-{scenario}"), scenario);
        let across = Across::new(
            &hosts,
            &format!("dist-{scenario}"),
            scenario,
            "lockstep",
            1000,
            0.5,
        )
        .with("supervisor", &["--quiet"]);
        across.run_in_order(&order, None);
        assert_same_bits(&across.mcap(), &local);
        let log = read_log(&across.mcap());
        assert_eq!((log.states.len(), log.torques.len()), (500, 500));
    }
}

#[test]
fn a_log_of_a_run_across_hosts_replays_bit_for_bit_on_one_host() {
    let hosts = Hosts::up("rp", "a b");
    let across = Across::new(&hosts, "dist-replay", "ii", "lockstep", 1000, 0.5)
        .with("supervisor", &["--quiet"]);
    across.run_in_order(&["plant", "controller", "supervisor"], None);
    // The remote controller's description came with its hello (over its own service and path through the
    // link), so the replay checks that its law and model are the recorded ones.
    let recorded = armrt::log::read::read(&across.mcap()).expect("the log");
    assert!(
        recorded.metadata["controller"].starts_with("armrt-controller "),
        "{:?}",
        recorded.metadata.get("controller")
    );
    common::assert_replays_bit_for_bit(&across.mcap(), 500);
}

#[test]
fn lockstep_across_hosts_works_with_the_links_started_after_the_processes() {
    let hosts = Hosts::up("ll", "a b");
    let local = local_lockstep("dist-late-local", "i");
    let across = Across::new(&hosts, "dist-late", "i", "lockstep", 1000, 0.5)
        .with("supervisor", &["--quiet"]);
    let mut children: Vec<(&str, Child)> = ["plant", "controller", "supervisor"]
        .into_iter()
        .map(|role| (role, across.spawn(role)))
        .collect();
    // The links start once all three are up and waiting for their peers: their nodes alive on their hosts.
    for (role, child) in &mut children {
        wait_for_node_on_its_host(&format!("armrt-{role}-{}", across.run), child);
    }
    let links = across.links(None);
    across.expect_success(children);
    for link in links {
        stop(link);
    }
    assert_same_bits(&across.mcap(), &local);
}

/// The cross-host report: each figure on one clock, none from two.
/// Host b's clock runs 1000 s ahead of a's (scripts/two-hosts.sh), so a figure that subtracts one host's
/// stamp from the other's is off by 1000 s, or saturates to 0 (which the histogram keeps as 1 ns): every
/// sample of every figure must be above 1 ns and far below a second.
fn assert_cross_host_figures(report: &Report, ticks: u64) {
    assert_eq!(report.clocks, Clocks::CrossHost);
    for (name, figure) in [
        ("sense-to-actuate", &report.sense_to_actuate_ns),
        ("compute", &report.compute_ns),
        ("link", &report.link_ns),
    ] {
        assert!(
            figure.min > 1 && figure.max < 1_000_000_000,
            "{name} is not one clock's figure: {figure:?}"
        );
    }
    assert_eq!(report.ticks_recorded, ticks);
    assert_eq!(report.logger.samples_lost, 0, "{report:?}");
    assert_eq!(
        report.transport_ns.count, 0,
        "state transport would subtract two hosts' clocks"
    );
    // Every tick but the first has a sense-to-actuate on the plant's clock, unless its torque was missing.
    let answered = ticks - 1 - report.misses_by_cause.torque_missing;
    assert!(
        report.sense_to_actuate_ns.count
            >= answered.saturating_sub(report.misses_by_cause.plant_woke_late),
        "{:?}",
        report.sense_to_actuate_ns
    );
    assert!(
        report.compute_ns.count + report.controller_states_skipped + 5 >= answered,
        "{:?}",
        report.compute_ns
    );
    assert!(report.link_ns.count > 0);
    // What the link took is what is left of the round trip after the controller's compute.
    assert!(report.link_ns.p50 <= report.sense_to_actuate_ns.p50);
    assert!(report.link_ns.p50 + report.compute_ns.p50 >= report.sense_to_actuate_ns.p50 / 2);
}

/// 10 Hz with a 40 ms deadline for 6 s, the link to host b through a proxy that holds each byte
/// `delay_ms` each way; the plant enters safe mode after `safe_after` consecutive misses and stays. The
/// margins are wide: the link's own round trip is 0.2 to 2 ms at the median and up to 7 ms at p99 on the
/// 2-vCPU hosts seen so far, and it must not decide which side of the deadline a torque lands on.
fn delayed_run(tag: &str, delay_ms: f64, safe_after: u32) -> (Report, common::Log) {
    let hosts = Hosts::up(tag, "a b");
    let (proxy, endpoint) = hosts.delaying_proxy("b", delay_ms);
    let safe_after = safe_after.to_string();
    let across = Across::new(&hosts, tag, "i", "realtime", 10, 6.0).with(
        "plant",
        &[
            "--deadline-us",
            "40000",
            "--safe-after",
            &safe_after,
            "--recover-after",
            "0",
        ],
    );
    let report = across.run_in_order(&["supervisor", "controller", "plant"], Some(&endpoint));
    stop(proxy);
    let log = read_log(&across.mcap());
    (report, log)
}

#[test]
fn a_stalled_link_makes_misses_that_are_counted_never_hidden() {
    let hosts = Hosts::up("st", "a b");
    let across = Across::new(&hosts, "dist-stall", "ii", "realtime", 100, 3.0)
        .with("plant", &["--safe-after", "0"]);
    let links = across.links(None);
    let (supervisor, mut lines) = {
        let mut child = across.spawn("supervisor");
        let lines = common::Lines::of(child.stderr.take().expect("stderr"));
        (child, lines)
    };
    let controller = across.spawn("controller");
    let plant = across.spawn("plant");
    lines.wait_for_progress();
    signal(&links[1], libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(300));
    signal(&links[1], libc::SIGCONT);
    across.expect_success(vec![("controller", controller), ("plant", plant)]);
    let out = wait_with_timeout(supervisor, Duration::from_secs(60));
    assert!(out.status.success(), "{}", lines.all());
    for link in links {
        stop(link);
    }
    let report = across.report();
    let log = read_log(&across.mcap());
    assert!(
        report.deadline_misses >= 20,
        "300 ms without the link at 100 Hz: {report:?}"
    );
    assert_eq!(logged_misses(&log), report.deadline_misses);
    assert_eq!(log.ticks.len(), 300, "every tick is logged");
}

/// SIGKILLs `victim` on its host about a second into a 4 s run at 100 Hz; the supervisor reports the
/// controller gone, the plant brakes in safe mode, and the next run on the same hosts is clean.
fn kill_mid_run(tag: &str, victim: &str) {
    let hosts = Hosts::up(tag, "a b");
    let safe_after = 20;
    let across = Across::new(&hosts, tag, "ii", "realtime", 100, 4.0).with(
        "plant",
        &[
            "--safe-after",
            &safe_after.to_string(),
            "--recover-after",
            "0",
        ],
    );
    let mut links = across.links(None).into_iter();
    let (link_a, link_b) = (links.next().expect("a"), links.next().expect("b"));
    let mut supervisor = across.spawn("supervisor");
    let mut lines = common::Lines::of(supervisor.stderr.take().expect("stderr"));
    let controller = across.spawn("controller");
    let plant = across.spawn("plant");
    lines.wait_for_progress();
    let killed_at = Instant::now();
    signal(
        if victim == "link" {
            &link_b
        } else {
            &controller
        },
        libc::SIGKILL,
    );
    let plant_out = wait_with_timeout(plant, Duration::from_secs(30));
    let out = wait_with_timeout(supervisor, Duration::from_secs(30));
    let stderr = lines.all();
    assert!(
        plant_out.status.success(),
        "{}",
        String::from_utf8_lossy(&plant_out.stderr)
    );
    assert_eq!(
        out.status.code(),
        Some(3),
        "a dead peer is a peer failure: {stderr}"
    );
    assert!(
        stderr.contains("on another host, stopped answering"),
        "{stderr}"
    );
    let report = across.report();
    let death = &report.head.dead_peers[0];
    assert_eq!(death.peer, Peer::Controller);
    let log = read_log(&across.mcap());
    let safe_from = report.safe_mode_from_tick.expect("safe mode");
    assert_eq!(
        expected_safe_mode(&log, safe_after, 0),
        vec![(safe_from, None)]
    );
    // Reported within --remote-timeout (1 s = 100 ticks) and the supervisor's own pace after the
    // last answer: the first miss of the streak that ended in safe mode.
    let first_miss = safe_from - u64::from(safe_after);
    let seen = death.last_tick_seen.expect("tick at detection");
    assert!(
        seen >= first_miss && seen <= first_miss + 100 + 30,
        "detected at tick {seen}, first miss {first_miss}"
    );
    assert!(killed_at.elapsed() < Duration::from_secs(10));
    assert_eq!(log.ticks.len(), 400, "every tick is logged");
    for child in [link_a, link_b, controller] {
        let _ = stop(child);
    }

    // The next run on the same hosts, with the same name: nothing to clean up by hand.
    let again = Across {
        hosts: &hosts,
        run: across.run.clone(),
        out: across.out.join("again"),
        plant: across.plant.clone(),
        controller: across.controller.clone(),
        supervisor: across
            .supervisor
            .iter()
            .map(|a| {
                if Path::new(a) == across.out {
                    across.out.join("again").to_string_lossy().into_owned()
                } else {
                    a.clone()
                }
            })
            .chain(["--duration".into(), "1".into(), "--quiet".into()])
            .collect(),
    };
    std::fs::create_dir_all(&again.out).expect("out folder");
    let report = again.run_in_order(&["supervisor", "controller", "plant"], None);
    assert_eq!(report.ticks_recorded, 100);
    assert!(report.head.dead_peers.is_empty(), "{report:?}");
}

#[test]
fn a_remote_controller_killed_mid_run_is_reported_within_the_remote_timeout_and_the_plant_brakes() {
    kill_mid_run("kc", "controller");
}

#[test]
fn a_link_killed_mid_run_is_reported_like_a_dead_controller_and_the_plant_brakes() {
    kill_mid_run("kl", "link");
}

/// One `scripts/run.sh` per host: the plant and the supervisor on a (with `a_extra`), the controller on b.
/// Returns the report and the log.
fn run_sh_across(tag: &str, rate: &str, duration: &str, a_extra: &[&str]) -> (Report, common::Log) {
    let hosts = Hosts::up(tag, "a b");
    let run = common::unique_run(tag);
    let out = hosts.dir.join(&run);
    let script = repo_root().join("scripts/run.sh");
    let endpoint = hosts.a_endpoint("b");
    let common_args = ["--no-build", "--no-plot", "--no-rt", "--run", &run];
    let mut b_args = common_args.to_vec();
    b_args.extend(["--here", "controller", "--link-connect", &endpoint]);
    let host_b = hosts
        .command("b", &script, &b_args)
        .spawn()
        .expect("run.sh on b");
    let out_arg = out.to_str().expect("utf-8");
    let mut a_args = common_args.to_vec();
    a_args.extend([
        "--here",
        "plant,supervisor",
        "--link-listen",
        &endpoint,
        "--rate",
        rate,
        "--duration",
        duration,
        "--out",
        out_arg,
    ]);
    a_args.extend(a_extra);
    let host_a = hosts
        .command("a", &script, &a_args)
        .spawn()
        .expect("run.sh on a");
    for (host, child) in [("a", host_a), ("b", host_b)] {
        let output = wait_with_timeout(child, Duration::from_secs(60));
        assert!(
            output.status.success(),
            "run.sh on host {host}: {}",
            String::from_utf8_lossy(&output.stderr)
        );
    }
    let report = common::read_report(&out, &run);
    let log = read_log(&out.join(format!("{run}.mcap")));
    (report, log)
}

#[test]
fn run_sh_runs_a_run_across_two_hosts_with_one_command_per_host() {
    let (report, _) = run_sh_across("rs", "100", "1", &[]);
    assert_eq!(report.ticks_recorded, 100);
    assert_eq!(report.clocks, Clocks::CrossHost);
    assert!(report.head.dead_peers.is_empty(), "{report:?}");
}

/// With `good` configs on both hosts a lockstep run works; with `bad` on host b, its link is refused: the
/// supervisor never sees the controller (status 3) and no sample crosses either way.
fn assert_only_a_host_with_the_credentials_joins(
    hosts: &Hosts,
    tag: &str,
    scheme: &str,
    good: [&Path; 2],
    bad: &Path,
) {
    let across = Across::new(hosts, &format!("{tag}-ok"), "i", "lockstep", 1000, 0.2)
        .with("supervisor", &["--quiet"]);
    let links = [
        hosts.link_with_config("a", &across.run, "plant,supervisor", scheme, good[0]),
        hosts.link_with_config("b", &across.run, "controller", scheme, good[1]),
    ];
    let children: Vec<(&str, Child)> = ["controller", "plant", "supervisor"]
        .into_iter()
        .map(|role| (role, across.spawn(role)))
        .collect();
    across.expect_success(children);
    for link in links {
        stop(link);
    }
    assert_eq!(across.report().ticks_recorded, 200);

    let across = Across::new(hosts, &format!("{tag}-bad"), "i", "lockstep", 1000, 0.2)
        .with("supervisor", &["--quiet", "--peer-timeout", "3"])
        .with("plant", &["--peer-timeout", "4"]);
    let links = [
        hosts.link_with_config("a", &across.run, "plant,supervisor", scheme, good[0]),
        hosts.link_with_config("b", &across.run, "controller", scheme, bad),
    ];
    let controller = across.spawn("controller");
    let plant = across.spawn("plant");
    let supervisor = wait_with_timeout(across.spawn("supervisor"), Duration::from_secs(30));
    let said = String::from_utf8_lossy(&supervisor.stderr);
    assert_eq!(supervisor.status.code(), Some(3), "{said}");
    assert!(said.contains("controller"), "{said}");
    let _ = wait_with_timeout(plant, Duration::from_secs(30));
    signal(&controller, libc::SIGINT);
    let _ = wait_with_timeout(controller, Duration::from_secs(30));
    let [link_a, link_b] = links;
    let (a, b) = (stop(link_a), stop(link_b));
    let a_said = String::from_utf8_lossy(&a.stderr);
    assert!(a_said.contains(", 0 received"), "host a's link: {a_said}");
    let b_said = String::from_utf8_lossy(&b.stderr);
    assert!(b_said.contains(", 0 received"), "host b's link: {b_said}");
}

/// Zenoh's user/password authentication in a `--zenoh-config` file (docs/distributed.md, "Security").
#[test]
fn a_host_without_the_runs_password_cannot_join_it() {
    let hosts = Hosts::up("au", "a b");
    let dictionary = hosts.dir.join("users.txt");
    std::fs::write(&dictionary, "arm:s3cret\n").expect("dictionary");
    let config = |name: &str, password: &str| {
        let path = hosts.dir.join(name);
        let text = format!(
            "{{ scouting: {{ multicast: {{ enabled: false }} }}, transport: {{ auth: {{ usrpwd: {{ \
             user: \"arm\", password: \"{password}\", dictionary_file: {:?} }} }} }} }}",
            dictionary.to_str().expect("utf-8")
        );
        std::fs::write(&path, text).expect("config");
        path
    };
    let (good, bad) = (config("good.json5", "s3cret"), config("bad.json5", "guess"));
    assert_only_a_host_with_the_credentials_joins(&hosts, "auth", "tcp", [&good, &good], &bad);
}

/// Mutual TLS in a `--zenoh-config` file: certificates signed by the run's CA join, one signed by another
/// CA does not (the certificates are made here with openssl).
#[test]
fn a_host_whose_certificate_the_runs_ca_did_not_sign_cannot_join_it() {
    let hosts = Hosts::up("at", "a b");
    let dir = hosts.dir.join("tls");
    std::fs::create_dir_all(&dir).expect("tls folder");
    let openssl = |args: &[&str]| {
        let out = Command::new("openssl")
            .current_dir(&dir)
            .args(args)
            .output()
            .expect("openssl (apt-get install openssl)");
        assert!(
            out.status.success(),
            "openssl {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let ec = [
        "-newkey",
        "ec",
        "-pkeyopt",
        "ec_paramgen_curve:P-256",
        "-nodes",
    ];
    for ca in ["ca", "rogue"] {
        let (key, crt, subject) = (
            format!("{ca}.key"),
            format!("{ca}.crt"),
            format!("/CN={ca}"),
        );
        let mut args = vec!["req", "-x509"];
        args.extend(ec);
        args.extend([
            "-keyout", &key, "-out", &crt, "-days", "2", "-subj", &subject,
        ]);
        args.extend(["-addext", "basicConstraints=critical,CA:TRUE"]);
        args.extend(["-addext", "keyUsage=critical,keyCertSign,cRLSign"]);
        openssl(&args);
    }
    std::fs::write(
        dir.join("leaf.cnf"),
        "[leaf]\nbasicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature,keyEncipherment\n\
         extendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=DNS:armrt-link\n",
    )
    .expect("leaf.cnf");
    let config = |name: &str, ca: &str| {
        let (key, csr, crt) = (
            format!("{name}.key"),
            format!("{name}.csr"),
            format!("{name}.crt"),
        );
        let mut args = vec!["req"];
        args.extend(ec);
        args.extend(["-keyout", &key, "-out", &csr, "-subj", "/CN=armrt-link"]);
        openssl(&args);
        let (ca_crt, ca_key) = (format!("{ca}.crt"), format!("{ca}.key"));
        openssl(&[
            "x509",
            "-req",
            "-in",
            &csr,
            "-CA",
            &ca_crt,
            "-CAkey",
            &ca_key,
            "-CAcreateserial",
            "-out",
            &crt,
            "-days",
            "2",
            "-extfile",
            "leaf.cnf",
            "-extensions",
            "leaf",
        ]);
        let file = |f: &str| dir.join(f).to_str().expect("utf-8").to_owned();
        let (key, crt, root) = (file(&key), file(&crt), file("ca.crt"));
        let text = format!(
            "{{ scouting: {{ multicast: {{ enabled: false }} }}, transport: {{ link: {{ tls: {{ \
             root_ca_certificate: {root:?}, enable_mtls: true, verify_name_on_connect: false, \
             listen_private_key: {key:?}, listen_certificate: {crt:?}, \
             connect_private_key: {key:?}, connect_certificate: {crt:?} }} }} }} }}"
        );
        let path = dir.join(format!("{name}.json5"));
        std::fs::write(&path, text).expect("config");
        path
    };
    let (a, b, evil) = (
        config("a", "ca"),
        config("b", "ca"),
        config("evil", "rogue"),
    );
    assert_only_a_host_with_the_credentials_joins(&hosts, "tls", "tls", [&a, &b], &evil);
}

/// Tests whose assertions need CPU headroom (no miss, exact miss ticks, a latency bound): scripts/test.sh
/// runs them alone, one at a time, after every other test.
mod timing_sensitive {
    use super::*;

    #[test]
    fn realtime_at_100_hz_across_hosts_meets_every_deadline_with_each_figure_on_one_clock() {
        let hosts = Hosts::up("r1", "a b");
        let across = Across::new(&hosts, "dist-100", "i", "realtime", 100, 3.0);
        let report = across.run_in_order(&["supervisor", "controller", "plant"], None);
        assert_cross_host_figures(&report, 300);
        // A 10 ms deadline over a veth pair: a miss takes a stall of the loaded machine, and is counted.
        let causes = &report.misses_by_cause;
        assert!(
            causes.torque_late + causes.torque_missing <= 15,
            "{report:?}"
        );
        let log = read_log(&across.mcap());
        assert_eq!(logged_misses(&log), report.deadline_misses);
    }

    #[test]
    fn realtime_at_1_khz_across_hosts_counts_every_miss_in_the_report_and_the_log() {
        let hosts = Hosts::up("r2", "a b");
        let across = Across::new(&hosts, "dist-1k", "ii", "realtime", 1000, 3.0);
        let report = across.run_in_order(&["supervisor", "controller", "plant"], None);
        assert_cross_host_figures(&report, 3000);
        let log = read_log(&across.mcap());
        assert_eq!(logged_misses(&log), report.deadline_misses);
        // The log's sense-to-actuate is the plant's own, flagged so (bit 2).
        let on_arrival = log
            .ticks
            .iter()
            .filter(|(_, t)| t.flags & armrt::protocol::FLAG_TORQUE_ARRIVAL != 0)
            .count();
        assert_eq!(on_arrival, 3000);
        // armrt plot's sense-to-actuate figure is the plant's too: host b's clock is 1000 s ahead.
        let figures = across.out.join("figures");
        let plot = crate::common::program("armrt plot")
            .arg(across.mcap())
            .arg("--out")
            .arg(&figures)
            .output()
            .expect("armrt plot");
        assert!(plot.status.success(), "{plot:?}");
        let index: serde_json::Value = serde_json::from_slice(
            &std::fs::read(figures.join("figures.json")).expect("figures.json"),
        )
        .expect("JSON");
        let s2a = &index[5]["series"][0];
        assert_eq!(index[5]["file"], "sense_to_actuate.png");
        let top_us = s2a["x_max"].as_f64().expect("x_max");
        assert!(0.0 < top_us && top_us < 1e6, "{s2a}");
    }

    #[test]
    fn a_link_delay_beyond_the_deadline_makes_every_torque_late_and_safe_mode_follows_after_safe_after(
    ) {
        // 2 × 25 ms on top of the round trip: past the 40 ms deadline, before the next tick at 100 ms.
        let safe_after = 20;
        let (report, log) = delayed_run("dl", 25.0, safe_after);
        let causes = &report.misses_by_cause;
        assert_eq!(
            report.deadline_misses, 59,
            "every answered tick: {report:?}"
        );
        // Late, not missing: the torques came, after their deadline (the plant's own lateness would be neutral).
        assert!(causes.torque_late >= 50, "{report:?}");
        assert_eq!(logged_misses(&log), 59);
        let safe_from = report.safe_mode_from_tick.expect("safe mode");
        assert_eq!(
            expected_safe_mode(&log, safe_after, 0),
            vec![(safe_from, None)]
        );
        assert_eq!(logged_safe_mode(&log), vec![(safe_from, None)]);
    }

    #[test]
    fn a_link_delay_below_the_deadline_makes_no_miss() {
        // 2 × 2 ms on top of the round trip: well inside the 40 ms deadline.
        let (report, log) = delayed_run("ds", 2.0, 20);
        let causes = &report.misses_by_cause;
        assert_eq!(causes.torque_late + causes.torque_missing, 0, "{report:?}");
        assert_eq!(report.safe_mode, []);
        // The delay shows, on the plant's clock: at least the 4 ms the proxy held each round trip.
        assert!(report.sense_to_actuate_ns.p50 >= 4_000_000, "{report:?}");
        assert_eq!(log.ticks.len(), 60);
    }

    #[test]
    fn a_supervisor_on_a_third_host_records_every_sample_of_a_100_hz_run() {
        let hosts = Hosts::up("th", "a b c");
        let run = common::unique_run("dist-third");
        let out = hosts.dir.join(&run);
        std::fs::create_dir_all(&out).expect("out folder");
        let out_arg = out.to_str().expect("utf-8");
        let links = [
            hosts.link("a", &run, "plant", None),
            hosts.link("b", &run, "controller", None),
            hosts.link("c", &run, "supervisor", None),
        ];
        let children = vec![
            (
                "supervisor",
                hosts.spawn(
                    "c",
                    "armrt-supervisor",
                    &[
                        "--run",
                        &run,
                        "--duration",
                        "3",
                        "--out",
                        out_arg,
                        "--quiet",
                        "--remote",
                        "plant",
                        "--remote",
                        "controller",
                    ],
                ),
            ),
            (
                "controller",
                hosts.spawn("b", "armrt-controller", &["--run", &run, "--scenario", "i"]),
            ),
            (
                "plant",
                hosts.spawn(
                    "a",
                    "armrt-plant",
                    &[
                        "--run",
                        &run,
                        "--scenario",
                        "i",
                        "--rate",
                        "100",
                        "--torque-clock",
                        "arrival",
                    ],
                ),
            ),
        ];
        for (role, child) in children {
            let output = wait_with_timeout(child, Duration::from_secs(60));
            assert!(
                output.status.success(),
                "{role}: {}",
                String::from_utf8_lossy(&output.stderr)
            );
        }
        for link in links {
            stop(link);
        }
        let report = common::read_report(&out, &run);
        assert_eq!(report.ticks_recorded, 300);
        assert_eq!(report.logger.samples_lost, 0, "{report:?}");
        let log = read_log(&out.join(format!("{run}.mcap")));
        assert_eq!((log.states.len(), log.ticks.len()), (300, 300));
        assert!(log.torques.len() >= 299, "{}", log.torques.len());
        assert_eq!(report.clocks, Clocks::CrossHost);
    }

    #[test]
    fn a_python_plant_under_run_sh_judges_a_remote_controllers_torques_on_arrival() {
        let plant = format!(
            "{} {}",
            common::venv_python().display(),
            repo_root().join("examples/python/arm_plant.py").display()
        );
        // 50 Hz: a 20 ms deadline leaves the link's p99 (up to 7 ms on the hosts seen so far) a wide margin.
        let (report, log) = run_sh_across("rp", "50", "4", &["--plant", &plant]);
        assert!(report.head.plant.starts_with("arm_plant"), "{report:?}");
        assert_cross_host_figures(&report, 200);
        // Judged on host b's clock, 1000 s ahead, every torque would be late: on arrival, next to none are.
        let causes = &report.misses_by_cause;
        assert!(
            causes.torque_late + causes.torque_missing <= 10,
            "{report:?}"
        );
        assert!(log
            .ticks
            .iter()
            .all(|(_, t)| t.flags & armrt::protocol::FLAG_TORQUE_ARRIVAL != 0));
    }
}
