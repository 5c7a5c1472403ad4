//! `cloudloop-farm`: a bake as scheduler tasks over shared storage. Thin: parsing, messages.
#![deny(clippy::print_stdout, clippy::print_stderr)]

use std::fmt::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use cloudloop_bake::ingest;
use cloudloop_cli::paths::{check_outputs, reject_dash};
use cloudloop_cli::{note, Usage};
use cloudloop_farm::plan::Plan;
use cloudloop_farm::FarmError;

/// Bake a cloud sequence on a farm: plan, run each stage as a job array, link.
#[derive(Debug, Parser)]
#[command(name = "cloudloop-farm", version)]
struct Args {
    #[command(subcommand)]
    verb: Verb,
}

#[derive(Debug, Subcommand)]
enum Verb {
    /// Plan the bake of INPUTS into OUT in the work folder DIR (writes DIR/plan.json and prints
    /// the stages and their task counts).
    Plan {
        /// Frames: files, folders or glob patterns (.raw or .npy), natural order.
        #[arg(required = true)]
        inputs: Vec<String>,
        /// The package `link` writes.
        #[arg(short, long, value_name = "OUT.cloudloop")]
        output: PathBuf,
        /// Tasks per stage (at most one per frame).
        #[arg(long, value_name = "N")]
        tasks: usize,
        /// Work folder on storage every task can reach.
        #[arg(long, value_name = "DIR")]
        work: PathBuf,
        #[command(flatten)]
        bake: Box<cloudloop_bake::args::BakeArgs>,
    },
    /// Run one array element: task INDEX of stage S.
    Task {
        dir: PathBuf,
        #[arg(long, value_name = "S")]
        stage: u32,
        #[arg(long, value_name = "I")]
        index: usize,
        /// Print what the task did and its times as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Check every task output, then write the package (atomic).
    Link { dir: PathBuf },
}

/// Option errors are usage errors (exit 2), as `cloudloop-bake`'s.
fn usage(e: FarmError) -> anyhow::Error {
    match e {
        FarmError::Options(m) => Usage(m).into(),
        e => e.into(),
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    match args.verb {
        Verb::Plan {
            inputs,
            output,
            tasks,
            work,
            bake,
        } => {
            reject_dash("-o", &output)?;
            if tasks == 0 {
                return Err(Usage("--tasks must be at least 1".into()).into());
            }
            let inputs = ingest::expand_inputs(&inputs)?;
            let named: Vec<_> = inputs
                .iter()
                .map(|p| ("input frame", p.as_path()))
                .collect();
            check_outputs(&named, &[("-o", &output)])?;
            let plan = Plan::new(&inputs, &output, tasks, &bake).map_err(usage)?;
            plan.write(&work)?;
            let mut t = String::new();
            let _ = writeln!(
                t,
                "planned {} frames in {} blocks: {}",
                plan.inputs.len(),
                plan.blocks.len(),
                work.join(cloudloop_farm::plan::PLAN_FILE).display()
            );
            for s in &plan.stages {
                let what = match s.stage {
                    1 => "scan + ingest",
                    _ => "distance tiles + attenuation/encode",
                };
                let _ = writeln!(t, "  stage {}: {} tasks ({what})", s.stage, s.tasks);
            }
            let _ = writeln!(t, "  then: cloudloop-farm link {}", work.display());
            cloudloop_cli::output::print_stdout(&t)?;
        }
        Verb::Task {
            dir,
            stage,
            index,
            json,
        } => {
            let r = cloudloop_farm::task::run(&dir, stage, index).map_err(usage)?;
            let text = if json {
                format!("{}\n", serde_json::to_string(&r)?)
            } else if stage == 1 {
                format!(
                    "stage 1 task {index}: {} frames ingested in {:.3} s\n",
                    r.frames, r.ingest_seconds
                )
            } else {
                format!(
                    "stage 2 task {index}: {} tiles ({} pairs) in {:.3} s, {} frames encoded in \
                     {:.3} s, reading {:.3} s\n",
                    r.tiles, r.pairs, r.tile_seconds, r.frames, r.encode_seconds, r.read_seconds
                )
            };
            cloudloop_cli::output::print_stdout(&text)?;
        }
        Verb::Link { dir } => {
            let l = cloudloop_farm::link::link(&dir)?;
            for w in &l.warnings {
                note!("warning: {w}");
            }
            let (plan, _) = Plan::read(&dir)?;
            cloudloop_cli::output::print_stdout(&format!(
                "linked {} ({} frames, {} bytes)\n",
                plan.output.display(),
                l.frames,
                l.package_bytes
            ))?;
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    cloudloop_cli::main("cloudloop-farm", || run(args).map(|()| ExitCode::SUCCESS))
}
