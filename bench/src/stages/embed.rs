//! Embedding: the per-frame cost of the C API (`cl_player_next`, `cl_player_next_f32`, from
//! `ffi/examples/bench.c` linked against the release `libcloudloop.a`) and of the Python iterator
//! (`python/benchmarks/player.py`, the interpreter named by `CLOUDLOOP_PYTHON`) against the Rust
//! player on the same packages, seed and frames, all measured in this run.

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context};
use cloudloop_player::{Player, PlayerOptions};

use crate::report::{secs, Report};

use super::Ctx;

const SEED: u64 = 7;
const WARMUP: usize = 64;
const REPS: usize = 3;

/// Best-of-[`REPS`] seconds per frame: (quantized frame, frame + both planes dequantized).
fn rust_per_frame(pkg: &Path, frames: usize) -> anyhow::Result<(f64, f64)> {
    let mut best = (f64::INFINITY, f64::INFINITY);
    for _ in 0..REPS {
        for f32 in [false, true] {
            let opts = PlayerOptions {
                seed: SEED,
                ..PlayerOptions::default()
            };
            let mut p = Player::open_with(pkg, opts)?;
            let n = p.package().voxels();
            let (mut d, mut a) = (vec![0f32; n], vec![0f32; n]);
            let mut t0 = Instant::now();
            for l in 0..WARMUP + frames {
                if l == WARMUP {
                    t0 = Instant::now();
                }
                let f = p.next_frame()?;
                if f32 {
                    f.density_f32(&mut d)?;
                    f.attenuation_f32(&mut a)?;
                    black_box((d[0], a[n - 1]));
                } else {
                    black_box((f.density.first(), f.attenuation.first()));
                }
            }
            let s = t0.elapsed().as_secs_f64() / frames as f64;
            if f32 {
                best.1 = best.1.min(s);
            } else {
                best.0 = best.0.min(s);
            }
        }
    }
    Ok(best)
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Compile ffi/examples/bench.c against libcloudloop.a next to the bench binary.
fn build_c(tmp: &Path) -> anyhow::Result<PathBuf> {
    let me = std::env::current_exe().context("locating the bench binary")?;
    let lib = me.with_file_name("libcloudloop.a");
    if !lib.is_file() {
        bail!(
            "{} not found: build it with `cargo build --release -p cloudloop-ffi --lib` (`make \
             bench` does)",
            lib.display()
        );
    }
    let exe = tmp.join("cl-bench");
    let out = Command::new(std::env::var("CC").unwrap_or_else(|_| "cc".into()))
        .args(["-std=c11", "-O2", "-I"])
        .arg(root().join("ffi/include"))
        .arg(root().join("ffi/examples/bench.c"))
        .arg(&lib)
        .args([
            "-lpthread",
            "-ldl",
            "-lm",
            "-lgcc_s",
            "-lrt",
            "-lutil",
            "-o",
        ])
        .arg(&exe)
        .output()
        .context("running the C compiler")?;
    if !out.status.success() {
        bail!("cc bench.c: {}", String::from_utf8_lossy(&out.stderr));
    }
    Ok(exe)
}

fn run(cmd: &mut Command) -> anyhow::Result<String> {
    let out = cmd.output().with_context(|| format!("running {cmd:?}"))?;
    if !out.status.success() {
        bail!("{cmd:?}: {}", String::from_utf8_lossy(&out.stderr));
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

fn field(text: &str, key: &str) -> anyhow::Result<f64> {
    let mut words = text.split_whitespace();
    while let Some(w) = words.next() {
        if w == key {
            return words
                .next()
                .and_then(|v| v.parse().ok())
                .with_context(|| format!("bad {key} in {text:?}"));
        }
    }
    bail!("no {key} in {text:?}")
}

impl Ctx {
    pub fn embed(&mut self, r: &mut Report) -> anyhow::Result<()> {
        let (Some(raw), Some(zstd)) = (self.pkg_raw.clone(), self.pkg_zstd.clone()) else {
            bail!("the workload packages were not baked");
        };
        let side = self.cfg.side;
        let frames = if self.cfg.full { 600 } else { 300 };
        r.section(&format!(
            "embedding: per frame, C API and Python iterator vs the Rust player ({side}^3, seed \
             {SEED}, {frames} frames after {WARMUP}, best of {REPS})"
        ));
        let c = build_c(&self.tmp);
        if let Err(e) = &c {
            r.note(format!("C API rows skipped: {e:#}"));
        }
        let python = std::env::var_os("CLOUDLOOP_PYTHON");
        if python.is_none() {
            r.note("Python rows skipped: CLOUDLOOP_PYTHON is not set (`make bench` sets it)");
        }
        for (name, pkg) in [("zstd", &zstd), ("raw", &raw)] {
            let (rq, rf) = rust_per_frame(pkg, frames)?;
            r.row(
                &format!("Rust player, {name} package (frame / frame + f32 planes)"),
                format!("{} / {}", secs(rq), secs(rf)),
            );
            let args = [
                pkg.display().to_string(),
                SEED.to_string(),
                WARMUP.to_string(),
                frames.to_string(),
                REPS.to_string(),
            ];
            if let Ok(exe) = &c {
                let out = run(Command::new(exe).args(&args))?;
                let (cq, cf) = (field(&out, "next")?, field(&out, "next_f32")?);
                r.goal(
                    &format!("C cl_player_next, {name}"),
                    format!("{} = {:.3}x Rust", secs(cq), cq / rq),
                    "<= 1.05x",
                    cq <= 1.05 * rq,
                );
                r.goal(
                    &format!("C cl_player_next_f32, {name}"),
                    format!("{} = {:.3}x Rust frame + f32", secs(cf), cf / rf),
                    "<= 1.05x",
                    cf <= 1.05 * rf,
                );
            }
            if let Some(py) = &python {
                let script = root().join("python/benchmarks/player.py");
                let out = run(Command::new(py).arg(&script).args(&args))?;
                let json: serde_json::Value = serde_json::from_str(out.trim())
                    .with_context(|| format!("player.py printed {out:?}"))?;
                let get = |k: &str| json[k].as_f64().with_context(|| format!("no {k} in {out}"));
                let (pq, pf) = (get("raw")?, get("f32")?);
                r.goal(
                    &format!("Python iterator + raw arrays, {name}"),
                    format!("{} = {:.2}x Rust", secs(pq), pq / rq),
                    "<= 1.5x",
                    pq <= 1.5 * rq,
                );
                r.row(
                    &format!("Python iterator + f32 arrays, {name}"),
                    format!("{} = {:.2}x Rust frame + f32", secs(pf), pf / rf),
                );
            }
        }
        Ok(())
    }
}
