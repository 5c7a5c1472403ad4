//! Frame production: the [`Schedule`] turned into voxel planes.
//!
//! * Plain frames of a raw package are borrowed straight from the memory map
//!   ([`Package::plane_bytes`], zero copy), after one [`Package::check_unchanged`] per frame (the
//!   file's length, mtime and ctime as at open) and, with [`PlayerOptions::check_raw_crc`]
//!   (default), a CRC-32 check of the plane's chunks the first time they are shown
//!   ([`Package::check_chunk`] remembers a chunk that passed while the file is unchanged).
//! * zstd (or mixed) planes are decoded chunk by chunk, in parallel, into reusable buffers with
//!   one reusable [`cloudloop_format::Decoder`] per chunk slot; decoding checks each chunk's CRC.
//! * Crossfades blend the two sources' quantized bytes ([`crate::blend`]): density by eq. 2,
//!   attenuation by eq. 6 (linear, default) or eq. 5 ([`BlendMode::Exact`]).
//!
//! # No allocation in steady state
//!
//! Every buffer, decoder and exact-blend table is created on first use and kept. Parallel work
//! runs on the player's own rayon pool, and the whole frame is produced *on a worker of that
//! pool*: the calling thread hands its reusable state to a long-lived service job through a
//! mutex and two condition variables (moving a `Box`, no allocation) and gets it back with the
//! result. Submitting a job to rayon from outside the pool pushes onto the pool's injector queue,
//! which allocates a new block every 63 jobs; work split from inside a worker goes to the
//! worker's own deque and does not allocate. Opening waits until every worker has started (a
//! new thread allocates when it first runs, which a loaded machine may delay past warm-up).
//! `threads == 1` produces everything inline on the calling thread instead (serial, no pool).
//! `tests/alloc.rs` checks both with a counting allocator. (zstd's C library allocates its
//! contexts with `malloc`, outside Rust's allocator: a `Decoder` is created once per chunk slot
//! and reused, so it does not allocate per frame either.)
//!
//! # Memory
//!
//! The package stays mapped, never loaded whole (unless opened with [`ReadMode::Read`]): memory
//! use is the reusable buffers (at most three planes per channel: two decoded sources and one
//! blend output; the 256×256 exact tables, at most m-1 of them) plus whatever pages of the map
//! the OS keeps cached, whatever the package length. A [`Package`] is `Sync`: several players
//! on several threads can share one through an [`Arc`]; each player has its own thread pool
//! of [`PlayerOptions::threads`] workers.
//!
//! Code map: this file is the public face ([`Player`], [`PlayerOptions`], [`FrameView`]);
//! `produce` makes one frame (decode or borrow the sources, blend a crossfade) into the reused
//! buffers; `pool` runs that production inline or as the long-lived job on the player's own
//! rayon pool.

mod pool;
mod produce;

use std::path::Path;
use std::sync::Arc;

use cloudloop_format::{ChannelInfo, ChannelKind, OpenOptions, Package, ReadMode};

use crate::blend::{self, BlendMode};
use crate::error::PlayerError;
use crate::schedule::{FrameSpec, Schedule, ScheduleError};
use pool::{Engine, Pool};
pub use produce::SourcePlane;
use produce::{Place, Work, SLOTS};

/// How a [`Player`] plays.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlayerOptions {
    /// Seed of the walk (see [`Schedule`]: same table, seed and start give the same frames).
    pub seed: u64,
    /// Source frame shown by output frame 0 (snapped into the reachable region if needed).
    pub start: u32,
    /// Attenuation blend in crossfades.
    pub blend: BlendMode,
    /// How [`Player::open_with`] opens the package.
    pub read_mode: ReadMode,
    /// Check the CRC-32 of raw chunks before handing them out zero-copy (default true): once
    /// per chunk and open package ([`Package::check_chunk`]; an in-place rewrite changes the
    /// file's mtime or ctime, which the per-frame [`Package::check_unchanged`] catches). zstd
    /// chunks are always checked: decoding verifies them.
    pub check_raw_crc: bool,
    /// Worker threads for decoding, checking and blending: 0 = one per available core,
    /// 1 = everything inline on the calling thread.
    pub threads: usize,
}

impl PlayerOptions {
    /// Open the package at `path` the way [`Player::open_with`] does (with
    /// [`PlayerOptions::read_mode`]): for a consumer that reads source frames itself
    /// ([`SourcePlane`]), e.g. a renderer that blends crossfades on the GPU.
    pub fn open_package(&self, path: impl AsRef<Path>) -> Result<Package, PlayerError> {
        let options = OpenOptions {
            mode: self.read_mode,
            ..OpenOptions::default()
        };
        Ok(Package::open_with(path, options)?)
    }

    /// The seeded walk of `pkg` ([`PlayerOptions::seed`], [`PlayerOptions::start`]): the
    /// schedule of the [`Player`] these options open on it, so a consumer that plays the
    /// schedule itself shows the same frames.
    pub fn schedule(&self, pkg: &Package) -> Result<Schedule, PlayerError> {
        Schedule::for_package(pkg, self.seed, self.start).map_err(|source| PlayerError::Schedule {
            path: pkg.path().to_path_buf(),
            source,
        })
    }
}

impl Default for PlayerOptions {
    fn default() -> Self {
        PlayerOptions {
            seed: 0,
            start: 0,
            blend: BlendMode::Linear,
            read_mode: ReadMode::Map,
            check_raw_crc: true,
            threads: 0,
        }
    }
}

/// One output frame, borrowed from the player (or from the package map for zero-copy frames)
/// until the next call to [`Player::next_frame`].
#[derive(Debug, Clone, Copy)]
pub struct FrameView<'a> {
    pub spec: FrameSpec,
    /// Quantized density, x fastest; little-endian u16 per voxel for a 16-bit channel.
    pub density: &'a [u8],
    /// Quantized sun attenuation, same layout.
    pub attenuation: &'a [u8],
    pub density_channel: ChannelInfo,
    pub attenuation_channel: ChannelInfo,
    /// Quantized sky visibility S (issue 14), same layout, when the package has a skylight
    /// channel (`cloudloop-bake --skylight N`); blended linearly in crossfades (eq. 6).
    pub skylight: Option<&'a [u8]>,
    pub skylight_channel: Option<ChannelInfo>,
    /// [nx, ny, nz].
    pub dims: [usize; 3],
    path: &'a Path,
}

impl<'a> FrameView<'a> {
    pub(crate) fn new(
        spec: FrameSpec,
        planes: [&'a [u8]; 2],
        channels: [ChannelInfo; 2],
        skylight: Option<(&'a [u8], ChannelInfo)>,
        dims: [usize; 3],
        path: &'a Path,
    ) -> Self {
        FrameView {
            spec,
            density: planes[0],
            attenuation: planes[1],
            density_channel: channels[0],
            attenuation_channel: channels[1],
            skylight: skylight.map(|s| s.0),
            skylight_channel: skylight.map(|s| s.1),
            dims,
            path,
        }
    }
    /// Whether the frame carries a sky visibility plane (the package has a skylight channel).
    pub fn has_skylight(&self) -> bool {
        self.skylight.is_some()
    }
    /// Voxels per channel.
    pub fn voxels(&self) -> usize {
        self.dims.iter().product()
    }
    /// The package the frame comes from.
    pub fn path(&self) -> &'a Path {
        self.path
    }
    /// Dequantized density (`q · scale`) into `out`, which must hold [`FrameView::voxels`] values.
    pub fn density_f32(&self, out: &mut [f32]) -> Result<(), PlayerError> {
        self.dequantize("density", &self.density_channel, self.density, out)
    }
    /// Dequantized attenuation L into `out`, which must hold [`FrameView::voxels`] values.
    pub fn attenuation_f32(&self, out: &mut [f32]) -> Result<(), PlayerError> {
        self.dequantize(
            "attenuation",
            &self.attenuation_channel,
            self.attenuation,
            out,
        )
    }
    /// Dequantized sky visibility S ∈ [0, 1] into `out` (which must hold [`FrameView::voxels`]
    /// values): `Ok(true)`, or `Ok(false)` with `out` untouched when the package has no skylight
    /// channel. In a crossfade it is the linear blend `w·S_a + (1-w)·S_b` (eq. 6).
    pub fn skylight_f32(&self, out: &mut [f32]) -> Result<bool, PlayerError> {
        match (self.skylight, &self.skylight_channel) {
            (Some(bytes), Some(info)) => {
                self.dequantize("skylight", info, bytes, out)?;
                Ok(true)
            }
            _ => Ok(false),
        }
    }
    fn dequantize(
        &self,
        what: &'static str,
        info: &ChannelInfo,
        bytes: &[u8],
        out: &mut [f32],
    ) -> Result<(), PlayerError> {
        if out.len() != self.voxels() {
            return Err(PlayerError::BufferSize {
                path: self.path.to_path_buf(),
                what,
                expected: self.voxels(),
                got: out.len(),
            });
        }
        blend::dequantize(info, bytes, out);
        Ok(())
    }
}

/// Source frame `frame`, channel `channel` (0 density, 1 attenuation, others by
/// [`cloudloop_format::Metadata::channel_index`], e.g. skylight) dequantized (`q · scale`),
/// x fastest: what `cloudloop-play export --frame` writes and the Python `Package.frame` returns.
/// `frame` and `channel` must exist (callers check them against the package).
pub fn source_plane_f32(
    pkg: &Package,
    frame: usize,
    channel: usize,
) -> Result<Vec<f32>, PlayerError> {
    let mut dec = cloudloop_format::Decoder::new().map_err(|source| PlayerError::Resource {
        path: pkg.path().to_path_buf(),
        action: "cannot create a zstd decoder",
        source,
    })?;
    let mut bytes = vec![0u8; pkg.plane_len(channel)];
    pkg.decode_plane(&mut dec, frame, channel, &mut bytes)?;
    let mut values = vec![0f32; pkg.voxels()];
    blend::dequantize(&pkg.meta().channels[channel], &bytes, &mut values);
    Ok(values)
}

/// Counters of what a player produced.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PlayerStats {
    pub frames: u64,
    pub crossfades: u64,
}

/// An endless, seeded stream of frames from one package. Not an [`Iterator`]: each frame borrows
/// the player's buffers until the next call.
#[derive(Debug)]
pub struct Player {
    pkg: Arc<Package>,
    schedule: Schedule,
    opts: PlayerOptions,
    engine: Engine,
    stats: PlayerStats,
    channels: [ChannelInfo; 2],
    dims: [usize; 3],
    /// Which slots of the last frame are in the player's own output buffers (blended), and not
    /// yet taken by [`Player::take_blended`].
    blended: [bool; SLOTS],
}

impl Player {
    /// Open the package at `path` with default options.
    pub fn open(path: impl AsRef<Path>) -> Result<Player, PlayerError> {
        Player::open_with(path, PlayerOptions::default())
    }

    /// Open the package at `path` (with `opts.read_mode`) and play it with `opts`.
    pub fn open_with(path: impl AsRef<Path>, opts: PlayerOptions) -> Result<Player, PlayerError> {
        Player::from_package(opts.open_package(path)?, opts)
    }

    /// Play an already open package.
    pub fn from_package(pkg: Package, opts: PlayerOptions) -> Result<Player, PlayerError> {
        Player::from_shared(Arc::new(pkg), opts)
    }

    /// Play a package shared with other players (threads).
    pub fn from_shared(pkg: Arc<Package>, opts: PlayerOptions) -> Result<Player, PlayerError> {
        let schedule = opts.schedule(&pkg)?;
        Player::with_schedule(pkg, schedule, opts)
    }

    /// Play `schedule` on `pkg` instead of the package's seeded walk: e.g. a seamless loop
    /// ([`crate::Loop::schedule`], found in this package by [`crate::find_loop`]);
    /// `opts.seed` and `opts.start` are then unused. The schedule must be for this package's
    /// frame count and interval.
    pub fn with_schedule(
        pkg: Arc<Package>,
        schedule: Schedule,
        opts: PlayerOptions,
    ) -> Result<Player, PlayerError> {
        let (n, m) = (pkg.meta().frames, pkg.meta().interval);
        if schedule.frames() != n || schedule.interval() != m {
            return Err(PlayerError::Schedule {
                path: pkg.path().to_path_buf(),
                source: ScheduleError::Mismatch {
                    frames: schedule.frames(),
                    interval: schedule.interval(),
                    package_frames: n,
                    package_interval: m,
                },
            });
        }
        let meta = pkg.meta();
        let channels = [meta.channels[0], meta.channels[1]];
        let dims = pkg.dims();
        let threads = match opts.threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            t => t,
        };
        let work = Box::new(Work::new(pkg.clone(), threads > 1, &opts));
        let engine = if threads > 1 {
            Engine::Pool(Pool::start(work, threads)?)
        } else {
            Engine::Inline(work)
        };
        Ok(Player {
            pkg,
            schedule,
            opts,
            engine,
            stats: PlayerStats::default(),
            channels,
            dims,
            blended: [false; SLOTS],
        })
    }

    /// Produce the next output frame. An error (a damaged chunk, the file changed on disk) is
    /// returned for that frame; the schedule has moved on, so the next call tries the next one.
    pub fn next_frame(&mut self) -> Result<FrameView<'_>, PlayerError> {
        let spec = self.schedule.next_spec();
        self.blended = [false; SLOTS];
        self.pkg.check_unchanged()?;
        let places = self.engine.produce(spec)?;
        self.stats.frames += 1;
        if spec.is_crossfade() {
            self.stats.crossfades += 1;
        }
        let lost = || PlayerError::Stopped {
            path: self.pkg.path().to_path_buf(),
            reason: "frame buffers lost".into(),
        };
        let work = self.engine.work().ok_or_else(lost)?;
        self.blended = std::array::from_fn(|slot| {
            places[slot] == Place::Out && (slot < 2 || work.channels[2].is_some())
        });
        // Slot `slot` holds package channel `c` (slot = c for density and attenuation).
        let plane_at = |slot: usize, c: usize, place: Place| match place {
            Place::Map(f) => self.pkg.plane_bytes(f as usize, c),
            Place::Src(s) => Some(&work.src[s][slot].bytes[..]),
            Place::Out => Some(&work.out[slot][..]),
        };
        let plane = |c: usize| plane_at(c, c, places[c]);
        let plane_of = |c: usize, place: Place| plane_at(2, c, place);
        let (Some(d), Some(a)) = (plane(0), plane(1)) else {
            return Err(lost());
        };
        let sky = match work.channels[2] {
            Some((c, info)) => Some((plane_of(c, places[2]).ok_or_else(lost)?, info)),
            None => None,
        };
        Ok(FrameView::new(
            spec,
            [d, a],
            self.channels,
            sky,
            self.dims,
            self.pkg.path(),
        ))
    }

    /// Hands over plane `slot` (0 density, 1 attenuation, 2 skylight) of the last frame without
    /// a copy, when the player blended it into its own buffer — every plane of a crossfade
    /// frame: swaps that buffer with `buf` and returns true. The player blends a later
    /// crossfade into `buf` (resizing it if needed: give it a buffer of the plane's length to
    /// spare an allocation). Returns false and leaves `buf` alone for a plane in the map or a
    /// decode buffer, one already taken, or when there was no frame. For embedders whose frames
    /// outlive the next call (the Python module): taking beats copying the planes.
    pub fn take_blended(&mut self, slot: usize, buf: &mut Vec<u8>) -> bool {
        if !self.blended.get(slot).copied().unwrap_or(false) {
            return false;
        }
        let Some(work) = self.engine.work_mut() else {
            return false;
        };
        std::mem::swap(&mut work.out[slot], buf);
        self.blended[slot] = false;
        true
    }

    pub fn package(&self) -> &Package {
        &self.pkg
    }
    /// The shared package (clone the `Arc` to start another player on it).
    pub fn shared_package(&self) -> &Arc<Package> {
        &self.pkg
    }
    /// The schedule, positioned at the next frame.
    pub fn schedule(&self) -> &Schedule {
        &self.schedule
    }
    pub fn options(&self) -> &PlayerOptions {
        &self.opts
    }
    pub fn stats(&self) -> PlayerStats {
        self.stats
    }
    /// Density and attenuation channel descriptions.
    pub fn channels(&self) -> [ChannelInfo; 2] {
        self.channels
    }
    /// The skylight channel's description, when the package has one.
    pub fn skylight_channel(&self) -> Option<ChannelInfo> {
        let m = self.pkg.meta();
        m.channel_index(ChannelKind::Skylight)
            .map(|c| m.channels[c])
    }
    /// [nx, ny, nz].
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }
}
