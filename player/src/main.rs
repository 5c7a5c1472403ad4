//! `cloudloop-play`: stream, inspect, verify and export `.cloudloop` packages.
//!
//! Thin: argument parsing and file output live in `cli/`, the work in the library.
//! Errors print `cloudloop-play: error: <message>` and exit 1; usage errors exit 2 (clap).

mod cli;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "cloudloop-play",
    version,
    about = "Play cloudloop packages: an endless seeded stream of crossfaded cloud frames"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Stream N output frames (trace, files, or raw frames on stdout).
    Stream(cli::stream::StreamArgs),
    /// Describe a package (text, or JSON with --json).
    Inspect(cli::inspect::InspectArgs),
    /// Check every checksum of a package; exit 0 only when intact.
    Verify(cli::inspect::VerifyArgs),
    /// Export distances, transitions, a frame channel, or a distance heatmap.
    Export(cli::export::ExportArgs),
    /// Render the endless sequence with the preview renderer (PNG frames, optional GIF).
    Render(cli::render::RenderArgs),
}

fn main() -> ExitCode {
    let args = Cli::parse();
    let result = match args.command {
        Command::Stream(a) => cli::stream::run(&a),
        Command::Inspect(a) => cli::inspect::inspect(&a),
        Command::Verify(a) => cli::inspect::verify(&a),
        Command::Export(a) => cli::export::run(&a),
        Command::Render(a) => cli::render::run(&a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("cloudloop-play: error: {}", message(&e));
            ExitCode::from(1)
        }
    }
}

/// The error and its causes, skipping causes whose text the message already contains (the
/// library errors embed their source's text).
fn message(e: &anyhow::Error) -> String {
    let mut msg = String::new();
    for cause in e.chain() {
        let t = cause.to_string();
        if !msg.contains(&t) {
            if !msg.is_empty() {
                msg.push_str(": ");
            }
            msg.push_str(&t);
        }
    }
    msg
}
