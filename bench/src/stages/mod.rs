//! The sections of the table, one file per stage, in the order they run: machine limits (here),
//! `workload`, `distance` (eq. 1), `attenuation` (eq. 3), `bake` (end to end, as a child
//! process), `skylight` (issue 14: the error/time table of N and the crossfade blend of S),
//! `player`, `export` (.vdb/.nvdb frames), `embed` (the C API and the Python
//! iterator against the player), `blend` (eq. 5 vs eq. 6), `loops` (seamless loops vs a
//! half-offset crossfade loop), the renderer (here, measured by `crate::render`), `scaling`, and
//! `build_step` (`--if-changed` against the bake), `bounded` and `farm` (cloudloop-farm's tasks).

mod attenuation;
mod bake;
mod blend;
mod bounded;
mod build_step;
mod distance;
mod embed;
mod export;
mod farm;
mod loops;
mod player;
mod scaling;
mod skylight;
mod workload;

use std::path::{Path, PathBuf};

use anyhow::Context;

use cloudloop_isa::Isa;

use crate::limits::{self, Bandwidth, Peak, PeakKernel};
use crate::report::{mib, Report};
use crate::Config;

#[derive(Debug, Clone)]
pub struct Bins {
    pub bake: PathBuf,
    pub play: PathBuf,
}

#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// The peak of the build's baseline ISA (SSE2 on x86-64).
    pub peak_compiled: Peak,
    /// The peak of the CPU's best ISA (with FMA where it has it).
    pub peak_best: Peak,
    /// The peak of every ISA this CPU can run, by `Isa as usize`.
    pub peaks: [Option<Peak>; 3],
    pub bw: Bandwidth,
}

pub fn limits(r: &mut Report, cfg: &Config) -> Limits {
    r.section("machine limits (measured in this run)");
    let line = |p: &Peak| {
        format!(
            "{:>6.1} GFLOP/s 1 thread, {:>6.1} GFLOP/s {} threads",
            p.single, p.all, p.threads
        )
    };
    let mut peaks = [None; 3];
    for isa in Isa::available() {
        let k = PeakKernel::for_isa(isa);
        let p = limits::measure_peak(k, 0.15);
        let what = if isa == Isa::Baseline {
            "compiled ISA"
        } else {
            "run-time ISA"
        };
        r.row(&format!("peak, {what}: {}", k.describe()), line(&p));
        peaks[isa as usize] = Some(p);
    }
    let peak_compiled = peaks[Isa::Baseline as usize].expect("the baseline always runs");
    let peak_best = peaks[Isa::best() as usize].unwrap_or(peak_compiled);
    r.row(
        "kernels run on (CLOUDLOOP_ISA forces one)",
        cloudloop_isa::active().to_string(),
    );
    r.note(
        "  (14 independent register-resident chains c = c*m + a per thread; 2 flops per mul+add or FMA)",
    );
    let bw = limits::measure_bandwidth(cfg.bandwidth_bytes);
    r.row(
        &format!("memcpy {}", mib(bw.bytes as f64)),
        format!(
            "{:>6.1} GB/s 1 thread, {:>6.1} GB/s all threads (bytes copied; traffic is 2x)",
            bw.copy_single, bw.copy_all
        ),
    );
    r.row(
        &format!("streaming f32 sum {}", mib(bw.bytes as f64)),
        format!(
            "{:>6.1} GB/s 1 thread, {:>6.1} GB/s all threads (bytes read)",
            bw.read_single, bw.read_all
        ),
    );
    Limits {
        peak_compiled,
        peak_best,
        peaks,
        bw,
    }
}

/// State carried between sections.
#[derive(Debug)]
pub struct Ctx {
    cfg: Config,
    bins: Bins,
    tmp: PathBuf,
    lim: Limits,
    /// Synthetic sequences already on disk: (side, paths).
    seqs: Vec<(usize, Vec<PathBuf>)>,
    /// Frame 5 of other sides' sequences, for the attenuation section.
    extra_frames: Vec<(usize, Vec<f32>)>,
    /// The workload in memory (dropped once written to disk).
    frames: Vec<Vec<f32>>,
    workload: Vec<PathBuf>,
    pkg_zstd: Option<PathBuf>,
    pkg_raw: Option<PathBuf>,
    pkg_steady: Option<PathBuf>,
    /// Measured eq. 1 throughput (flops/s) of the production kernel.
    distance_rate: f64,
}

impl Ctx {
    pub fn new(cfg: &Config, bins: Bins, tmp: PathBuf, lim: Limits) -> Ctx {
        Ctx {
            seqs: Vec::new(),
            extra_frames: Vec::new(),
            cfg: cfg.clone(),
            bins,
            tmp,
            lim,
            frames: Vec::new(),
            workload: Vec::new(),
            pkg_zstd: None,
            pkg_raw: None,
            pkg_steady: None,
            distance_rate: 0.0,
        }
    }

    fn dims(&self) -> [usize; 3] {
        [self.cfg.side; 3]
    }

    fn voxels(&self) -> usize {
        self.cfg.side.pow(3)
    }

    pub fn render(&mut self, r: &mut Report, samples: Option<&Path>) -> anyhow::Result<()> {
        let zstd = self.pkg_zstd.clone().context("workload package missing")?;
        r.section(&format!(
            "render: 256x256, precomputed attenuation vs light march per sample ({} threads)",
            rayon::current_num_threads()
        ));
        crate::render::workload(r, &zstd, self.cfg.full)?;
        r.section("render: the same VDB frame through our renderer and OpenVDB's vdb_render");
        match samples {
            Some(dir) => crate::render::vdb(r, dir, &self.tmp)?,
            None => r.row("vdb_render comparison", "skipped: samples/ not found"),
        }
        self.cycles(r, samples)
    }

    /// The renderer's terms against Blender's Cycles (`crate::cycles`).
    pub fn cycles(&mut self, r: &mut Report, samples: Option<&Path>) -> anyhow::Result<()> {
        r.section("render: sun, + sky, + multiple scattering against Blender 3.4 Cycles");
        crate::cycles::compare(r, samples, &self.tmp)
    }
}
