//! The GPU viewer section: `cloudloop-view --headless` (a child process, on whatever Vulkan/GL
//! adapter the machine has: lavapipe on a CPU-only machine) against the CPU preview renderer at
//! 512², on a 128³ synthetic package and on the shipped sample, in the same run; and the
//! player's CPU time per frame when the CPU blends crossfades vs `--gpu-blend`.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use anyhow::{bail, Context};
use cloudloop_player::{Player, PlayerOptions};
use cloudloop_preview::{view_for, Lighting, RenderScratch, ViewOptions, Volume};

use crate::child;
use crate::limits::best_of;
use crate::report::{secs, Report};

const SIZE: usize = 512;
const SEED: u64 = 7;

/// What one headless run printed.
#[derive(Debug, Clone, Default)]
struct ViewRun {
    adapter: String,
    /// GPU ms/frame (timestamps, or wall time), frames after the first.
    gpu_ms: f64,
    timestamps: bool,
    player_ms: f64,
    upload_ms: f64,
    crossfades: u64,
}

/// The number after `key` in `text` (e.g. "...: GPU 1.25 ms/frame": key ": GPU ").
fn number_after(text: &str, key: &str) -> Option<f64> {
    let rest = &text[text.find(key)? + key.len()..];
    rest.split_whitespace().next()?.parse().ok()
}

fn parse(stderr: &str) -> Option<ViewRun> {
    let adapter = stderr
        .lines()
        .find_map(|l| l.strip_prefix("adapter: "))?
        .to_string();
    let summary = stderr.lines().find(|l| l.contains(" frames ("))?;
    Some(ViewRun {
        adapter,
        gpu_ms: number_after(summary, ": GPU ")?,
        timestamps: summary.contains("timestamp queries)"),
        player_ms: number_after(summary, "player CPU ")?,
        upload_ms: number_after(summary, "upload ")?,
        crossfades: number_after(summary, "frames (")? as u64,
    })
}

fn view(
    bin: &Path,
    pkg: &Path,
    frames: u64,
    size: usize,
    extra: &[&str],
) -> anyhow::Result<ViewRun> {
    let mut cmd = Command::new(bin);
    cmd.arg(pkg)
        .args(["--headless", "--frames", &frames.to_string()])
        .args([
            "--size",
            &format!("{size}x{size}"),
            "--seed",
            &SEED.to_string(),
        ])
        .args(extra);
    let run = child::run_measured(&mut cmd)?;
    if !run.success {
        bail!(
            "cloudloop-view failed ({}): {}",
            run.exit,
            run.stderr.trim()
        );
    }
    parse(&run.stderr)
        .with_context(|| format!("cannot read cloudloop-view's summary:\n{}", run.stderr))
}

/// Best-of CPU preview render time of output frame 0 of the walk (seed 7), the viewer's
/// default view.
fn cpu_render(pkg: &Path) -> anyhow::Result<f64> {
    let opts = PlayerOptions {
        seed: SEED,
        ..PlayerOptions::default()
    };
    let mut p = Player::open_with(pkg, opts)?;
    let dims = p.dims();
    let meta = p.package().meta().clone();
    let n: usize = dims.iter().product();
    let (mut d, mut l, mut s) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
    let f = p.next_frame()?;
    f.density_f32(&mut d)?;
    f.attenuation_f32(&mut l)?;
    // The sky visibility where the package has it (else S = 1), as the viewer.
    let has_sky = f.skylight_f32(&mut s)?;
    let view = ViewOptions {
        width: SIZE,
        height: SIZE,
        ..ViewOptions::default()
    };
    let (cam, settings) = view_for(&meta, &view);
    let vol = Volume {
        density: &d,
        dims,
        voxel_size: meta.voxel_size,
        skylight: has_sky.then_some(&s[..]),
    };
    let mut scratch = RenderScratch::new();
    let mut rgb = vec![0u8; SIZE * SIZE * 3];
    let mut err = None;
    let t = best_of(2, Duration::from_millis(500), || {
        if let Err(e) = scratch.render(vol, &cam, Lighting::Precomputed(&l), &settings, &mut rgb) {
            err = Some(e);
        }
    });
    if let Some(e) = err {
        bail!("rendering {}: {e}", pkg.display());
    }
    Ok(t)
}

/// Frames of the 128³ synthetic package the section bakes for itself.
const SYNTH_FRAMES: usize = 12;

/// The section on its own inputs: a 128³ synthetic package (baked here) and the shipped
/// samples `mantaflow-steady` and `mantaflow-cumulus` that `samples` has.
pub fn run(r: &mut Report, bake: &Path, tmp: &Path, samples: Option<&Path>) -> anyhow::Result<()> {
    let bin = child::sibling_binary("cloudloop-view").ok();
    let side = 128;
    let dir = tmp.join("viewer-128");
    let (paths, _) = crate::synthetic::write_sequence(&dir, side, SYNTH_FRAMES, 0)?;
    let synth = tmp.join("viewer-128.cloudloop");
    child::bake(bake, &paths, &synth, &child::raw_args([side; 3]))?;
    let mut packages = vec![(format!("synthetic {SYNTH_FRAMES} x {side}^3"), synth)];
    for name in ["mantaflow-steady", "mantaflow-cumulus"] {
        let Some(src) = samples.map(|d| d.join(name)).filter(|p| p.is_dir()) else {
            continue;
        };
        let pkg = tmp.join(format!("viewer-{name}.cloudloop"));
        child::bake(bake, &[src], &pkg, &[])?;
        packages.push((format!("samples/{name}"), pkg));
    }
    section(r, bin, &packages)
}

/// The section. `packages`: (label, package) pairs; `bin` the viewer, when built.
pub fn section(
    r: &mut Report,
    bin: Option<PathBuf>,
    packages: &[(String, PathBuf)],
) -> anyhow::Result<()> {
    let Some(bin) = bin else {
        r.row("cloudloop-view", "not built: section skipped");
        return Ok(());
    };
    for (label, pkg) in packages {
        let gpu = match view(&bin, pkg, 6, SIZE, &[]) {
            Ok(g) => g,
            Err(e) => {
                r.row(label, format!("skipped: {e:#}"));
                continue;
            }
        };
        let cpu = cpu_render(pkg)?;
        r.row(
            &format!("{label}, {SIZE}x{SIZE}"),
            format!(
                "GPU {:>9}/frame ({}), CPU preview {:>9}/frame ({} threads): CPU/GPU {:.2}",
                secs(gpu.gpu_ms * 1e-3),
                if gpu.timestamps {
                    "timestamp queries"
                } else {
                    "wall time"
                },
                secs(cpu),
                rayon::current_num_threads(),
                cpu / (gpu.gpu_ms * 1e-3)
            ),
        );
        r.row("  adapter", &gpu.adapter);
        // The player's CPU time per frame: long enough for several crossfades, tiny images.
        let frames = 96;
        let c = view(&bin, pkg, frames, 64, &[])?;
        let g = view(&bin, pkg, frames, 64, &["--gpu-blend"])?;
        r.row(
            "  player CPU per frame",
            format!(
                "CPU blend {}, --gpu-blend {} ({} crossfades in {frames} frames; upload calls {} / {})",
                secs(c.player_ms * 1e-3),
                secs(g.player_ms * 1e-3),
                c.crossfades,
                secs(c.upload_ms * 1e-3),
                secs(g.upload_ms * 1e-3)
            ),
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_viewer_summary_is_parsed() {
        let s = "adapter: llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan, llvmpipe Mesa 22.3.6)\n\
                 6 frames (2 crossfades, GPU blend) at 512x512: GPU 412.949 ms/frame (timestamp \
                 queries); render+readback wall 417.542 ms/frame; player CPU 1.237 ms/frame; \
                 upload 0.096 ms/frame; PNG 0.000 ms/frame\n";
        let v = parse(s).expect("parsed");
        assert!(v.adapter.starts_with("llvmpipe"));
        assert_eq!(v.gpu_ms, 412.949);
        assert!(v.timestamps);
        assert_eq!(v.player_ms, 1.237);
        assert_eq!(v.upload_ms, 0.096);
        assert_eq!(v.crossfades, 2);
        assert!(parse("adapter: x\n").is_none());
    }
}
