//! Config files: a TOML file holds any command-line option of any of the three processes, one section
//! per process, and the command line overrides it.
//!
//! ```toml
//! [plant]
//! scenario = "ii"
//! rate = 1000
//! theta0 = [1.5707963267948966, -1.5707963267948966]
//! [controller]
//! zeta = 0.8
//! [supervisor]
//! duration = 5
//! setpoint = ["1.5:0.3,-0.2"]
//! ```
//!
//! Each key is the long option name (`deadline-us` or `deadline_us`). A value becomes exactly the command-line
//! argument the user would have typed, so a config value goes through the same parser and validation as the
//! option; an error names the file and the line of the entry.

use crate::cli::Failure;
use clap::{CommandFactory, FromArgMatches};
use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// The options every process has for config files; flatten it into the process's arguments.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ConfigArgs {
    /// TOML file with any of these options under this process's section ([plant], [controller] or
    /// [supervisor]); the command line overrides it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print the parsed options and exit (for checking a config file).
    #[arg(long, hide = true)]
    pub dump_args: bool,
    /// Print this process's section of `--config` as command-line arguments, one per line, and exit:
    /// scripts/run.sh hands the [plant] section to a plant that is not armrt-plant this way.
    #[arg(long, hide = true)]
    pub config_as_args: bool,
}

/// A process's arguments that include [`ConfigArgs`].
pub trait WithConfig {
    fn config_args(&mut self) -> &mut ConfigArgs;
}

/// Declares a process's `main` ([`main`]) for arguments `$args` with a `config: ConfigArgs` field:
/// `armrt::process_main!(Args, "plant", "armrt-plant", run);` where `run(Args) -> Result<(), Failure>`.
#[macro_export]
macro_rules! process_main {
    ($args:ty, $section:literal, $process:literal, $run:path) => {
        impl $crate::cli::config::WithConfig for $args {
            fn config_args(&mut self) -> &mut $crate::cli::config::ConfigArgs {
                &mut self.config
            }
        }

        fn main() -> std::process::ExitCode {
            $crate::cli::config::main::<$args>($section, $process, $run)
        }
    };
}

/// The whole `main` of a process: parse (config file, then command line), then `--dump-args` or `run`,
/// with failures annotated by the config line they came from.
pub fn main<T>(
    section: &str,
    process: &str,
    run: impl FnOnce(T) -> Result<(), Failure>,
) -> std::process::ExitCode
where
    T: CommandFactory + FromArgMatches + std::fmt::Debug + WithConfig,
{
    crate::rt::one_malloc_arena();
    let (mut args, origin) = parse::<T>(section);
    if args.config_args().config_as_args {
        let Some(path) = args.config_args().config.clone() else {
            return std::process::ExitCode::SUCCESS;
        };
        return match load(&path, section, &T::command()) {
            Ok((from_config, _)) => {
                use std::io::Write as _;
                let mut out = std::io::stdout().lock();
                for arg in from_config {
                    let _ = writeln!(out, "{arg}");
                }
                std::process::ExitCode::SUCCESS
            }
            Err(message) => {
                eprintln!("{process}: error: {message}");
                std::process::ExitCode::from(crate::cli::exit::BAD_INPUT)
            }
        };
    }
    if args.config_args().dump_args {
        *args.config_args() = ConfigArgs::default();
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), "{args:#?}");
        return std::process::ExitCode::SUCCESS;
    }
    crate::cli::report_failure(process, run(args).map_err(|f| origin.annotate(f)))
}

/// (option name without dashes, line number) of config entries.
type Entries = Vec<(String, usize)>;

/// Where the arguments of one process came from, for error messages.
#[derive(Debug, Default)]
pub struct Origin {
    file: Option<PathBuf>,
    /// Every config entry that was used.
    entries: Entries,
}

impl Origin {
    /// Adds "(from FILE line N)" to a failure that names an option set by the config file.
    pub fn annotate(&self, mut failure: Failure) -> Failure {
        if let Some(file) = &self.file {
            let snake = |k: &str| k.replace('-', "_");
            let hit = self.entries.iter().find(|(key, _)| {
                let names = [key.clone(), snake(key)];
                names.iter().any(|n| mentions(&failure.message, n))
            });
            if let Some((key, line)) = hit {
                failure.message = format!(
                    "{} (set by {key} in {} line {line})",
                    failure.message,
                    file.display()
                );
            }
        }
        failure
    }
}

/// True if `text` contains `name` as a whole word (letters, digits, '_' and '-' are word characters).
fn mentions(text: &str, name: &str) -> bool {
    let is_word = |c: char| c.is_alphanumeric() || c == '_' || c == '-';
    text.match_indices(name).any(|(i, _)| {
        let before = text[..i].chars().next_back();
        let after = text[i + name.len()..].chars().next();
        let dashes_before = text[..i].ends_with("--");
        (before.is_none_or(|c| !is_word(c)) || dashes_before) && after.is_none_or(|c| !is_word(c))
    })
}

/// Parses this process's arguments: `[section]` of `--config FILE` first, then the command line.
/// Help and version print and exit 0; any other problem prints one message and exits 2.
pub fn parse<T: CommandFactory + FromArgMatches>(section: &str) -> (T, Origin) {
    let cli: Vec<OsString> = std::env::args_os().collect();
    parse_args(section, &cli)
}

/// `parse` of these arguments (the first names the program): a subcommand's.
pub fn parse_args<T: CommandFactory + FromArgMatches>(
    section: &str,
    cli: &[OsString],
) -> (T, Origin) {
    match parse_from::<T>(section, cli) {
        Ok(parsed) => parsed,
        Err(ParseError::Clap(e)) => e.exit(),
        Err(ParseError::Config(message)) => {
            eprintln!("{}: error: {message}", T::command().get_name());
            std::process::exit(i32::from(crate::cli::exit::BAD_INPUT));
        }
    }
}

pub enum ParseError {
    Clap(clap::Error),
    Config(String),
}

/// `parse` without touching the process: for tests.
pub fn parse_from<T: CommandFactory + FromArgMatches>(
    section: &str,
    cli: &[OsString],
) -> Result<(T, Origin), ParseError> {
    let mut origin = Origin::default();
    let mut from_config = Vec::new();
    if let Some(path) = config_path(cli) {
        let (args, entries) = load(&path, section, &T::command()).map_err(ParseError::Config)?;
        from_config = args;
        origin = Origin {
            file: Some(path),
            entries,
        };
    }
    let mut argv: Vec<OsString> = cli.iter().take(1).cloned().collect();
    argv.extend(from_config.into_iter().map(OsString::from));
    argv.extend(cli.iter().skip(1).cloned());
    let matches = T::command()
        .args_override_self(true)
        .try_get_matches_from(argv)
        .map_err(|e| ParseError::Clap(with_config_line(e, &origin)))?;
    let parsed = T::from_arg_matches(&matches).map_err(ParseError::Clap)?;
    Ok((parsed, origin))
}

fn with_config_line(e: clap::Error, origin: &Origin) -> clap::Error {
    use clap::error::{ContextKind, ContextValue};
    let (Some(file), Some(ContextValue::String(arg))) =
        (&origin.file, e.get(ContextKind::InvalidArg))
    else {
        return e;
    };
    let Some((key, line)) = origin
        .entries
        .iter()
        .find(|(key, _)| arg.starts_with(&format!("--{key} ")) || arg == &format!("--{key}"))
    else {
        return e;
    };
    let rendered = e.render().to_string();
    let message = format!(
        "{}\nnote: {key} comes from {} line {line}",
        rendered.trim_start_matches("error: ").trim_end(),
        file.display()
    );
    clap::Error::raw(e.kind(), message + "\n")
}

fn config_path(cli: &[OsString]) -> Option<PathBuf> {
    let mut args = cli.iter().skip(1);
    while let Some(arg) = args.next() {
        let text = arg.to_string_lossy();
        if text == "--config" {
            return args.next().map(PathBuf::from);
        }
        if let Some(value) = text.strip_prefix("--config=") {
            return Some(PathBuf::from(value));
        }
    }
    None
}

/// Line (1-based) of `key = …` inside `[section]`.
fn line_of(text: &str, section: &str, key: &str) -> usize {
    let mut current = String::new();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.starts_with('[') {
            current = t.trim_matches(|c| c == '[' || c == ']').trim().to_owned();
        } else if current == section {
            if let Some((k, _)) = t.split_once('=') {
                if k.trim().trim_matches('"') == key {
                    return i + 1;
                }
            }
        }
    }
    0
}

/// The section's entries as command-line arguments, after checking each key is an option of `command`.
fn load(
    path: &Path,
    section: &str,
    command: &clap::Command,
) -> Result<(Vec<String>, Entries), String> {
    let (text, table) = read_sections(path)?;
    let Some(entries) = table.get(section).and_then(toml::Value::as_table) else {
        return Ok((Vec::new(), Vec::new()));
    };
    let mut args = Vec::new();
    let mut used = Vec::new();
    for (raw_key, value) in entries {
        let key = raw_key.replace('_', "-");
        let line = line_of(&text, section, raw_key);
        let at = || format!("config {} line {line}", path.display());
        if key == "config" {
            return Err(format!(
                "{}: a config file cannot name another config file",
                at()
            ));
        }
        let Some(option) = command
            .get_arguments()
            .find(|a| a.get_long() == Some(key.as_str()))
        else {
            return Err(format!(
                "{}: [{section}] has no option {raw_key:?}; known: {}",
                at(),
                known_options(command).join(", ")
            ));
        };
        let takes_value = option.get_action().takes_values();
        push_option(&mut args, &format!("--{key}"), value, takes_value)
            .map_err(|why| format!("{}: {raw_key} {why}", at()).replace("KEY", raw_key))?;
        used.push((key, line));
    }
    Ok((args, used))
}

/// The file's text and its table, whose top level holds only the three sections.
fn read_sections(path: &Path) -> Result<(String, toml::Table), String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read config {}: {e}", path.display()))?;
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
        format!(
            "config {} is not valid TOML: {}",
            path.display(),
            e.message()
        )
    })?;
    for (name, value) in &table {
        if !value.is_table() {
            return Err(format!(
                "config {} line {}: {name} is outside a section; put it under [plant], [controller] or [supervisor]",
                path.display(),
                line_of(&text, "", name)
            ));
        }
        // A misspelt section ([contoller]) would otherwise be ignored without a word.
        if !["plant", "controller", "supervisor"].contains(&name.as_str()) {
            return Err(format!(
                "config {}: unknown section [{name}]; the sections are [plant], [controller] and [supervisor]",
                path.display()
            ));
        }
    }
    Ok((text, table))
}

/// The options a config section may set, sorted (not the hidden ones nor the config file's own).
fn known_options(command: &clap::Command) -> Vec<&str> {
    let mut known: Vec<&str> = command
        .get_arguments()
        .filter(|a| !a.is_hide_set())
        .filter_map(|a| a.get_long())
        .filter(|l| !matches!(*l, "config" | "help" | "version"))
        .collect();
    known.sort_unstable();
    known
}

/// `flag` and its value as command-line words; the error completes "KEY …" (and names KEY again).
fn push_option(
    args: &mut Vec<String>,
    flag: &str,
    value: &toml::Value,
    takes_value: bool,
) -> Result<(), &'static str> {
    const UNUSABLE: &str = "has an unusable value";
    match value {
        toml::Value::Boolean(true) if !takes_value => args.push(flag.to_owned()),
        toml::Value::Boolean(false) if !takes_value => {}
        toml::Value::Array(items) if items.iter().all(|v| v.is_str()) && !items.is_empty() => {
            for item in items {
                args.push(flag.to_owned());
                args.push(scalar(item).ok_or(UNUSABLE)?);
            }
        }
        toml::Value::Array(items) => {
            let parts: Option<Vec<String>> = items.iter().map(scalar).collect();
            let parts = parts.ok_or("must be a list of numbers")?;
            args.push(flag.to_owned());
            args.push(parts.join(","));
        }
        other => {
            if !takes_value {
                return Err("is a switch: write KEY = true or false");
            }
            args.push(flag.to_owned());
            args.push(scalar(other).ok_or(UNUSABLE)?);
        }
    }
    Ok(())
}

fn scalar(v: &toml::Value) -> Option<String> {
    match v {
        toml::Value::String(s) => Some(s.clone()),
        toml::Value::Integer(i) => Some(i.to_string()),
        toml::Value::Float(f) => Some(format!("{f:?}")),
        toml::Value::Boolean(b) => Some(b.to_string()),
        _ => None,
    }
}
