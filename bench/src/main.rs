//! `cloudloop-bench`: every stage of cloudloop measured against its naive form and against the
//! machine's limit, in one run, printed as one table (`make bench` = `--full`, `make bench-quick`
//! = `--quick`, the default). Not a timed test: every timed figure is a ratio measured in the
//! same run, because the machine is shared and noisy.
//!
//! The bench builds its own inputs (a deterministic synthetic sequence, written as `.raw` f32
//! frames into a temporary folder) and runs the release `cloudloop-bake` / `cloudloop-play`
//! binaries found next to itself in `target/release/`.
#![forbid(unsafe_code)]

mod child;
mod cycles;
mod limits;
mod machine;
mod render;
mod report;
mod stages;
mod synthetic;
mod viewer;

use std::path::PathBuf;
use std::process::ExitCode;

use cloudloop_cli::output::{print_stderr, print_stdout};
use std::time::Instant;

use anyhow::{bail, Context};

use report::Report;

/// What one mode measures.
#[derive(Debug, Clone)]
pub struct Config {
    pub full: bool,
    /// The main workload: frames × cube side.
    pub frames: usize,
    pub side: usize,
    /// Cube sides on which the attenuation is compared with the full per-voxel ray march.
    pub march_sides: Vec<usize>,
    /// Bytes of the bandwidth measurement buffers.
    pub bandwidth_bytes: usize,
    /// Seconds of playback per player measurement.
    pub play_seconds: f64,
    /// Scaling: frame counts at side `scale_side`, and sides at `scale_frames` frames.
    pub scale_counts: Vec<usize>,
    pub scale_side: usize,
    pub scale_sides: Vec<usize>,
    pub scale_frames: usize,
    /// Repetitions of the fast/naive distance kernels.
    pub distance_reps: usize,
    /// `--only build-step`: the workload and the build-step section alone.
    pub only_build_step: bool,
    /// `--only cycles`: the Cycles comparison alone.
    pub only_cycles: bool,
    /// `--only skylight`: the skylight section alone.
    pub only_skylight: bool,
    /// `--only viewer`: the GPU viewer section alone (it makes its own inputs).
    pub only_viewer: bool,
    /// The bounded bake: frame counts at side `bounded_side` under `bounded_budget` bytes, and
    /// (frames, side, budget) of the sequence larger than its budget.
    pub bounded_counts: Vec<usize>,
    pub bounded_side: usize,
    pub bounded_budget: u64,
    pub bounded_big: (usize, usize, u64),
    /// `--only bounded`: the machine limits and the bounded-bake sections alone.
    pub only_bounded: bool,
    /// The farm bake: frames, side, tasks per stage.
    pub farm: (usize, usize, usize),
    /// `--only farm`: the machine limits and the farm section alone.
    pub only_farm: bool,
    /// `--only distances`: the machine limits, the in-memory workload and the eq. 1 section
    /// alone (no binaries needed).
    pub only_distances: bool,
    /// `--only player`: the machine limits, the workload, its two bakes and the player section.
    pub only_player: bool,
    /// `--only attenuation`: the machine limits and the attenuation section alone.
    pub only_attenuation: bool,
}

impl Config {
    fn quick() -> Config {
        Config {
            full: false,
            frames: 32,
            side: 64,
            march_sides: vec![64],
            bandwidth_bytes: 128 << 20,
            play_seconds: 1.0,
            scale_counts: vec![16, 32, 64],
            scale_side: 48,
            scale_sides: vec![32, 48, 64],
            scale_frames: 16,
            distance_reps: 3,
            only_build_step: false,
            only_cycles: false,
            only_skylight: false,
            only_viewer: false,
            bounded_counts: vec![64, 128, 256],
            bounded_side: 32,
            bounded_budget: 32 << 20,
            bounded_big: (256, 64, 64 << 20),
            only_bounded: false,
            farm: (64, 64, 4),
            only_farm: false,
            only_distances: false,
            only_player: false,
            only_attenuation: false,
        }
    }
    fn full() -> Config {
        Config {
            full: true,
            frames: 64,
            side: 128,
            march_sides: vec![64, 128],
            bandwidth_bytes: 512 << 20,
            play_seconds: 3.0,
            scale_counts: vec![16, 32, 64, 128],
            scale_side: 64,
            scale_sides: vec![32, 64, 128],
            scale_frames: 32,
            distance_reps: 2,
            only_build_step: false,
            only_cycles: false,
            only_skylight: false,
            only_viewer: false,
            bounded_counts: vec![64, 128, 256, 512, 1024],
            bounded_side: 64,
            bounded_budget: 64 << 20,
            bounded_big: (big_frames(), 128, 2 << 30),
            only_bounded: false,
            farm: (128, 128, 8),
            only_farm: false,
            only_distances: false,
            only_player: false,
            only_attenuation: false,
        }
    }
}

/// Frames of `--full`'s sequence larger than its budget (1024 of 128³, 8 GiB of f32, plus as
/// much spill cache): `CLOUDLOOP_BENCH_BIG_FRAMES` lowers it where disk is short.
fn big_frames() -> usize {
    std::env::var("CLOUDLOOP_BENCH_BIG_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1024)
}

fn samples_dir() -> Option<PathBuf> {
    let compiled = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../samples"));
    [compiled, PathBuf::from("samples")]
        .into_iter()
        .find(|p| p.join("mantaflow-steady").is_dir())
}

/// The sample folders of the skylight section: the shipped samples, then those listed in
/// `CLOUDLOOP_BENCH_SKY_SAMPLES` (colon-separated).
fn sky_samples() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = samples_dir()
        .map(|d| {
            ["mantaflow-steady", "mantaflow-plume", "mantaflow-cumulus"]
                .map(|s| d.join(s))
                .into_iter()
                .filter(|p| p.is_dir())
                .collect()
        })
        .unwrap_or_default();
    if let Some(extra) = std::env::var_os("CLOUDLOOP_BENCH_SKY_SAMPLES") {
        v.extend(std::env::split_paths(&extra).filter(|p| p.is_dir()));
    }
    v
}

const USAGE: &str =
    "usage: cloudloop-bench [--quick | --full] [--only build-step | --only skylight | --only viewer
                       | --only bounded | --only cycles | --only farm | --only distances
                       | --only player | --only attenuation]
  --quick  32 frames x 64^3 synthetic workload, reduced scaling sweep (default, ~1-2 min)
  --full   64 frames x 128^3 synthetic workload, full scaling sweep (~5-10 min)
  --only build-step  the machine limits, the workload and the --if-changed section only
  --only cycles      the renderer against Blender's Cycles only (needs blender)
  --only skylight    the machine limits and the skylight section only (samples/, plus the
                     sample folders listed in CLOUDLOOP_BENCH_SKY_SAMPLES, colon-separated)
  --only viewer      the GPU viewer (cloudloop-view --headless) against the CPU renderer only
  --only bounded     the machine limits and the bounded-bake (--memory) sections only
  --only farm        the machine limits and the farm-bake (cloudloop-farm) section only
  --only distances   the machine limits, the workload (in memory) and the eq. 1 section only
  --only player      the machine limits, the workload's raw and zstd bakes and the player section
  --only attenuation the machine limits and the attenuation (eq. 3) section only (the same
                     frame as the full run's: frame 5 of the synthetic sequence)
Needs the release binaries: cargo build --release --workspace --bins";

fn main() -> ExitCode {
    let mut cfg = Config::quick();
    let mut only = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--quick" => cfg = Config::quick(),
            "--full" => cfg = Config::full(),
            "--only" => only = Some(args.next().unwrap_or_default()),
            "-h" | "--help" => {
                return match print_stdout(&format!("{USAGE}\n")) {
                    Ok(()) => ExitCode::SUCCESS,
                    Err(e) => {
                        print_stderr(&format!("cloudloop-bench: error: {e:#}\n"));
                        ExitCode::FAILURE
                    }
                };
            }
            other => {
                print_stderr(&format!(
                    "cloudloop-bench: unknown argument {other:?}\n{USAGE}\n"
                ));
                return ExitCode::from(2);
            }
        }
    }
    match only.as_deref() {
        None => {}
        Some("build-step") => cfg.only_build_step = true,
        Some("cycles") => cfg.only_cycles = true,
        Some("skylight") => cfg.only_skylight = true,
        Some("viewer") => cfg.only_viewer = true,
        Some("bounded") => cfg.only_bounded = true,
        Some("farm") => cfg.only_farm = true,
        Some("distances") => cfg.only_distances = true,
        Some("player") => cfg.only_player = true,
        Some("attenuation") => cfg.only_attenuation = true,
        Some(other) => {
            eprintln!(
                "cloudloop-bench: --only {other:?}: the sections are build-step, skylight, viewer, bounded, cycles, farm, distances, player and attenuation\n{USAGE}"
            );
            return ExitCode::from(2);
        }
    }
    if cfg.only_build_step || cfg.only_distances || cfg.only_player {
        // No other sequences: the workload alone.
        cfg.march_sides = vec![cfg.side];
    }
    match run(&cfg) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            print_stderr(&format!("cloudloop-bench: error: {e:#}\n"));
            ExitCode::FAILURE
        }
    }
}

fn run(cfg: &Config) -> anyhow::Result<()> {
    let t_all = Instant::now();
    if cfg!(debug_assertions) {
        print_stderr(
            "cloudloop-bench: warning: this is a debug build; run `make bench` for numbers\n",
        );
    }
    let tmp = tempfile::Builder::new()
        .prefix("cloudloop-bench-")
        .tempdir()
        .context("creating a temporary folder")?;
    let mut r = Report::default();
    r.out(&format!(
        "cloudloop-bench {}  (workload {} frames x {}^3; temp {})\n",
        if cfg.full { "--full" } else { "--quick" },
        cfg.frames,
        cfg.side,
        tmp.path().display()
    ));

    r.section("machine");
    let m = machine::Machine::probe();
    r.out(&m.describe());
    r.row("load average at start (1/5/15 min)", machine::loadavg());
    if cfg.only_cycles {
        r.section("render: sun, + sky, + multiple scattering against Blender 3.4 Cycles");
        cycles::compare(&mut r, samples_dir().as_deref(), tmp.path())?;
        r.summary();
        return r.take_write_error().map_or(Ok(()), Err);
    }
    if cfg.only_distances {
        // The kernels run in this process: no binaries needed.
        let lim = stages::limits(&mut r, cfg);
        let bins = stages::Bins {
            bake: PathBuf::new(),
            play: PathBuf::new(),
        };
        let mut ctx = stages::Ctx::new(cfg, bins, tmp.path().to_path_buf(), lim);
        ctx.workload(&mut r)?;
        ctx.distances(&mut r);
        r.summary();
        r.row("load average at end (1/5/15 min)", machine::loadavg());
        return r.take_write_error().map_or(Ok(()), Err);
    }
    let bins = stages::Bins {
        bake: child::sibling_binary("cloudloop-bake")?,
        play: child::sibling_binary("cloudloop-play")?,
    };

    if cfg.only_viewer {
        r.section(&format!(
            "viewer: cloudloop-view --headless vs the CPU preview renderer ({} threads)",
            rayon::current_num_threads()
        ));
        viewer::run(&mut r, &bins.bake, tmp.path(), samples_dir().as_deref())?;
        if let Some(e) = r.take_write_error() {
            return Err(e);
        }
        return Ok(());
    }
    let lim = stages::limits(&mut r, cfg);

    let mut ctx = stages::Ctx::new(cfg, bins.clone(), tmp.path().to_path_buf(), lim);
    if cfg.only_skylight {
        ctx.skylight(&mut r, &sky_samples())?;
        r.summary();
        return r.take_write_error().map_or(Ok(()), Err);
    }
    if cfg.only_farm {
        ctx.farm(&mut r)?;
        r.summary();
        return Ok(());
    }
    if cfg.only_attenuation {
        ctx.attenuation(&mut r);
        r.summary();
        return r.take_write_error().map_or(Ok(()), Err);
    }
    if cfg.only_bounded {
        ctx.bounded(&mut r)?;
        r.summary();
        return Ok(());
    }
    ctx.workload(&mut r)?;
    if cfg.only_player {
        ctx.write_workload(&mut r)?;
        ctx.bake(&mut r)?;
        ctx.player(&mut r)?;
        r.summary();
        r.row("load average at end (1/5/15 min)", machine::loadavg());
        return r.take_write_error().map_or(Ok(()), Err);
    }
    if cfg.only_build_step {
        ctx.write_workload(&mut r)?;
        ctx.build_step(&mut r)?;
        r.summary();
        return Ok(());
    }
    ctx.distances(&mut r);
    ctx.attenuation(&mut r);
    ctx.write_workload(&mut r)?;
    ctx.bake(&mut r)?;
    let samples = samples_dir();
    match &samples {
        Some(dir) => ctx.bake_samples(&mut r, dir)?,
        None => r.note("samples/ not found: the shipped-sample rows are skipped"),
    }
    ctx.skylight(&mut r, &sky_samples())?;
    ctx.player(&mut r)?;
    ctx.export(&mut r)?;
    ctx.embed(&mut r)?;
    ctx.blend(&mut r)?;
    ctx.loops(&mut r)?;
    ctx.render(&mut r, samples.as_deref())?;
    r.section("viewer: cloudloop-view --headless vs the CPU preview renderer");
    viewer::run(&mut r, &bins.bake, tmp.path(), samples.as_deref())?;
    ctx.scaling(&mut r)?;
    ctx.build_step(&mut r)?;
    ctx.bounded(&mut r)?;
    ctx.farm(&mut r)?;

    r.summary();
    r.section("end");
    r.row("load average at end (1/5/15 min)", machine::loadavg());
    r.row(
        "bench wall time",
        report::secs(t_all.elapsed().as_secs_f64()),
    );
    if let Some(e) = r.take_write_error() {
        return Err(e);
    }
    if r.goals.is_empty() {
        bail!("no goal was evaluated");
    }
    Ok(())
}
