//! Where the renderer's frames come from: the player's CPU-blended frames, or (`--gpu-blend`)
//! the two undecoded sources of each crossfade, blended in the shader.

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use cloudloop_player::{
    ChannelInfo, FrameSpec, Package, Player, PlayerError, PlayerOptions, Schedule, SourcePlane,
};

use crate::device::{Gpu, GpuError};
use crate::renderer::Renderer;
use crate::textures::{frame_planes, package_channels, PerChannel};

/// What can stop a frame: the player (a damaged chunk, the package changed on disk) or the GPU.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    #[error(transparent)]
    Player(#[from] PlayerError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
}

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
    /// The player blends crossfades on the CPU (eq. 2, eq. 5/6); one plane set per frame.
    CpuBlend(Player),
    /// The player's schedule; both sources of a crossfade are uploaded and blended on the GPU.
    GpuBlend {
        pkg: Arc<Package>,
        schedule: Schedule,
        /// [slot][channel of [`crate::CHANNELS`]].
        planes: Box<[PerChannel<SourcePlane>; 2]>,
        check_crc: bool,
    },
}

impl Frames {
    /// Open the package at `path`: the same seeded walk (`opts.seed`, `opts.start`) either way.
    pub fn open(path: &Path, opts: PlayerOptions, gpu_blend: bool) -> Result<Frames, PlayerError> {
        if !gpu_blend {
            return Ok(Frames::CpuBlend(Player::open_with(path, opts)?));
        }
        let pkg = opts.open_package(path)?;
        // The player's own walk: the same frames as `Player::open_with(path, opts)`.
        let schedule = opts.schedule(&pkg)?;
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

    /// The package's description of each channel of [`crate::CHANNELS`] (`None` where it
    /// lacks it): what [`Renderer::new`] takes.
    pub fn channels(&self) -> PerChannel<Option<ChannelInfo>> {
        package_channels(self.package().meta()).map(|c| c.map(|(_, info)| info))
    }

    /// Produce the next output frame into the renderer's texture slots; returns what it shows,
    /// the weight to render slot 0 with (1: slot 0 alone) and the CPU times.
    pub fn next(
        &mut self,
        gpu: &Gpu,
        renderer: &mut Renderer,
    ) -> Result<(FrameSpec, f32, FrameTimes), FrameError> {
        let mut times = FrameTimes::default();
        let t = Instant::now();
        match self {
            Frames::CpuBlend(player) => {
                let f = player.next_frame()?;
                times.player = t.elapsed();
                let t = Instant::now();
                renderer.upload(gpu, 0, None, frame_planes(&f))?;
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
                let channels = package_channels(pkg.meta());
                pkg.check_unchanged().map_err(PlayerError::from)?;
                for (slot, frame) in [(0, Some(spec.a)), (1, spec.b)] {
                    let Some(frame) = frame else { continue };
                    if renderer.resident(slot) == Some(frame) {
                        continue;
                    }
                    let t = Instant::now();
                    let mut read: PerChannel<Option<&[u8]>> = Default::default();
                    for ((out, plane), ch) in
                        read.iter_mut().zip(planes[slot].iter_mut()).zip(&channels)
                    {
                        if let Some((c, _)) = ch {
                            *out = Some(plane.read(pkg, frame, *c, *check_crc)?);
                        }
                    }
                    times.player += t.elapsed();
                    let t = Instant::now();
                    renderer.upload(gpu, slot, Some(frame), read)?;
                    times.upload += t.elapsed();
                }
                let w = if spec.b.is_some() { spec.w } else { 1.0 };
                Ok((spec, w, times))
            }
        }
    }
}
