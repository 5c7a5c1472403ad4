//! `cloudloop-view`: render a `.cloudloop` package on the GPU, in a window or headless.
//!
//! The front ends of the renderer library `cloudloop-gpu`: the command line (here), offscreen
//! PNG frames ([`headless`]) and the interactive window ([`window`], winit). The view (camera,
//! settings, the notes about the package) is `cloudloop_preview::view_for`'s, the one
//! `cloudloop-play render` uses, so both renderers show the same image. Errors print
//! `cloudloop-view: error: <message>` and exit 1 (usage errors exit 2); no adapter is such an
//! error, naming what to install.
#![forbid(unsafe_code)]
#![deny(clippy::print_stdout, clippy::print_stderr)]

mod headless;
mod window;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use cloudloop_cli::paths::{is_numbered, prepare_frame_dir};
use cloudloop_cli::{note, parse_size, Usage};
use cloudloop_gpu::{Frames, Gpu, Params, Renderer};
use cloudloop_player::{BlendMode, PlayerOptions};
use cloudloop_preview::cli::ViewArgs;
use cloudloop_preview::{view_for, view_notes};

#[derive(Debug, Parser)]
#[command(
    name = "cloudloop-view",
    version,
    about = "Render the endless cloud of a cloudloop package on the GPU (window or headless)"
)]
struct Cli {
    /// The package.
    package: PathBuf,
    /// Render offscreen into PNG files instead of opening a window.
    #[arg(long)]
    headless: bool,
    /// Headless: output frames to render (at least 1).
    #[arg(long, default_value_t = 120)]
    frames: u64,
    /// Image size (headless) or initial window size, at most 16384 per side.
    #[arg(long, value_parser = parse_size, default_value = "512x512")]
    size: (usize, usize),
    /// Headless: folder for frame_000000.png, ... (created; refused when it holds frame_N.png
    /// files of an earlier run, unless --force). Without it nothing is written.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Delete the frame_N.png files of an earlier run in --out first.
    #[arg(long)]
    force: bool,
    /// Seed of the random walk.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Source frame of output frame 0.
    #[arg(long, default_value_t = 0)]
    start: u32,
    /// Blend crossfades on the GPU: upload both source frames, blend in the shader.
    #[arg(long)]
    gpu_blend: bool,
    /// Attenuation blend in crossfades: linear (eq. 6) or exact (eq. 5).
    #[arg(long, default_value = "linear")]
    blend: BlendMode,
    #[command(flatten)]
    view: ViewArgs,
    /// Window: close after this many seconds (and print the frames shown).
    #[arg(long, value_name = "SECONDS")]
    exit_after: Option<f64>,
    /// Window: output frames per second of the animation (+/- change it).
    #[arg(long, default_value_t = 24.0)]
    fps: f64,
}

fn run(a: Cli) -> Result<ExitCode> {
    let (width, height) = a.size;
    cloudloop_preview::check_image_size(width, height)
        .map_err(|e| Usage(format!("--size {width}x{height}: {e}")))?;
    if a.headless && a.frames == 0 {
        return Err(Usage("--frames must be at least 1".into()).into());
    }
    if let Some(s) = a.exit_after {
        if !(s.is_finite() && s > 0.0) {
            return Err(Usage(format!("--exit-after {s} must be a positive number")).into());
        }
    }
    if !(a.fps.is_finite() && a.fps > 0.0) {
        return Err(Usage(format!("--fps {} must be a positive number", a.fps)).into());
    }
    cloudloop_cli::paths::check_input_file(&a.package)?;
    cloudloop_cli::sigbus::install("cloudloop-view", &a.package);
    let opts = PlayerOptions {
        seed: a.seed,
        start: a.start,
        blend: a.blend,
        ..PlayerOptions::default()
    };
    let frames = Frames::open(&a.package, opts, a.gpu_blend)?;
    let dims = frames.dims();
    let meta = frames.package().meta().clone();
    let (camera, settings) = view_for(&meta, &a.view.options(a.size));
    // The notes of `cloudloop-play render`, printed once the view runs.
    let notes = view_notes(&meta, &settings, true);
    let print_notes = || {
        for n in &notes {
            note!("{}", n.message("cloudloop-view", &a.package, "view"));
        }
    };
    let params =
        Params::new(dims, meta.voxel_size, &camera, &settings, a.blend).context("invalid view")?;
    if !a.headless {
        print_notes();
        return window::run(window::WindowOptions {
            frames,
            camera,
            settings,
            voxel_size: meta.voxel_size,
            blend: a.blend,
            exit_after: a.exit_after,
            fps: a.fps,
        });
    }
    if let Some(dir) = &a.out {
        let ours = |n: &str| is_numbered(n, "frame_", &["png"]);
        prepare_frame_dir("--out", dir, ours, a.force, &[&a.package])?;
    }
    let gpu = Gpu::headless()?;
    note!("adapter: {}", gpu.adapter_name());
    print_notes();
    let mut renderer = Renderer::new(&gpu, dims, frames.channels(), params)?;
    note!("textures: {}", renderer.texture_formats());
    let mut frames = frames;
    let s = headless::run(&gpu, &mut frames, &mut renderer, a.frames, a.out.as_deref())?;
    let gpu_line = match s.gpu_ms {
        Some(ms) => format!("GPU {ms:.3} ms/frame (timestamp queries)"),
        None => format!(
            "GPU {:.3} ms/frame (wall time, no timestamp queries)",
            s.render_wall_ms
        ),
    };
    note!(
        "{} frames ({} crossfades, {} blend) at {width}x{height}: {gpu_line}; render+readback \
         wall {:.3} ms/frame; player CPU {:.3} ms/frame; upload {:.3} ms/frame; PNG {:.3} ms/frame",
        s.frames,
        s.crossfades,
        if a.gpu_blend { "GPU" } else { "CPU" },
        s.render_wall_ms,
        s.player_ms,
        s.upload_ms,
        s.write_ms
    );
    Ok(ExitCode::SUCCESS)
}

fn main() -> ExitCode {
    let args = Cli::parse();
    cloudloop_cli::main("cloudloop-view", || run(args))
}
