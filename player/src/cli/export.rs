//! `export`: distances (.npy), transitions (.json), one frame channel (.npy), a heatmap (.png).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use cloudloop_cli::image::write_png;
use cloudloop_cli::npy::{write_npy, zyx};
use cloudloop_cli::output::print_stdout;
use cloudloop_cli::paths::{check_outputs, reject_dash, require_extension};
use cloudloop_format::{Package, TransitionTable, TransitionsExport};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ChannelArg {
    Density,
    Attenuation,
    /// The sky visibility S (packages baked with `--skylight N`).
    Skylight,
}

#[derive(Debug, clap::Args)]
#[command(group(
    clap::ArgGroup::new("what")
        .required(true)
        .multiple(true)
        .args(["distances", "transitions", "frame", "heatmap"])
))]
pub struct ExportArgs {
    /// The package.
    pub package: PathBuf,
    /// The distance matrix D (eq. 1) as an n×n float64 .npy.
    #[arg(long, value_name = "OUT.npy")]
    pub distances: Option<PathBuf>,
    /// The transition table as JSON (`-`: stdout).
    #[arg(long, value_name = "OUT.json")]
    pub transitions: Option<PathBuf>,
    /// Source frame to export (with --channel and --out).
    #[arg(long, requires = "out")]
    pub frame: Option<u32>,
    /// Channel of --frame.
    #[arg(long, value_enum, default_value_t = ChannelArg::Density)]
    pub channel: ChannelArg,
    /// Output of --frame: float32 .npy, dequantized, shape (nz, ny, nx).
    #[arg(long, value_name = "OUT.npy", requires = "frame")]
    pub out: Option<PathBuf>,
    /// The distance matrix as a PNG image (name ending in .png), kept transitions marked.
    #[arg(long, value_name = "OUT.png")]
    pub heatmap: Option<PathBuf>,
}

/// Whether `--transitions` names stdout.
fn is_stdout(p: &Path) -> bool {
    p.as_os_str() == "-"
}

/// Refuse outputs that cannot be written as asked, before the package is even opened: `-` for
/// anything but `--transitions`, a heatmap not named .png, an output that is the package, two
/// outputs naming one file.
fn check_paths(a: &ExportArgs) -> Result<()> {
    let mut outputs: Vec<(&str, &Path)> = Vec::new();
    if let Some(p) = &a.distances {
        reject_dash("--distances", p)?;
        outputs.push(("--distances", p));
    }
    if let Some(p) = a.transitions.as_deref().filter(|p| !is_stdout(p)) {
        outputs.push(("--transitions", p));
    }
    if let Some(p) = &a.out {
        reject_dash("--out", p)?;
        outputs.push(("--out", p));
    }
    if let Some(p) = &a.heatmap {
        reject_dash("--heatmap", p)?;
        require_extension("--heatmap", p, "png")?;
        outputs.push(("--heatmap", p));
    }
    check_outputs(&[("the package", &a.package)], &outputs)
}

pub fn run(a: &ExportArgs) -> Result<ExitCode> {
    check_paths(a)?;
    let pkg = Package::open(&a.package)?;
    let n = pkg.frames();
    if let Some(out) = &a.distances {
        write_npy(out, &[n as u64, n as u64], &pkg.distances())?;
    }
    if let Some(out) = &a.transitions {
        let j = TransitionsExport::of(&pkg);
        if is_stdout(out) {
            let text = serde_json::to_string_pretty(&j).context("cannot encode the transitions")?;
            print_stdout(&format!("{text}\n"))?;
        } else {
            cloudloop_cli::write_json_pretty(out, &j)?;
        }
    }
    if let (Some(f), Some(out)) = (a.frame, &a.out) {
        export_frame(&pkg, f, a.channel, out)?;
    }
    if let Some(out) = &a.heatmap {
        let (size, rgb) = heatmap(&pkg.distances(), n, pkg.transitions())
            .with_context(|| format!("{}: cannot draw a heatmap", a.package.display()))?;
        write_png(out, size, size, &rgb)?;
    }
    Ok(ExitCode::SUCCESS)
}

fn export_frame(pkg: &Package, f: u32, ch: ChannelArg, out: &Path) -> Result<()> {
    let n = pkg.frames();
    if f as usize >= n {
        bail!(
            "{}: frame {f} does not exist (the package has frames 0..{n})",
            pkg.path().display()
        );
    }
    let c = match ch {
        ChannelArg::Density => 0,
        ChannelArg::Attenuation => 1,
        ChannelArg::Skylight => pkg
            .meta()
            .channel_index(cloudloop_format::ChannelKind::Skylight)
            .with_context(|| {
                format!(
                    "{}: the package has no skylight channel (bake it with --skylight N)",
                    pkg.path().display()
                )
            })?,
    };
    let values = cloudloop_player::player::source_plane_f32(pkg, f as usize, c)?;
    write_npy(out, &zyx(pkg.dims()), &values)
}

/// Largest heatmap side in pixels.
const MAX_SIDE: usize = 16384;

/// The distance matrix as an RGB image of `n·s` × `n·s` pixels, s = ceil(256 / n) (at least
/// 256 px): gray = D_ij / max D (dark = similar), kept leaps i → j of component rows in red,
/// "no leap" choices in green. Non-finite distances draw white.
pub fn heatmap(d: &[f64], n: usize, t: &TransitionTable) -> Result<(usize, Vec<u8>)> {
    if n == 0 || d.len() != n * n {
        bail!("distance matrix of {} values for {n} frames", d.len());
    }
    let s = 256usize.div_ceil(n).max(1);
    let side = n * s;
    if side > MAX_SIDE {
        bail!("{n} frames make a {side}-pixel image, over the limit of {MAX_SIDE}");
    }
    let max = d
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0f64, f64::max);
    let mut cells = vec![[0u8; 3]; n * n];
    for (cell, &v) in cells.iter_mut().zip(d) {
        let g = if !v.is_finite() {
            255
        } else if max > 0.0 {
            (v.max(0.0) / max * 255.0).round() as u8
        } else {
            0
        };
        *cell = [g; 3];
    }
    for (i, row) in t
        .rows
        .iter()
        .enumerate()
        .filter(|(i, _)| t.in_component[*i])
    {
        for &j in &row.targets {
            let j = j as usize;
            if j < n {
                cells[i * n + j] = if j == i { [40, 255, 80] } else { [255, 40, 40] };
            }
        }
    }
    let mut rgb = vec![0u8; side * side * 3];
    for (y, line) in rgb.chunks_exact_mut(side * 3).enumerate() {
        let i = y / s;
        for (x, px) in line.chunks_exact_mut(3).enumerate() {
            px.copy_from_slice(&cells[i * n + x / s]);
        }
    }
    Ok((side, rgb))
}

#[cfg(test)]
mod tests {
    use super::*;
    use cloudloop_format::TransitionRow;

    #[test]
    fn heatmap_scales_and_marks() {
        let n = 10;
        let d: Vec<f64> = (0..n * n)
            .map(|k| ((k / n) as f64 - (k % n) as f64).abs())
            .collect();
        let mut t = TransitionTable {
            rows: vec![TransitionRow::default(); n],
            in_component: vec![false; n],
            reachable_frames: 0,
        };
        t.in_component[5] = true;
        t.rows[5] = TransitionRow {
            targets: vec![2, 5],
            probs: vec![0.5, 0.5],
        };
        let (side, rgb) = heatmap(&d, n, &t).unwrap();
        assert_eq!(side, 260); // 26 px per cell
        let px = |x: usize, y: usize| &rgb[(y * side + x) * 3..][..3];
        assert_eq!(px(0, 0), [0, 0, 0]); // D_00 = 0
        assert_eq!(px(259, 0), [255, 255, 255]); // D_09 = max
        assert_eq!(px(2 * 26 + 3, 5 * 26 + 25), [255, 40, 40]); // leap 5 -> 2
        assert_eq!(px(5 * 26, 5 * 26), [40, 255, 80]); // stay 5 -> 5
        assert_eq!(px(3 * 26, 0), [85, 85, 85]); // D_03 = 3/9
        assert!(heatmap(&d[1..], n, &t).is_err());
    }
}
