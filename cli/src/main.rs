//! The `ugrasp` binary: parse, hand off, report.

use clap::Parser;

fn main() -> std::process::ExitCode {
    ugrasp::logging::init_logging();
    let cli = ugrasp::Cli::parse();
    // Zenoh needs a multi-thread runtime.
    let runtime = match tokio::runtime::Builder::new_multi_thread().enable_all().build() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: starting the async runtime: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    let result = runtime.block_on(cli.command.execute());
    runtime.shutdown_timeout(std::time::Duration::from_secs(2));
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
