//! Binary edge: parse the command line, set up logs, run the command.

use std::process::ExitCode;

use clap::Parser;
use clap::error::ErrorKind;
use mpmscope::cli::{Cli, CliError, Command, ServeArgs, analyze_command, simulate};

/// An analysis allocates and frees many short-lived buffers, often from several threads at
/// once; mimalloc's per-thread free lists serve them at a fraction of glibc's cost.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            // One line naming the argument; clap's full text would bury it under usage.
            eprintln!("{}", one_line(&e.to_string()));
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        None => serve(&cli.serve),
        Some(Command::Serve(args)) => serve(&args),
        Some(Command::Simulate(args)) => simulate(&args, std::io::stdout().lock()),
        Some(Command::Analyze(args)) => analyze_command(&args, std::io::stdout().lock(), std::io::stderr().lock()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{e}");
            ExitCode::from(2)
        }
    }
}

fn serve(args: &ServeArgs) -> Result<(), CliError> {
    init_logs();
    let runtime = tokio::runtime::Runtime::new()
        .map_err(|e| CliError { argument: None, message: format!("cannot start the runtime: {e}") })?;
    runtime
        .block_on(mpmscope::api::serve(args.settings()))
        .map_err(|e| CliError { argument: None, message: e.to_string() })
}

fn init_logs() {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_env("MPMSCOPE_LOG").unwrap_or_else(|_| EnvFilter::new("info,tower_http=info"));
    // Colours only for a person at a terminal; a log file or a collector gets plain text.
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    tracing_subscriber::fmt().with_env_filter(filter).with_ansi(ansi).with_writer(std::io::stderr).init();
}

/// Clap's message up to its usage block, on one line: "required arguments were not
/// provided:" is followed by the argument on the next line.
fn one_line(rendered: &str) -> String {
    rendered
        .lines()
        .map(str::trim)
        .take_while(|line| !line.starts_with("Usage:") && !line.starts_with("For more information"))
        .filter(|line| !line.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}
