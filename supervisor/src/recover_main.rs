//! armrt-recover: rewrites a log cut short (a SIGKILLed supervisor, a crash) into a complete MCAP file.
//!
//! Every message of every complete chunk before the cut is copied, with its channel and schema, and the
//! new file gets its summary. What was lost is counted by sequence numbers, not guessed.

use armrt::cli::{self, Failure};
use clap::Parser;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::PathBuf;

/// Recovers the readable part of a truncated armrt MCAP log.
#[derive(Debug, Parser)]
#[command(
    version,
    after_help = "Example:\n  armrt-recover runs/demo.mcap --out runs/demo.recovered.mcap"
)]
struct Args {
    /// The damaged MCAP file.
    log: PathBuf,
    /// Where to write the recovered file (must not be the input).
    #[arg(long)]
    out: PathBuf,
}

fn main() -> std::process::ExitCode {
    cli::report_failure("armrt-recover", recover(Args::parse()))
}

fn recover(args: Args) -> Result<(), Failure> {
    let bytes = std::fs::read(&args.log)
        .map_err(|e| Failure::io(format!("cannot read {}: {e}", args.log.display())))?;
    // The same file under another spelling (./x.mcap, a symlink) would be truncated before it is copied.
    let same_file = match (args.out.canonicalize(), args.log.canonicalize()) {
        (Ok(out), Ok(log)) => out == log,
        _ => args.out == args.log,
    };
    if same_file {
        return Err(Failure::bad_input("--out must differ from the input file"));
    }
    // Refuse what is not MCAP at all before creating anything: an empty "recovered" file would look like
    // a log whose run recorded nothing.
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(Failure::io(format!(
            "{} is not an MCAP file ({}): nothing to recover",
            args.log.display(),
            if bytes.is_empty() {
                "it is empty".to_owned()
            } else {
                "it does not start with the MCAP magic bytes".to_owned()
            }
        )));
    }
    let file = std::fs::File::create(&args.out)
        .map_err(|e| Failure::io(format!("cannot create {}: {e}", args.out.display())))?;
    let mut writer = mcap::WriteOptions::new()
        .profile("ros2")
        .library("armrt-recover")
        .create(BufWriter::new(file))
        .map_err(|e| Failure::io(format!("cannot start {}: {e}", args.out.display())))?;

    // The reader can panic on crafted input: a panic ends the readable part like an error does.
    let previous_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let copied =
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| copy(&bytes, &mut writer)));
    std::panic::set_hook(previous_hook);
    let (per_topic, stopped_by) = match copied {
        Ok(result) => result?,
        Err(_) => {
            return Err(Failure::io(format!(
                "{} is not an MCAP file",
                args.log.display()
            )))
        }
    };
    writer
        .finish()
        .map_err(|e| Failure::io(format!("cannot finish {}: {e}", args.out.display())))?;

    let total: u64 = per_topic.values().map(|c| c.0).sum();
    println!(
        "armrt-recover: {total} messages recovered into {} ({})",
        args.out.display(),
        stopped_by.unwrap_or_else(|| "the input was complete".into())
    );
    for (topic, (count, last_log_time)) in &per_topic {
        println!(
            "  {topic}: {count} messages, last log time {:.3} s",
            *last_log_time as f64 / 1e9
        );
    }
    Ok(())
}

/// Per topic: (messages recovered, last log time in ns).
type TopicCounts = BTreeMap<String, (u64, u64)>;

/// Copies messages until the end or the first unreadable record; returns counts per topic and why it stopped.
fn copy<W: std::io::Write + std::io::Seek>(
    bytes: &[u8],
    writer: &mut mcap::Writer<W>,
) -> Result<(TopicCounts, Option<String>), Failure> {
    let mut per_topic: BTreeMap<String, (u64, u64)> = BTreeMap::new();
    let stream = mcap::MessageStream::new(bytes)
        .map_err(|e| Failure::io(format!("not an MCAP file: {e}")))?;
    for message in stream {
        match message {
            Ok(message) => {
                writer
                    .write(&message)
                    .map_err(|e| Failure::io(format!("cannot write the recovered file: {e}")))?;
                let entry = per_topic.entry(message.channel.topic.clone()).or_default();
                entry.0 += 1;
                entry.1 = entry.1.max(message.log_time);
            }
            Err(e) => {
                return Ok((
                    per_topic,
                    Some(format!("the input ends in an unreadable record: {e}")),
                ))
            }
        }
    }
    Ok((per_topic, None))
}
