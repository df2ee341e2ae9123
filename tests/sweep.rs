//! Sweeps (docs/robustness.md, "Sweeps"): `python -m armrt.sweep` over armrt sim. A table row is the score of a
//! lockstep run; run in-process, as processes, or from its reproduce command, it has the same bits.

use crate::common::{bin, bin_dir, out_dir, repo_root, unique_run, venv_python};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// `python -m armrt.sweep FILE --out OUT ARGS`, with this build's armrt sim and run.sh's binaries.
fn sweep(file: &Path, out: &Path, args: &[&str]) -> Command {
    let mut command = Command::new(venv_python());
    command
        .current_dir(repo_root())
        .args(["-m", "armrt.sweep"])
        .arg(file)
        .arg("--out")
        .arg(out)
        .arg("--armrt")
        .arg(bin("armrt"))
        .args(args)
        .env(
            "CARGO_TARGET_DIR",
            bin_dir().parent().expect("target folder"),
        );
    command
}

fn ran(mut command: Command) -> Output {
    let output = command.output().expect("run the sweep");
    assert!(
        output.status.success(),
        "the sweep failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    output
}

/// A sweep file named after its test, in its own folder.
fn sweep_file(tag: &str, body: &str) -> (PathBuf, PathBuf, String) {
    let name = unique_run(tag);
    let dir = out_dir(&name);
    let file = dir.join("sweep.toml");
    std::fs::write(&file, format!("name = \"{name}\"\n{body}")).expect("write the sweep file");
    (file, dir, name)
}

fn table(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(format!("{name}.csv"))).expect("read the table")
}

/// The rows of a table as (header → value) maps, read by Python's csv module.
fn rows(csv: &str) -> Vec<std::collections::BTreeMap<String, String>> {
    let mut python = Command::new(venv_python())
        .args([
            "-c",
            "import csv, json, sys; print(json.dumps(list(csv.DictReader(sys.stdin))))",
        ])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("start python");
    std::io::Write::write_all(&mut python.stdin.take().expect("stdin"), csv.as_bytes())
        .expect("write the table");
    let output = python.wait_with_output().expect("python");
    assert!(output.status.success(), "the table is CSV");
    serde_json::from_slice(&output.stdout).expect("rows")
}

/// 64 points: payload × miss rate × seed, two seconds each.
const SIXTY_FOUR: &str = "duration = 2\n[grid]\npayload = {from = 0.0, to = 0.5, steps = 4}\n\
                          miss_rate = {from = 0.0, to = 0.1, steps = 4}\nmiss_seed = [1, 2, 3, 4]\n";

#[test]
fn a_sweeps_rows_are_the_scores_of_their_reproduce_commands_run_as_processes() {
    let (file, dir, name) = sweep_file("sweep-repro", SIXTY_FOUR);
    ran(sweep(&file, &dir, &[]));
    let rows = rows(&table(&dir, &name));
    assert_eq!(rows.len(), 64);
    assert!(rows.iter().all(|r| r["error"].is_empty()));
    // Four rows spread over the table, each run as a normal lockstep run from its command.
    for row in [&rows[0], &rows[21], &rows[42], &rows[63]] {
        let logs = dir.join(format!("repro-{}", row["index"]));
        let command = format!("{} --no-build --out {}", row["command"], logs.display());
        let run = Command::new("bash")
            .current_dir(repo_root())
            .args(["-c", &command])
            .env("CARGO_TARGET_DIR", bin_dir().parent().expect("target"))
            .output()
            .expect("run the reproduce command");
        assert!(
            run.status.success(),
            "{command}: {}",
            String::from_utf8_lossy(&run.stderr)
        );
        let log = std::fs::read_dir(&logs)
            .expect("logs")
            .filter_map(|e| e.ok().map(|e| e.path()))
            .find(|p| p.extension().is_some_and(|x| x == "mcap"))
            .expect("the run's log");
        let score = crate::common::program("armrt sim")
            .arg("score")
            .arg(&log)
            .output()
            .expect("armrt sim score");
        let line: serde_json::Value = serde_json::from_slice(&score.stdout).expect("a score line");
        let scored = &line["score"];
        for metric in [
            "rms_error",
            "max_error",
            "final_error",
            "overshoot_pct",
            "peak_tau",
        ] {
            let logged = scored[metric].as_f64().expect(metric);
            let tabled: f64 = row[metric].parse().expect(metric);
            assert_eq!(
                logged.to_bits(),
                tabled.to_bits(),
                "row {} {metric}",
                row["index"]
            );
        }
        for metric in ["ticks", "misses", "safe_mode_ticks"] {
            assert_eq!(
                scored[metric].to_string(),
                row[metric],
                "row {} {metric}",
                row["index"]
            );
        }
        let settled = scored["settling_time"].as_f64().map(f64::to_bits);
        let tabled = (!row["settling_time"].is_empty()).then(|| {
            row["settling_time"]
                .parse::<f64>()
                .expect("settling time")
                .to_bits()
        });
        assert_eq!(settled, tabled, "row {} settling_time", row["index"]);
    }
    // The misses do something: more of them, fewer on-time torques.
    assert!(rows.iter().any(|r| r["misses"] != "0"));
}

#[test]
fn a_sweep_run_as_processes_gives_the_table_of_the_in_process_sweep() {
    let body = "duration = 1\n[grid]\npayload = [0.0, 0.4]\nmiss_rate = [0.0, 0.08]\nmiss_kind = [\"missing\", \"late\"]\nfallback = [\"hold\", \"zero\"]\n";
    let (file, dir, name) = sweep_file("sweep-procs", body);
    ran(sweep(&file, &dir.join("in-process"), &[]));
    ran(sweep(
        &file,
        &dir.join("processes"),
        &["--processes", "--jobs", "2"],
    ));
    let in_process = table(&dir.join("in-process"), &name);
    assert_eq!(rows(&in_process).len(), 16);
    assert_eq!(in_process, table(&dir.join("processes"), &name));
}

#[test]
fn a_sweep_started_again_runs_only_the_points_it_has_no_row_for() {
    let (file, dir, name) = sweep_file("sweep-resume", SIXTY_FOUR);
    ran(sweep(&file, &dir, &["--quiet"]));
    let whole = table(&dir, &name);
    // As if stopped: 20 rows kept, the next one cut mid-line.
    let store = dir.join("rows.jsonl");
    let kept: Vec<String> = std::fs::read_to_string(&store)
        .expect("rows")
        .lines()
        .take(21)
        .map(String::from)
        .collect();
    let cut = &kept[20][..kept[20].len() / 2];
    std::fs::write(&store, format!("{}\n{cut}", kept[..20].join("\n"))).expect("cut the rows");
    let again = ran(sweep(&file, &dir, &[]));
    let said = String::from_utf8_lossy(&again.stderr);
    assert!(
        said.contains("20 rows from an earlier start kept, 44 points to run"),
        "{said}"
    );
    assert_eq!(table(&dir, &name), whole);
}

#[test]
fn an_interrupted_sweep_keeps_every_finished_row() {
    let body = "duration = 200\n[grid]\npayload = {from = 0.0, to = 0.5, steps = 6}\nmiss_rate = [0.0, 0.05]\n";
    let (file, dir, name) = sweep_file("sweep-sigint", body);
    let mut command = sweep(&file, &dir, &["--jobs", "1", "--batch", "1", "--quiet"]);
    std::os::unix::process::CommandExt::process_group(&mut command, 0);
    let mut child = command.spawn().expect("start the sweep");
    let store = dir.join("rows.jsonl");
    let began = std::time::Instant::now();
    while std::fs::read_to_string(&store).map_or(0, |s| s.lines().count()) < 2 {
        assert!(began.elapsed().as_secs() < 60, "no row within a minute");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    // SIGINT to the sweep and its armrt sim, as Ctrl-C in a terminal gives it.
    let group = child.id() as i32;
    unsafe { libc::kill(-group, libc::SIGINT) };
    let status = child.wait().expect("wait");
    let kept = std::fs::read_to_string(&store).expect("rows");
    let parsed: Vec<serde_json::Value> = kept
        .lines()
        .map(|l| serde_json::from_str(l).expect("every kept line is a whole row"))
        .collect();
    assert!(!parsed.is_empty());
    if parsed.len() < 12 {
        assert_eq!(status.code(), Some(130), "an interrupted sweep exits 130");
    }
    let again = ran(sweep(&file, &dir, &[]));
    let said = String::from_utf8_lossy(&again.stderr);
    if parsed.len() < 12 {
        assert!(
            said.contains(&format!("{} rows from an earlier start kept", parsed.len())),
            "{said}"
        );
    }
    let fresh = dir.join("fresh");
    ran(sweep(&file, &fresh, &["--quiet"]));
    assert_eq!(table(&dir, &name), table(&fresh, &name));
}

#[test]
fn a_seeded_random_sweep_draws_the_same_points_and_another_seed_others() {
    let body = |seed: u32| {
        format!(
            "duration = 0.5\n[random]\npoints = 12\nseed = {seed}\npayload = {{min = 0.0, max = 0.5}}\n\
             zeta = [0.75, 0.9, 1.0]\nmiss_rate = {{min = 0.0, max = 0.1}}\n"
        )
    };
    let (file, dir, name) = sweep_file("sweep-random", &body(5));
    ran(sweep(&file, &dir.join("a"), &["--quiet"]));
    ran(sweep(&file, &dir.join("b"), &["--quiet"]));
    assert_eq!(table(&dir.join("a"), &name), table(&dir.join("b"), &name));
    std::fs::write(&file, format!("name = \"{name}\"\n{}", body(6))).expect("rewrite");
    ran(sweep(&file, &dir.join("c"), &["--quiet"]));
    let payloads = |d: &str| -> Vec<String> {
        rows(&table(&dir.join(d), &name))
            .into_iter()
            .map(|r| r["payload"].clone())
            .collect()
    };
    assert_ne!(payloads("a"), payloads("c"));
}

#[test]
fn a_sweep_that_cannot_run_is_refused_in_one_line_before_any_point_runs() {
    for (tag, body, needle) in [
        ("axis", "[grid]\npaylod = [0.1]\n", "unknown axis \"paylod\""),
        ("empty", "[grid]\npayload = []\n", "axis payload: an empty list"),
        ("range", "[grid]\npayload = {from = 0, to = 1}\n", "axis payload: a range is"),
        ("value", "[grid]\npayload = [0.1, -1.0]\n", "point 1: --payload -1 kg"),
        ("gains", "[grid]\nzeta = [0.2]\n", "point 0: invalid controller gains"),
        ("figure", "[grid]\npayload = [0.1]\n[[figure]]\nkind = \"heatmap\"\nx = \"payload\"\ny = \"rate\"\n", "y = 'rate' is not an axis"),
        ("both", "[grid]\npayload = [0.1]\n[random]\npoints = 2\n", "exactly one of [grid]"),
    ] {
        let (file, dir, _) = sweep_file(&format!("sweep-bad-{tag}"), body);
        let out = dir.join("out");
        let output = sweep(&file, &out, &[]).output().expect("run the sweep");
        let said = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{tag}: {said}");
        assert_eq!(said.trim().lines().count(), 1, "{tag}: one line: {said}");
        assert!(said.contains(needle), "{tag}: {said}");
        assert!(!out.join("rows.jsonl").exists(), "{tag}: no point ran");
    }
}

#[test]
fn a_sweep_draws_its_figures() {
    let body = "duration = 0.5\n[grid]\npayload = [0.0, 0.5]\nmiss_rate = [0.0, 0.1]\n\
                [[figure]]\nkind = \"heatmap\"\nx = \"payload\"\ny = \"miss_rate\"\nfile = \"heat.png\"\n\
                [[figure]]\nkind = \"line\"\nx = \"miss_rate\"\nlines = \"payload\"\nfile = \"line.png\"\n";
    let (file, dir, _) = sweep_file("sweep-figures", body);
    ran(sweep(&file, &dir, &["--quiet"]));
    for png in ["heat.png", "line.png"] {
        let bytes = std::fs::read(dir.join(png)).expect(png);
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{png} is a PNG");
        assert!(bytes.len() > 10_000, "{png} has a picture in it");
    }
}

/// A one-machine Ray cluster (`ray start --head`) for one test, stopped at the end however the test ends.
struct RayCluster {
    address: String,
    temp: PathBuf,
}

impl RayCluster {
    fn start() -> Self {
        let ray = venv_python().with_file_name("ray");
        let port = 20_000 + std::process::id() % 20_000;
        let temp = PathBuf::from(format!("/tmp/armrt-ray-{}", std::process::id()));
        let started = Command::new(&ray)
            .args([
                "start",
                "--head",
                "--node-ip-address",
                "127.0.0.1",
                "--num-cpus",
                "2",
            ])
            .args(["--include-dashboard", "false", "--disable-usage-stats"])
            .arg(format!("--port={port}"))
            .arg(format!("--temp-dir={}", temp.display()))
            .output()
            .expect("run ray start");
        assert!(
            started.status.success(),
            "ray start: {}",
            String::from_utf8_lossy(&started.stderr)
        );
        Self {
            address: format!("127.0.0.1:{port}"),
            temp,
        }
    }
}

impl Drop for RayCluster {
    fn drop(&mut self) {
        let ray = venv_python().with_file_name("ray");
        let _ = Command::new(ray).args(["stop", "--force"]).output();
        let _ = std::fs::remove_dir_all(&self.temp);
    }
}

#[test]
fn the_same_sweep_on_a_ray_cluster_gives_the_table_of_the_local_pool() {
    let (file, dir, name) = sweep_file("sweep-ray", SIXTY_FOUR);
    ran(sweep(&file, &dir.join("pool"), &["--quiet"]));
    let cluster = RayCluster::start();
    ran(sweep(
        &file,
        &dir.join("ray"),
        &["--quiet", "--ray", &cluster.address],
    ));
    drop(cluster);
    let pool = table(&dir.join("pool"), &name);
    assert_eq!(rows(&pool).len(), 64);
    assert_eq!(pool, table(&dir.join("ray"), &name));
}

#[test]
fn armrt_sim_refuses_a_line_that_is_no_point_and_a_file_that_is_no_log_in_one_line() {
    use std::io::Write;
    let mut child = crate::common::program("armrt sim")
        .arg("run")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start armrt sim");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(b"{\"index\": 0, \"duration\": 0.01}\nnot a point\n")
        .expect("write");
    let output = child.wait_with_output().expect("armrt sim");
    let said = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{said}");
    assert!(said.contains("line 2 of stdin is not a point"), "{said}");
    assert_eq!(
        String::from_utf8_lossy(&output.stdout).lines().count(),
        1,
        "the good point ran"
    );
    let dir = out_dir(&unique_run("sim-not-a-log"));
    let text = dir.join("notes.mcap");
    std::fs::write(&text, "not a log").expect("write");
    let output = crate::common::program("armrt sim")
        .arg("score")
        .arg(&text)
        .output()
        .expect("armrt sim");
    let said = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(4), "{said}");
    assert_eq!(said.trim().lines().count(), 1, "{said}");
}
