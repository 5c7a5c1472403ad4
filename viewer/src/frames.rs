//! Where the renderer's frames come from: the player's CPU-blended frames, or (`--gpu-blend`)
//! the two undecoded sources of each crossfade, blended in the shader.

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use cloudloop_format::{ChannelKind, OpenOptions};
use cloudloop_player::{
    ChannelInfo, FrameSpec, Package, Player, PlayerError, PlayerOptions, Schedule, SourcePlane,
};

use crate::gpu::Gpu;
use crate::renderer::Renderer;

/// CPU time of one frame: the player (decode, CRC checks and, for CPU blending, the blend)
/// and the texture upload calls.
#[derive(Debug, Clone, Copy, Default)]
pub struct FrameTimes {
    pub player: Duration,
    pub upload: Duration,
}

/// The frame stream of one package.
#[derive(Debug)]
pub enum Frames {
    /// The player blends crossfades on the CPU (eq. 2, eq. 5/6); one plane pair per frame.
    CpuBlend(Player),
    /// The player's schedule; both sources of a crossfade are uploaded and blended on the GPU.
    GpuBlend {
        pkg: Arc<Package>,
        schedule: Schedule,
        /// [slot][density, attenuation, skylight].
        planes: Box<[[SourcePlane; 3]; 2]>,
        check_crc: bool,
    },
}

impl Frames {
    /// Open the package at `path`: the same seeded walk (`opts.seed`, `opts.start`) either way.
    pub fn open(path: &Path, opts: PlayerOptions, gpu_blend: bool) -> Result<Frames, PlayerError> {
        if !gpu_blend {
            return Ok(Frames::CpuBlend(Player::open_with(path, opts)?));
        }
        let pkg = Package::open_with(
            path,
            OpenOptions {
                mode: opts.read_mode,
                ..OpenOptions::default()
            },
        )?;
        // The player's own walk: the same frames as `Player::open_with(path, opts)`.
        let schedule = Schedule::for_package(&pkg, opts.seed, opts.start).map_err(|source| {
            PlayerError::Schedule {
                path: pkg.path().to_path_buf(),
                source,
            }
        })?;
        Ok(Frames::GpuBlend {
            pkg: Arc::new(pkg),
            schedule,
            planes: Box::default(),
            check_crc: opts.check_raw_crc,
        })
    }

    pub fn package(&self) -> &Package {
        match self {
            Frames::CpuBlend(p) => p.package(),
            Frames::GpuBlend { pkg, .. } => pkg,
        }
    }

    pub fn dims(&self) -> [usize; 3] {
        self.package().dims()
    }

    /// Density and attenuation channels.
    pub fn channels(&self) -> [ChannelInfo; 2] {
        let c = &self.package().meta().channels;
        [c[0], c[1]]
    }

    /// The skylight channel's index and description, where the package has one.
    pub fn skylight(&self) -> Option<(usize, ChannelInfo)> {
        let m = self.package().meta();
        m.channel_index(ChannelKind::Skylight)
            .map(|c| (c, m.channels[c]))
    }

    /// Produce the next output frame into the renderer's texture slots; returns what it shows,
    /// the weight to render slot 0 with (1: slot 0 alone) and the CPU times.
    pub fn next(
        &mut self,
        gpu: &Gpu,
        renderer: &mut Renderer,
    ) -> anyhow::Result<(FrameSpec, f32, FrameTimes)> {
        let mut times = FrameTimes::default();
        let t = Instant::now();
        match self {
            Frames::CpuBlend(player) => {
                let f = player.next_frame()?;
                times.player = t.elapsed();
                let t = Instant::now();
                renderer.upload(gpu, 0, None, [f.density, f.attenuation], f.skylight)?;
                times.upload = t.elapsed();
                Ok((f.spec, 1.0, times))
            }
            Frames::GpuBlend {
                pkg,
                schedule,
                planes,
                check_crc,
            } => {
                let spec = schedule.next_spec();
                let sky_channel = pkg.meta().channel_index(ChannelKind::Skylight);
                pkg.check_unchanged()?;
                for (slot, frame) in [(0, Some(spec.a)), (1, spec.b)] {
                    let Some(frame) = frame else { continue };
                    if renderer.resident(slot) == Some(frame) {
                        continue;
                    }
                    let t = Instant::now();
                    let [pd, pa, ps] = &mut planes[slot];
                    let d = pd.read(pkg, frame, 0, *check_crc)?;
                    let a = pa.read(pkg, frame, 1, *check_crc)?;
                    let s = match sky_channel {
                        Some(c) => Some(ps.read(pkg, frame, c, *check_crc)?),
                        None => None,
                    };
                    times.player += t.elapsed();
                    let t = Instant::now();
                    renderer.upload(gpu, slot, Some(frame), [d, a], s)?;
                    times.upload += t.elapsed();
                }
                let w = if spec.b.is_some() { spec.w } else { 1.0 };
                Ok((spec, w, times))
            }
        }
    }
}
