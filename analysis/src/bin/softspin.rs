//! `softspin`: offline analysis of recorded trials (subcommands land with their issues).

use clap::Parser;

/// Offline analysis of softspin trials: score, optimise, visualise.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Cli {}

fn main() {
    let _cli = Cli::parse();
}
