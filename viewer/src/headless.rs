//! Headless rendering: N output frames into an offscreen image, each read back and written as
//! `frame_%06d.png` (atomically, through `cloudloop-cli`), with the time per frame of each stage.

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

use cloudloop_gpu::{Frames, Gpu, Renderer};

/// Per-frame averages of a headless run.
#[derive(Debug, Clone, Copy, Default)]
pub struct HeadlessStats {
    pub frames: u64,
    pub crossfades: u64,
    /// CPU time in the player (decode, checks, and the blend when the CPU blends).
    pub player_ms: f64,
    /// CPU time of the texture upload calls.
    pub upload_ms: f64,
    /// GPU time of the bricks and march passes (timestamp queries), when available. Like
    /// `render_wall_ms`, averaged over the frames after the first when there are several: the
    /// first dispatch also compiles the shaders on some drivers (lavapipe).
    pub gpu_ms: Option<f64>,
    /// Wall time from submit until the image is read back (render + copy + wait).
    pub render_wall_ms: f64,
    /// Wall time of the PNG encoding and writing.
    pub write_ms: f64,
}

/// Render `frames` output frames; with `out`, write each as `out/frame_%06d.png` (named by the
/// output frame number).
pub fn run(
    gpu: &Gpu,
    source: &mut Frames,
    renderer: &mut Renderer,
    frames: u64,
    out: Option<&Path>,
) -> Result<HeadlessStats> {
    let [w, h] = renderer.size();
    let mut rgb = Vec::new();
    let (mut player, mut upload, mut wall, mut write) = (
        Duration::ZERO,
        Duration::ZERO,
        Duration::ZERO,
        Duration::ZERO,
    );
    let mut gpu_ms = 0.0;
    let mut timed = true;
    let mut crossfades = 0;
    // GPU and render times of the frames after the first (all of them for a single frame).
    let skip = u64::from(frames > 1);
    for i in 0..frames {
        let (spec, weight, times) = source.next(gpu, renderer)?;
        crossfades += u64::from(spec.is_crossfade());
        player += times.player;
        upload += times.upload;
        let t = Instant::now();
        renderer.render(gpu, weight, true);
        renderer
            .read_rgb(gpu, &mut rgb)
            .with_context(|| format!("frame {}", spec.frame))?;
        let elapsed = t.elapsed();
        let ms = renderer.gpu_ms(gpu)?;
        if i >= skip {
            wall += elapsed;
            match ms {
                Some(ms) => gpu_ms += ms,
                None => timed = false,
            }
        }
        if let Some(dir) = out {
            let t = Instant::now();
            let p = dir.join(format!("frame_{:06}.png", spec.frame));
            cloudloop_cli::image::write_png(&p, w as usize, h as usize, &rgb)?;
            write += t.elapsed();
        }
    }
    let n = frames.max(1) as f64;
    let ms = |d: Duration| d.as_secs_f64() * 1e3 / n;
    let rendered = (frames - skip).max(1) as f64;
    Ok(HeadlessStats {
        frames,
        crossfades,
        player_ms: ms(player),
        upload_ms: ms(upload),
        gpu_ms: timed.then_some(gpu_ms / rendered),
        render_wall_ms: wall.as_secs_f64() * 1e3 / rendered,
        write_ms: ms(write),
    })
}
