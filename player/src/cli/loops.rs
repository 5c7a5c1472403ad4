//! `loop`: a seamless loop of a requested length ([`cloudloop_player::find_loop`]), reported,
//! traced and written like `stream`.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Result;
use cloudloop_player::{find_loop, Package, Player, PlayerOptions};

use super::frames::{FrameSink, OutFormat, VdbArgs};
use super::stream::{check_threads, BlendArg};

#[derive(Debug, clap::Args)]
#[command(
    long_about = "Find a seamless loop of --length output frames: a closed walk through the \
    package's decision graph (the legal leaps and crossfades of `stream`), worst leap first, then \
    the total window cost D'. Every decision spans m output frames (the package's leap interval, \
    see `inspect`), so only multiples of m are possible; an impossible length is an error naming \
    the nearest achievable ones. Repeating the loop forever is a valid stream."
)]
pub struct LoopArgs {
    /// The package.
    pub package: PathBuf,
    /// Loop length in output frames: a multiple of the leap interval m.
    #[arg(long)]
    pub length: u64,
    /// Accept the best loop of any length within length ± tolerance.
    #[arg(long, default_value_t = 0)]
    pub tolerance: u64,
    /// Attenuation blend in crossfades.
    #[arg(long, value_enum, default_value_t = BlendArg::Linear)]
    pub blend: BlendArg,
    /// Write the loop's frames as JSON lines {"frame", "a", "b", "w"} (exactly one period).
    #[arg(long, value_name = "FILE.jsonl")]
    pub trace: Option<PathBuf>,
    /// Print {"requested", "length", "leaps": [{"frame", "from", "to", "cost"}], "max_cost",
    /// "total_cost", "real_frames"} on stdout.
    #[arg(long)]
    pub json: bool,
    /// Write the loop's frames' density and attenuation into DIR (created).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// File format for --out.
    #[arg(long, value_enum, default_value_t = OutFormat::Npy, requires = "out")]
    pub format: OutFormat,
    #[command(flatten)]
    pub vdb: VdbArgs,
    /// Write into an --out folder that holds frame files of an earlier run (deleting only
    /// those).
    #[arg(long, requires = "out")]
    pub force: bool,
    /// Worker threads (0: one per core, 1: inline; at most 256).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Skip the CRC check of raw chunks.
    #[arg(long)]
    pub no_crc: bool,
}

pub fn run(a: &LoopArgs) -> Result<ExitCode> {
    check_threads(a.threads)?;
    let pkg = Arc::new(Package::open(&a.package)?);
    let lp = find_loop(&pkg, a.length, a.tolerance)?;
    let mut sink = FrameSink::new(
        &a.package,
        pkg.meta(),
        a.trace.as_deref(),
        a.out.as_deref(),
        (a.format, &a.vdb),
        a.force,
    )?;
    let len = lp.length();
    if sink.wants_frames() {
        let opts = PlayerOptions {
            blend: a.blend.into(),
            check_raw_crc: !a.no_crc,
            threads: a.threads,
            ..PlayerOptions::default()
        };
        let mut player = Player::with_schedule(pkg.clone(), lp.schedule(), opts)?;
        for _ in 0..len {
            sink.write(&player.next_frame()?)?;
        }
    } else {
        for spec in lp.schedule().take(len as usize) {
            sink.trace(&spec)?;
        }
    }
    sink.finish()?;
    let report = lp.report();
    let text = if a.json {
        serde_json::to_string(&report)? + "\n"
    } else {
        let mut s = format!(
            "{}: loop of {} frames (requested {}), {} leaps, worst leap cost {:.6e}, total \
             {:.6e}, {:.1}% real frames\n",
            a.package.display(),
            report.length,
            report.requested,
            report.leaps.len(),
            report.max_cost,
            report.total_cost,
            100.0 * report.real_frames
        );
        for l in &report.leaps {
            let _ = writeln!(
                s,
                "  frame {:>6}: leap {} -> {}  cost {:.6e}",
                l.frame, l.from, l.to, l.cost
            );
        }
        s
    };
    cloudloop_cli::output::print_stdout(&text)?;
    Ok(ExitCode::SUCCESS)
}
