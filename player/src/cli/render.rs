//! `render`: stream the endless sequence through the preview renderer into PNGs (and a GIF).
//!
//! Checked before anything is allocated or written: `--size` within
//! [`cloudloop_preview::MAX_IMAGE_SIDE`] per side, `--frames` at least 1, `--gif` named .gif
//! and not the package, `--out` holding no frame_N.png of an earlier run (unless `--force`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use cloudloop_cli::image::{write_png, GifWriter};
use cloudloop_cli::paths::{
    check_outputs, is_numbered, prepare_frame_dir, reject_dash, require_extension,
};
use cloudloop_cli::{note, parse_size, Usage};
use cloudloop_player::{Player, PlayerOptions};
use cloudloop_preview::cli::ViewArgs;
use cloudloop_preview::{view_for, view_notes, Lighting, RenderScratch, Volume};

use super::stream::BlendArg;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LightingArg {
    /// Use the package's precomputed sun attenuation L (the paper's method).
    Precomputed,
    /// March toward the sun at every sample (the baseline without precomputation).
    Raymarch,
}

#[derive(Debug, clap::Args)]
pub struct RenderArgs {
    /// The package.
    pub package: PathBuf,
    /// Output frames to render (at least 1).
    #[arg(long, default_value_t = 120)]
    pub frames: u64,
    /// Seed of the random walk.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Source frame of output frame 0.
    #[arg(long, default_value_t = 0)]
    pub start: u32,
    /// Image size, at most 16384 pixels per side.
    #[arg(long, value_parser = parse_size, default_value = "256x256")]
    pub size: (usize, usize),
    /// Folder for frame_000000.png, ... (created). A DIR that already holds frame_N.png files
    /// is refused unless --force.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Delete the frame_N.png files of an earlier run in --out first (other files are kept).
    #[arg(long)]
    pub force: bool,
    /// Sun lighting: the package's precomputed L, or a ray march toward the sun per sample
    /// (with the camera rays' --step).
    #[arg(long, value_enum, default_value_t = LightingArg::Precomputed)]
    pub lighting: LightingArg,
    /// Attenuation blend in crossfades (precomputed lighting).
    #[arg(long, value_enum, default_value_t = BlendArg::Linear)]
    pub blend: BlendArg,
    /// Also write an animated GIF of the sequence.
    #[arg(long, value_name = "FILE.gif")]
    pub gif: Option<PathBuf>,
    /// GIF frame rate.
    #[arg(long, default_value_t = 25)]
    pub fps: u16,
    #[command(flatten)]
    pub view: ViewArgs,
    /// Write no PNGs (only the GIF and the timing).
    #[arg(long)]
    pub no_png: bool,
}

fn is_frame_file(name: &str) -> bool {
    is_numbered(name, "frame_", &["png"])
}

pub fn run(a: &RenderArgs) -> Result<ExitCode> {
    let (width, height) = a.size;
    if a.fps == 0 {
        return Err(Usage("--fps must be at least 1".into()).into());
    }
    if a.frames == 0 {
        return Err(
            Usage("--frames must be at least 1 (an animation needs a frame)".into()).into(),
        );
    }
    cloudloop_preview::settings::check_image_size(width, height)
        .map_err(|e| Usage(format!("--size {width}x{height}: {e}")))?;
    let rgb_len = width
        .checked_mul(height)
        .and_then(|p| p.checked_mul(3))
        .ok_or_else(|| Usage(format!("--size {width}x{height} is too large")))?;
    if let Some(g) = &a.gif {
        reject_dash("--gif", g)?;
        require_extension("--gif", g, "gif")?;
        check_outputs(&[("the package", &a.package)], &[("--gif", g)])?;
    }
    let opts = PlayerOptions {
        seed: a.seed,
        start: a.start,
        blend: a.blend.into(),
        ..PlayerOptions::default()
    };
    let mut player = Player::open_with(&a.package, opts)?;
    let meta = player.package().meta().clone();
    let dims = player.dims();
    let (camera, settings) = view_for(&meta, &a.view.options(a.size));
    let precomputed = a.lighting == LightingArg::Precomputed;
    for n in view_notes(&meta, &settings, precomputed) {
        note!("{}", n.message("cloudloop-play", &a.package, "render"));
    }
    let has_sky = player.skylight_channel().is_some();
    if a.no_png {
        cloudloop_cli::create_dir_all(&a.out)?;
    } else {
        let mut others: Vec<&std::path::Path> = vec![&a.package];
        others.extend(a.gif.as_deref());
        prepare_frame_dir("--out", &a.out, is_frame_file, a.force, &others)?;
    }
    let mut gif = match &a.gif {
        Some(p) => {
            if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
                cloudloop_cli::create_dir_all(dir)?;
            }
            Some(GifWriter::create(p, width, height, (100 / a.fps).max(1))?)
        }
        None => None,
    };
    let voxels = dims.iter().product::<usize>();
    let mut density = vec![0f32; voxels];
    let mut atten = vec![0f32; voxels];
    let mut sky = vec![
        0f32;
        if has_sky && settings.sky_light {
            voxels
        } else {
            0
        }
    ];
    let mut rgb = vec![0u8; rgb_len];
    let mut scratch = RenderScratch::new();
    let (mut t_play, mut t_render, mut t_write) = (Duration::ZERO, Duration::ZERO, Duration::ZERO);
    let mut crossfades = 0u64;
    for _ in 0..a.frames {
        let t = Instant::now();
        let f = player.next_frame()?;
        crossfades += f.spec.is_crossfade() as u64;
        let l = f.spec.frame;
        f.density_f32(&mut density)?;
        if a.lighting == LightingArg::Precomputed {
            f.attenuation_f32(&mut atten)?;
        }
        let sky_plane = !sky.is_empty() && f.skylight_f32(&mut sky)?;
        t_play += t.elapsed();
        let t = Instant::now();
        let lighting = match a.lighting {
            LightingArg::Precomputed => Lighting::Precomputed(&atten),
            LightingArg::Raymarch => Lighting::Raymarch {
                step: settings.step,
            },
        };
        let volume = Volume {
            density: &density,
            dims,
            voxel_size: meta.voxel_size,
            skylight: sky_plane.then_some(&sky[..]),
        };
        scratch
            .render(volume, &camera, lighting, &settings, &mut rgb)
            .with_context(|| format!("cannot render frame {l}"))?;
        t_render += t.elapsed();
        let t = Instant::now();
        if !a.no_png {
            let p = a.out.join(format!("frame_{l:06}.png"));
            write_png(&p, width, height, &rgb)?;
        }
        if let (Some(g), Some(p)) = (&mut gif, &a.gif) {
            g.add_frame(&rgb)
                .with_context(|| format!("cannot write {}", p.display()))?;
        }
        t_write += t.elapsed();
    }
    if let Some(g) = gif {
        g.commit()?;
    }
    let n = a.frames.max(1) as f64;
    let ms = |d: Duration| d.as_secs_f64() * 1e3 / n;
    note!(
        "cloudloop-play: rendered {} frames {width}x{height} ({crossfades} crossfades), lighting {:?}",
        a.frames, a.lighting
    );
    note!(
        "  play (decode + blend + dequantize) {:8.2} ms/frame\n  render                             {:8.2} ms/frame\n  png/gif encode                     {:8.2} ms/frame",
        ms(t_play),
        ms(t_render),
        ms(t_write)
    );
    if !a.no_png {
        note!("  frames in {}", a.out.display());
    }
    if let Some(p) = &a.gif {
        note!("  animation {}", p.display());
    }
    Ok(ExitCode::SUCCESS)
}
