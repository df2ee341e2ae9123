//! armrt recover: rewrites a log cut short (a SIGKILLed supervisor, a crash) into a complete MCAP file.
//!
//! Every message read before the cut is copied, with its channel and schema, and so is every metadata
//! record (the run's configuration, which the supervisor writes at the start of each file: armrt diff
//! and armrt plot need its tick period, deadline and arm); the new file gets its summary. What was lost
//! is counted by sequence numbers, not guessed.

use armrt::cli::{self, Failure};
use armrt::log::read::{self as logread, Cut, LogRecord, Stop};
use clap::Parser;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Recovers the readable part of a truncated armrt MCAP log.
#[derive(Debug, Parser)]
#[command(
    name = "armrt recover",
    version,
    after_help = "Example:\n  armrt recover runs/demo.mcap --out runs/demo.recovered.mcap"
)]
struct Args {
    /// The damaged MCAP file.
    log: PathBuf,
    /// Where to write the recovered file (must not be the input).
    #[arg(long)]
    out: PathBuf,
}

pub fn main(argv: Vec<std::ffi::OsString>) -> std::process::ExitCode {
    cli::report_failure("armrt recover", recover(Args::parse_from(argv)))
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
        .library("armrt recover")
        .create(BufWriter::new(file))
        .map_err(|e| Failure::io(format!("cannot start {}: {e}", args.out.display())))?;
    let copied = copy(&bytes, &mut writer).and_then(|copied| {
        writer
            .finish()
            .map_err(|e| Failure::io(format!("cannot finish {}: {e}", args.out.display())))?;
        Ok(copied)
    });
    let copied = match copied {
        Ok(copied) if copied.messages() > 0 => copied,
        Ok(copied) => {
            remove_partial(&args.out);
            return Err(Failure::io(format!(
                "{} holds no message armrt recover can read ({}): nothing to recover",
                args.log.display(),
                copied.stopped_by.as_deref().unwrap_or("it has no messages")
            )));
        }
        Err(failure) => {
            remove_partial(&args.out);
            return Err(failure);
        }
    };

    println!(
        "armrt recover: {} messages and {} recovered into {} ({})",
        copied.messages(),
        match copied.metadata.as_slice() {
            [] => "no metadata".to_owned(),
            names => format!("metadata {}", names.join(", ")),
        },
        args.out.display(),
        copied
            .stopped_by
            .map(|e| format!("the input ends in an unreadable record: {e}"))
            .unwrap_or_else(|| "the input was complete".into())
    );
    for (topic, (count, last_log_time)) in &copied.per_topic {
        println!(
            "  {topic}: {count} messages, last log time {:.3} s",
            *last_log_time as f64 / 1e9
        );
    }
    Ok(())
}

/// A recovered file that failed or holds nothing is not left behind (it would look like a log).
fn remove_partial(path: &Path) {
    if let Err(e) = std::fs::remove_file(path) {
        eprintln!(
            "armrt recover: warning: cannot remove {}: {e}",
            path.display()
        );
    }
}

/// What [`copy`] copied.
struct Copied {
    /// Per topic: (messages recovered, last log time in ns).
    per_topic: BTreeMap<String, (u64, u64)>,
    /// The names of the metadata records copied, in file order.
    metadata: Vec<String>,
    /// Why the copy stopped before the end of the input, if it did.
    stopped_by: Option<String>,
}

impl Copied {
    fn messages(&self) -> u64 {
        self.per_topic.values().map(|c| c.0).sum()
    }
}

/// Copies messages and metadata until the end or the first unreadable record.
fn copy<W: std::io::Write + std::io::Seek>(
    bytes: &[u8],
    writer: &mut mcap::Writer<W>,
) -> Result<Copied, Failure> {
    let mut copied = Copied {
        per_topic: BTreeMap::new(),
        metadata: Vec::new(),
        stopped_by: None,
    };
    let scanned = logread::scan(bytes, |record| {
        match record {
            LogRecord::Message(message) => {
                writer
                    .write(&message)
                    .map_err(|e| Failure::io(format!("cannot write the recovered file: {e}")))?;
                let entry = copied
                    .per_topic
                    .entry(message.channel.topic.clone())
                    .or_default();
                entry.0 += 1;
                entry.1 = entry.1.max(message.log_time);
            }
            LogRecord::Metadata(metadata) => {
                writer
                    .write_metadata(&metadata)
                    .map_err(|e| Failure::io(format!("cannot write the recovered file: {e}")))?;
                copied.metadata.push(metadata.name);
            }
        }
        Ok(())
    });
    match scanned {
        Ok(_) => {}
        Err(Cut {
            stop: Stop::Unreadable(e),
            ..
        }) => copied.stopped_by = Some(e),
        Err(Cut {
            stop: Stop::Visitor(failure),
            ..
        }) => return Err(failure),
    }
    Ok(copied)
}
