//! Across hosts, on one machine: two network namespaces with their own /dev/shm and iceoryx2 folder
//! (scripts/two-hosts.sh), joined by a veth pair, each running iceoryx2's link tunnel over Zenoh
//! (scripts/setup-link.sh installs it). The plant and the supervisor are on host a, the controller on b;
//! nothing passes between them but the link. Needs root (CI runs as root).

mod common;

use common::{bin, repo_root, wait_with_timeout};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// Two hosts for one test; removed (with whatever still runs on them) when dropped.
struct Hosts {
    name: String,
    /// Host a's address on the veth pair.
    a_addr: String,
    dir: PathBuf,
}

fn two_hosts() -> PathBuf {
    repo_root().join("scripts/two-hosts.sh")
}

impl Hosts {
    fn up(tag: &str) -> Self {
        // Short: it names network namespaces and interfaces.
        let name = format!("{tag}{}", std::process::id() % 100_000);
        let out = Command::new(two_hosts())
            .args(["up", &name])
            .output()
            .expect("scripts/two-hosts.sh");
        assert!(
            out.status.success(),
            "two-hosts.sh up (needs root): {}",
            String::from_utf8_lossy(&out.stderr)
        );
        // "b 10.N.1.2 (a: 10.N.1.1)"
        let line = String::from_utf8_lossy(&out.stdout).into_owned();
        let a_addr = line
            .split("(a: ")
            .nth(1)
            .and_then(|rest| rest.split(')').next())
            .unwrap_or_else(|| panic!("two-hosts.sh printed {line:?}"))
            .to_owned();
        let dir = common::out_dir(&name);
        Self { name, a_addr, dir }
    }

    /// `program args` on `host`, in `cwd`.
    fn command(&self, host: &str, cwd: &Path, program: &Path, args: &[&str]) -> Command {
        let mut command = Command::new(two_hosts());
        command
            .current_dir(cwd)
            .args(["exec", &self.name, host])
            .arg(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        command
    }

    /// The link tunnel on `host`, carrying only this run's services. Its folder holds the iceoryx2 config
    /// it mirrors remote services with (large enough for every armrt topic, so any start order works) and
    /// its Zenoh config (a listens, b connects).
    fn tunnel(&self, host: &str, run: &str) -> Child {
        let dir = self.dir.join(format!("link-{host}"));
        std::fs::create_dir_all(dir.join("config")).expect("link folder");
        std::fs::copy(
            repo_root().join("scripts/link/iceoryx2.toml"),
            dir.join("config/iceoryx2.toml"),
        )
        .expect("scripts/link/iceoryx2.toml");
        let endpoint = format!("tcp/{}:7447", self.a_addr);
        let zenoh = match host {
            "a" => format!(
                r#"{{ mode: "peer", listen: {{ endpoints: ["{endpoint}"] }}, scouting: {{ multicast: {{ enabled: false }} }} }}"#
            ),
            _ => format!(
                r#"{{ mode: "peer", connect: {{ endpoints: ["{endpoint}"] }}, scouting: {{ multicast: {{ enabled: false }} }} }}"#
            ),
        };
        std::fs::write(dir.join("zenoh.json5"), zenoh).expect("zenoh config");
        let link = repo_root().join("target/iox2-link/bin/iox2-link-tunnel-zenoh");
        assert!(
            link.exists(),
            "{} is missing: run scripts/setup-link.sh (scripts/test.sh does)",
            link.display()
        );
        let services = format!("armrt/{run}/*");
        let state_ready = format!("armrt/{run}/state-ready");
        let torque_ready = format!("armrt/{run}/torque-ready");
        self.command(
            host,
            &dir,
            &link,
            &[
                "-z",
                "zenoh.json5",
                "--allow",
                &services,
                "--poll",
                "1",
                "--reactive",
                "--listener",
                &state_ready,
                "--listener",
                &torque_ready,
            ],
        )
        .spawn()
        .expect("start the link tunnel")
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        let _ = Command::new(two_hosts())
            .args(["down", &self.name])
            .status();
    }
}

/// A lockstep run of scenario (i), the controller on host b, started in `order`; returns its log.
fn lockstep_across(hosts: &Hosts, run: &str, order: &[&str]) -> PathBuf {
    let out = hosts.dir.join("runs");
    std::fs::create_dir_all(&out).expect("runs folder");
    let out_arg = out.to_str().expect("utf-8");
    let here = repo_root();
    let mut tunnels = [hosts.tunnel("a", run), hosts.tunnel("b", run)];
    let mut children = Vec::new();
    for role in order {
        let child = match *role {
            "plant" => hosts.command(
                "a",
                &here,
                &bin("armrt-plant"),
                &["--run", run, "--scenario", "i", "--mode", "lockstep"],
            ),
            "controller" => hosts.command(
                "b",
                &here,
                &bin("armrt-controller"),
                &["--run", run, "--scenario", "i"],
            ),
            _ => hosts.command(
                "a",
                &here,
                &bin("armrt-supervisor"),
                &[
                    "--run",
                    run,
                    "--duration",
                    "0.2",
                    "--out",
                    out_arg,
                    "--quiet",
                    "--remote",
                    "controller",
                    // The bits are the point here, not how soon a silent peer is noticed.
                    "--remote-timeout",
                    "5",
                    "--peer-timeout",
                    "30",
                ],
            ),
        }
        .spawn()
        .expect("spawn");
        children.push((*role, child));
        std::thread::sleep(Duration::from_millis(300));
    }
    for (role, child) in children {
        let output = wait_with_timeout(child, Duration::from_secs(90));
        assert!(
            output.status.success(),
            "{role} on its host failed: {}",
            String::from_utf8_lossy(&output.stderr)
        );
    }
    for tunnel in &mut tunnels {
        let _ = tunnel.kill();
        let _ = tunnel.wait();
    }
    out.join(format!("{run}.mcap"))
}

/// The same run on one host, for the bits.
fn local_lockstep(tag: &str) -> PathBuf {
    let spec = common::RunSpec::new(tag, "i", "lockstep", 0.2);
    spec.run_all().assert_success();
    spec.mcap()
}

fn assert_same_bits(a: &Path, b: &Path) {
    let out = Command::new(bin("armrt-diff"))
        .arg(a)
        .arg(b)
        .output()
        .expect("armrt-diff");
    assert!(
        out.status.success(),
        "the runs differ:\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
}

#[test]
fn lockstep_with_the_controller_on_another_host_gives_the_one_host_bits_in_any_start_order() {
    let hosts = Hosts::up("ls");
    let local = local_lockstep("dist-local");
    let first = lockstep_across(&hosts, "dist-1", &["controller", "plant", "supervisor"]);
    assert_same_bits(&first, &local);
    let second = lockstep_across(&hosts, "dist-2", &["supervisor", "plant", "controller"]);
    assert_same_bits(&second, &local);
    let log = common::read_log(&second);
    assert_eq!(log.states.len(), 200);
    assert_eq!(log.torques.len(), 200);
}
