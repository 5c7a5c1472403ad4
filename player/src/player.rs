//! Frame production: the [`Schedule`] turned into voxel planes.
//!
//! * Plain frames of a raw package are borrowed straight from the memory map
//!   ([`Package::plane_bytes`], zero copy), after one [`Package::check_unchanged`] per frame and,
//!   with [`PlayerOptions::check_raw_crc`] (default), a CRC-32 check of the plane's chunks.
//! * zstd (or mixed) planes are decoded chunk by chunk, in parallel, into reusable buffers with
//!   one reusable [`Decoder`] per chunk slot; decoding checks each chunk's CRC.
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
//! worker's own deque and does not allocate. `threads == 1` produces everything inline on the
//! calling thread instead (serial, no pool). `tests/alloc.rs` checks both with a counting
//! allocator. (zstd's C library allocates its contexts with `malloc`, outside Rust's allocator:
//! a `Decoder` is created once per chunk slot and reused, so it does not allocate per frame
//! either.)
//!
//! # Memory
//!
//! The package stays mapped, never loaded whole (unless opened with [`ReadMode::Read`]): memory
//! use is the reusable buffers (at most three planes per channel: two decoded sources and one
//! blend output; the 256×256 exact tables, at most m-1 of them) plus whatever pages of the map
//! the OS keeps cached, whatever the package length. A [`Package`] is `Sync`: several players
//! on several threads can share one through an [`Arc`]; each player has its own thread pool
//! of [`PlayerOptions::threads`] workers.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};

use cloudloop_format::{ChannelInfo, Decoder, OpenOptions, Package, ReadMode};
use rayon::prelude::*;

use crate::blend::{self, BlendMode, ExactTable};
use crate::error::PlayerError;
use crate::schedule::{FrameSpec, Schedule};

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
    /// Check the CRC-32 of raw chunks before handing them out zero-copy (default true).
    /// zstd chunks are always checked: decoding verifies them.
    pub check_raw_crc: bool,
    /// Worker threads for decoding, checking and blending: 0 = one per available core,
    /// 1 = everything inline on the calling thread.
    pub threads: usize,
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
    /// [nx, ny, nz].
    pub dims: [usize; 3],
    path: &'a Path,
}

impl<'a> FrameView<'a> {
    pub(crate) fn new(
        spec: FrameSpec,
        planes: [&'a [u8]; 2],
        channels: [ChannelInfo; 2],
        dims: [usize; 3],
        path: &'a Path,
    ) -> Self {
        FrameView {
            spec,
            density: planes[0],
            attenuation: planes[1],
            density_channel: channels[0],
            attenuation_channel: channels[1],
            dims,
            path,
        }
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
}

impl Player {
    /// Open the package at `path` with default options.
    pub fn open(path: impl AsRef<Path>) -> Result<Player, PlayerError> {
        Player::open_with(path, PlayerOptions::default())
    }

    /// Open the package at `path` (with `opts.read_mode`) and play it with `opts`.
    pub fn open_with(path: impl AsRef<Path>, opts: PlayerOptions) -> Result<Player, PlayerError> {
        let pkg = Package::open_with(
            path,
            OpenOptions {
                mode: opts.read_mode,
                ..OpenOptions::default()
            },
        )?;
        Player::from_package(pkg, opts)
    }

    /// Play an already open package.
    pub fn from_package(pkg: Package, opts: PlayerOptions) -> Result<Player, PlayerError> {
        Player::from_shared(Arc::new(pkg), opts)
    }

    /// Play a package shared with other players (threads).
    pub fn from_shared(pkg: Arc<Package>, opts: PlayerOptions) -> Result<Player, PlayerError> {
        let schedule = Schedule::for_package(&pkg, opts.seed, opts.start).map_err(|source| {
            PlayerError::Schedule {
                path: pkg.path().to_path_buf(),
                source,
            }
        })?;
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
        })
    }

    /// Produce the next output frame. An error (a damaged chunk, the file changed on disk) is
    /// returned for that frame; the schedule has moved on, so the next call tries the next one.
    pub fn next_frame(&mut self) -> Result<FrameView<'_>, PlayerError> {
        let spec = self.schedule.next_spec();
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
        let plane = |c: usize| match places[c] {
            Place::Map(f) => self.pkg.plane_bytes(f as usize, c),
            Place::Src(s) => Some(&work.src[s][c].bytes[..]),
            Place::Out => Some(&work.out[c][..]),
        };
        let (Some(d), Some(a)) = (plane(0), plane(1)) else {
            return Err(lost());
        };
        Ok(FrameView::new(
            spec,
            [d, a],
            self.channels,
            self.dims,
            self.pkg.path(),
        ))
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
    /// [nx, ny, nz].
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }
}

/// Where a produced plane lives.
#[derive(Debug, Clone, Copy)]
enum Place {
    /// Zero-copy in the package map, frame f.
    Map(u32),
    /// Decoded into source buffer slot s.
    Src(usize),
    /// Blended into the output buffer.
    Out,
}

/// A reusable decoded plane and its per-chunk decoders.
#[derive(Debug, Default)]
struct PlaneBuf {
    bytes: Vec<u8>,
    decoders: Vec<Decoder>,
}

/// Bytes per blend block handed to one rayon task (even, so 16-bit voxels never straddle).
const BLEND_BLOCK: usize = 1 << 16;

/// All state reused from frame to frame.
#[derive(Debug)]
struct Work {
    pkg: Arc<Package>,
    parallel: bool,
    check_raw_crc: bool,
    blend: BlendMode,
    interval: u32,
    channels: [ChannelInfo; 2],
    /// Decoded bytes of a full chunk, per channel.
    chunk_bytes: [usize; 2],
    /// [slot: a, b][channel].
    src: [[PlaneBuf; 2]; 2],
    out: [Vec<u8>; 2],
    /// Exact 8-bit attenuation tables by k (w = k/m).
    exact: Vec<Option<ExactTable>>,
}

impl Work {
    fn new(pkg: Arc<Package>, parallel: bool, opts: &PlayerOptions) -> Work {
        let meta = pkg.meta();
        let channels = [meta.channels[0], meta.channels[1]];
        let slice = meta.slice_voxels() as usize * meta.chunk_slices as usize;
        let interval = meta.interval;
        Work {
            chunk_bytes: channels.map(|c| slice * c.bytes_per_voxel()),
            channels,
            parallel,
            check_raw_crc: opts.check_raw_crc,
            blend: opts.blend,
            interval,
            src: Default::default(),
            out: Default::default(),
            exact: (0..interval).map(|_| None).collect(),
            pkg,
        }
    }

    fn produce(&mut self, spec: &FrameSpec) -> Result<[Place; 2], PlayerError> {
        let frames = [Some(spec.a), spec.b];
        let mapped = self.load(frames)?;
        let Some(b) = spec.b else {
            return Ok([0, 1].map(|c| {
                if mapped[0][c] {
                    Place::Map(spec.a)
                } else {
                    Place::Src(0)
                }
            }));
        };
        // Crossfade: w = k/m.
        let m = self.interval;
        let k = ((spec.w * m as f32).round() as u32).clamp(1, m.max(2) - 1) as usize;
        let att = self.channels[1];
        let exact8 = self.blend == BlendMode::Exact && att.bits <= 8;
        if exact8 && self.exact.get(k).is_some_and(|t| t.is_none()) {
            self.exact[k] = Some(ExactTable::new(spec.w, &att));
        }
        let Work {
            pkg,
            parallel,
            blend: mode,
            channels,
            src,
            out,
            exact,
            ..
        } = self;
        let pkg: &Package = pkg;
        let input = |s: usize, f: u32, c: usize| -> &[u8] {
            let zero_copy = if mapped[s][c] {
                pkg.plane_bytes(f as usize, c)
            } else {
                None
            };
            zero_copy.unwrap_or(&src[s][c].bytes)
        };
        let kernels = [
            Kernel::Lerp,
            match (*mode, exact.get(k).and_then(|t| t.as_ref())) {
                (BlendMode::Linear, _) => Kernel::Lerp,
                (BlendMode::Exact, Some(t)) if exact8 => Kernel::Table(t),
                (BlendMode::Exact, _) => Kernel::Exact16,
            },
        ];
        let [o0, o1] = out;
        let (w, par) = (spec.w, *parallel);
        let job = |c: usize, o: &mut Vec<u8>| {
            let len = pkg.plane_len(c);
            if o.len() != len {
                o.resize(len, 0);
            }
            kernels[c].run(&channels[c], w, input(0, spec.a, c), input(1, b, c), o, par);
        };
        if par {
            rayon::join(|| job(0, o0), || job(1, o1));
        } else {
            job(0, o0);
            job(1, o1);
        }
        Ok([Place::Out, Place::Out])
    }

    /// Make planes of `frames[s]` (s = 0: a, 1: b) available for both channels: zero-copy
    /// (true) or decoded into `src[s][c]` (false).
    fn load(&mut self, frames: [Option<u32>; 2]) -> Result<[[bool; 2]; 2], PlayerError> {
        let pkg: &Package = &self.pkg;
        let (par, crc, cb) = (self.parallel, self.check_raw_crc, self.chunk_bytes);
        let load = |s: usize, c: usize, buf: &mut PlaneBuf| match frames[s] {
            Some(f) => buf.load(pkg, f as usize, c, cb[c], par, crc),
            None => Ok(false),
        };
        let [[b00, b01], [b10, b11]] = &mut self.src;
        if par {
            let ((r00, r01), (r10, r11)) = rayon::join(
                || rayon::join(|| load(0, 0, b00), || load(0, 1, b01)),
                || rayon::join(|| load(1, 0, b10), || load(1, 1, b11)),
            );
            Ok([[r00?, r01?], [r10?, r11?]])
        } else {
            Ok([
                [load(0, 0, b00)?, load(0, 1, b01)?],
                [load(1, 0, b10)?, load(1, 1, b11)?],
            ])
        }
    }
}

impl PlaneBuf {
    fn load(
        &mut self,
        pkg: &Package,
        f: usize,
        c: usize,
        chunk_bytes: usize,
        par: bool,
        crc: bool,
    ) -> Result<bool, PlayerError> {
        let cpp = pkg.chunks_per_plane();
        if pkg.plane_bytes(f, c).is_some() {
            if crc {
                let check = |k: usize| pkg.chunk(f, c, k).check();
                if par {
                    (0..cpp).into_par_iter().try_for_each(check)?;
                } else {
                    (0..cpp).try_for_each(check)?;
                }
            }
            return Ok(true);
        }
        let len = pkg.plane_len(c);
        if self.bytes.len() != len {
            self.bytes.resize(len, 0);
        }
        while self.decoders.len() < cpp {
            let d = Decoder::new().map_err(|source| PlayerError::Resource {
                path: pkg.path().to_path_buf(),
                action: "cannot create a zstd decoder",
                source,
            })?;
            self.decoders.push(d);
        }
        let decode = |(k, (dst, dec)): (usize, (&mut [u8], &mut Decoder))| {
            pkg.chunk(f, c, k).decode(dec, dst)
        };
        if par {
            self.bytes
                .par_chunks_mut(chunk_bytes)
                .zip(self.decoders.par_iter_mut())
                .enumerate()
                .try_for_each(decode)?;
        } else {
            self.bytes
                .chunks_mut(chunk_bytes)
                .zip(self.decoders.iter_mut())
                .enumerate()
                .try_for_each(decode)?;
        }
        Ok(false)
    }
}

/// The per-channel blend of a crossfade.
#[derive(Debug, Clone, Copy)]
enum Kernel<'t> {
    /// eq. 2 (density) / eq. 6 (linear attenuation), fixed point.
    Lerp,
    /// eq. 5 through an 8-bit table.
    Table(&'t ExactTable),
    /// eq. 5 per voxel (16-bit).
    Exact16,
}

impl Kernel<'_> {
    fn block(&self, info: &ChannelInfo, w: f32, a: &[u8], b: &[u8], out: &mut [u8]) {
        match self {
            Kernel::Lerp => blend::lerp_quantized(info, w, a, b, out),
            Kernel::Table(t) => t.apply(a, b, out),
            Kernel::Exact16 => blend::exact_q16(info, w, a, b, out),
        }
    }
    fn run(&self, info: &ChannelInfo, w: f32, a: &[u8], b: &[u8], out: &mut [u8], par: bool) {
        if par {
            out.par_chunks_mut(BLEND_BLOCK)
                .zip(a.par_chunks(BLEND_BLOCK))
                .zip(b.par_chunks(BLEND_BLOCK))
                .for_each(|((o, x), y)| self.block(info, w, x, y, o));
        } else {
            self.block(info, w, a, b, out);
        }
    }
}

/// Inline (serial) or pool-backed frame production.
#[derive(Debug)]
enum Engine {
    Inline(Box<Work>),
    Pool(Pool),
}

impl Engine {
    fn produce(&mut self, spec: FrameSpec) -> Result<[Place; 2], PlayerError> {
        match self {
            Engine::Inline(w) => w.produce(&spec),
            Engine::Pool(p) => p.produce(spec),
        }
    }
    fn work(&self) -> Option<&Work> {
        match self {
            Engine::Inline(w) => Some(w),
            Engine::Pool(p) => p.work.as_deref(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    Idle,
    Request,
    Done,
    Shutdown,
}

#[derive(Debug)]
struct Slot {
    state: State,
    spec: FrameSpec,
    work: Option<Box<Work>>,
    result: Option<Result<[Place; 2], PlayerError>>,
}

#[derive(Debug)]
struct Shared {
    slot: Mutex<Slot>,
    request: Condvar,
    done: Condvar,
}

fn lock(m: &Mutex<Slot>) -> MutexGuard<'_, Slot> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// A dedicated rayon pool whose worker 0 runs [`serve`] for the player's lifetime.
#[derive(Debug)]
struct Pool {
    shared: Arc<Shared>,
    work: Option<Box<Work>>,
    path: PathBuf,
    threads: Option<rayon::ThreadPool>,
    handles: Vec<std::thread::JoinHandle<()>>,
}

impl Pool {
    fn start(work: Box<Work>, threads: usize) -> Result<Pool, PlayerError> {
        let path = work.pkg.path().to_path_buf();
        // Our own threads, so that dropping the player can join them: nothing of a dropped
        // player keeps running (or allocating) afterwards.
        let mut handles = Vec::with_capacity(threads);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .spawn_handler(|t| {
                let h = std::thread::Builder::new()
                    .name(format!("cloudloop-play-{}", t.index()))
                    .spawn(|| t.run())?;
                handles.push(h);
                Ok(())
            })
            .build()
            .map_err(|e| PlayerError::Resource {
                path: path.clone(),
                action: "cannot start decode threads",
                source: std::io::Error::other(e.to_string()),
            })?;
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot {
                state: State::Idle,
                spec: FrameSpec {
                    frame: 0,
                    a: 0,
                    b: None,
                    w: 1.0,
                },
                work: None,
                result: None,
            }),
            request: Condvar::new(),
            done: Condvar::new(),
        });
        let s = shared.clone();
        pool.spawn(move || serve(&s));
        Ok(Pool {
            shared,
            work: Some(work),
            path,
            threads: Some(pool),
            handles,
        })
    }

    fn produce(&mut self, spec: FrameSpec) -> Result<[Place; 2], PlayerError> {
        let sh = &*self.shared;
        let mut g = lock(&sh.slot);
        g.work = self.work.take();
        g.spec = spec;
        g.result = None;
        g.state = State::Request;
        sh.request.notify_one();
        while g.state != State::Done {
            g = sh.done.wait(g).unwrap_or_else(PoisonError::into_inner);
        }
        g.state = State::Idle;
        self.work = g.work.take();
        match g.result.take() {
            Some(r) => r,
            None => Err(PlayerError::Stopped {
                path: self.path.clone(),
                reason: "no result".into(),
            }),
        }
    }
}

impl Drop for Pool {
    /// Stop the service job, terminate the pool and join its threads.
    fn drop(&mut self) {
        lock(&self.shared.slot).state = State::Shutdown;
        self.shared.request.notify_one();
        drop(self.threads.take());
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}

/// The service loop on a pool worker: produce frames on request until shutdown. Parallel work
/// it starts is split onto this worker's deque (no allocation), and the other workers steal it.
fn serve(sh: &Shared) {
    loop {
        let mut g = lock(&sh.slot);
        loop {
            match g.state {
                State::Request => break,
                State::Shutdown => return,
                State::Idle | State::Done => {
                    g = sh.request.wait(g).unwrap_or_else(PoisonError::into_inner)
                }
            }
        }
        let spec = g.spec;
        let mut work = g.work.take();
        drop(g);
        let result = match work.as_mut() {
            None => None,
            Some(w) => Some(match catch_unwind(AssertUnwindSafe(|| w.produce(&spec))) {
                Ok(r) => r,
                Err(p) => Err(PlayerError::Stopped {
                    path: w.pkg.path().to_path_buf(),
                    reason: format!(
                        "panic while producing frame {}: {}",
                        spec.frame,
                        panic_text(&p)
                    ),
                }),
            }),
        };
        let mut g = lock(&sh.slot);
        g.work = work;
        g.result = result;
        if g.state == State::Request {
            g.state = State::Done;
        }
        sh.done.notify_one();
    }
}

fn panic_text(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}
