//! `cloudloop-play`: stream, loop, inspect, verify, export and render `.cloudloop` packages.
//!
//! Thin: argument parsing and file output live in `cli/`, the work in the library.
//! Errors print `cloudloop-play: error: <message>` and exit 1; usage errors exit 2 (clap); a
//! closed stdout is not an error (the command finishes with the status it would have had), a
//! full one is (exit 1), and a failing stderr never stops the work: all text goes through
//! `cloudloop-cli`'s non-panicking writers. The package must be a regular file (checked before
//! it is opened: a FIFO would block), and no output may be the package (or another output).
#![deny(clippy::print_stdout, clippy::print_stderr)]

mod cli;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "cloudloop-play",
    version,
    long_version = cloudloop_cli::long_version(),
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
    /// A seamless loop of a requested length (a multiple of the leap interval m).
    Loop(cli::loops::LoopArgs),
    /// Render the endless sequence with the preview renderer (PNG frames, optional GIF).
    Render(cli::render::RenderArgs),
}

fn main() -> ExitCode {
    let args = Cli::parse();
    let package = match &args.command {
        Command::Stream(a) => a.package.clone(),
        Command::Inspect(a) => a.package.clone(),
        Command::Verify(a) => a.package.clone(),
        Command::Export(a) => a.package.clone(),
        Command::Render(a) => a.package.clone(),
        Command::Loop(a) => a.package.clone(),
    };
    cloudloop_cli::sigbus::install("cloudloop-play", &package);
    cloudloop_cli::main("cloudloop-play", || {
        cloudloop_cli::paths::check_input_file(&package)?;
        match args.command {
            Command::Stream(a) => cli::stream::run(&a),
            Command::Inspect(a) => cli::inspect::inspect(&a),
            Command::Verify(a) => cli::inspect::verify(&a),
            Command::Export(a) => cli::export::run(&a),
            Command::Render(a) => cli::render::run(&a),
            Command::Loop(a) => cli::loops::run(&a),
        }
    })
}
