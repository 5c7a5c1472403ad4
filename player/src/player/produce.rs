//! One frame of output: the sources borrowed from the map or decoded into reused buffers, and a
//! crossfade blended into the output buffer (eq. 2 for density, eq. 5 or 6 for attenuation, eq. 6
//! (linear) for the skylight channel where the package has one, in [`crate::blend`]). Parallel work here is split with rayon; the caller runs it on the player's
//! own pool (see `pool`), so no job is injected from outside the pool.

use std::sync::Arc;

use cloudloop_format::{ChannelInfo, ChannelKind, Decoder, Package};
use rayon::prelude::*;

use super::PlayerOptions;
use crate::blend::{self, BlendMode, ExactTable};
use crate::error::PlayerError;
use crate::schedule::FrameSpec;

/// Where a produced plane lives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Place {
    /// Zero-copy in the package map, frame f.
    Map(u32),
    /// Decoded into source buffer slot s.
    Src(usize),
    /// Blended into the output buffer.
    Out,
}

/// One source frame's plane of one channel, undecoded and unblended: borrowed zero-copy from the
/// map of a raw package, or decoded into this reusable buffer (with its per-chunk decoders).
/// The player's own source buffers; public for renderers that blend on the GPU
/// (`cloudloop-view --gpu-blend`) and so need both sources of a crossfade, not the blend.
#[derive(Debug, Default)]
pub struct SourcePlane {
    pub(super) bytes: Vec<u8>,
    decoders: Vec<Decoder>,
}

/// Plane slots: 0 density, 1 attenuation, 2 skylight (when the package has the channel).
pub(super) const SLOTS: usize = 3;

/// Bytes per blend block handed to one rayon task (even, so 16-bit voxels never straddle).
const BLEND_BLOCK: usize = 1 << 16;

/// All state reused from frame to frame.
#[derive(Debug)]
pub(super) struct Work {
    pub(super) pkg: Arc<Package>,
    parallel: bool,
    check_raw_crc: bool,
    blend: BlendMode,
    interval: u32,
    /// Per plane slot: the package channel index and its description (`None`: the package has
    /// no such channel, slot 2 of a package without skylight).
    pub(super) channels: [Option<(usize, ChannelInfo)>; SLOTS],
    attenuation: ChannelInfo,
    /// Decoded bytes of a full chunk, per slot.
    chunk_bytes: [usize; SLOTS],
    /// [source: a, b][slot].
    pub(super) src: [[SourcePlane; SLOTS]; 2],
    pub(super) out: [Vec<u8>; SLOTS],
    /// Exact 8-bit attenuation tables by k (w = k/m).
    exact: Vec<Option<ExactTable>>,
}

impl Work {
    pub(super) fn new(pkg: Arc<Package>, parallel: bool, opts: &PlayerOptions) -> Work {
        let meta = pkg.meta();
        let sky = meta
            .channel_index(ChannelKind::Skylight)
            .map(|c| (c, meta.channels[c]));
        let channels = [
            Some((0, meta.channels[0])),
            Some((1, meta.channels[1])),
            sky,
        ];
        let slice = meta.slice_voxels() as usize * meta.chunk_slices as usize;
        let interval = meta.interval;
        Work {
            chunk_bytes: channels.map(|c| c.map_or(0, |(_, c)| slice * c.bytes_per_voxel())),
            channels,
            attenuation: meta.channels[1],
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

    /// The places of a frame that needs no work at all: a plain frame whose planes are all
    /// zero-copy in the map and, when checking, whose chunks are all remembered as checked
    /// ([`Package::is_chunk_checked`]). `None` for any other frame. The same places
    /// [`Work::produce`] gives it, found without a parallel job (the pool runs this on the
    /// calling thread: handing such a frame to the pool's worker cost two thread wake-ups,
    /// ~30 µs, for ~1 µs of work).
    pub(super) fn places_if_mapped(&self, spec: &FrameSpec) -> Option<[Place; SLOTS]> {
        if spec.b.is_some() {
            return None;
        }
        let (pkg, f) = (&self.pkg, spec.a as usize);
        let mut places = [Place::Src(0); SLOTS];
        for (place, channel) in places.iter_mut().zip(&self.channels) {
            let Some((c, _)) = *channel else { continue };
            if pkg.plane_bytes(f, c).is_none() || (self.check_raw_crc && !plane_checked(pkg, f, c))
            {
                return None;
            }
            *place = Place::Map(spec.a);
        }
        Some(places)
    }

    pub(super) fn produce(&mut self, spec: &FrameSpec) -> Result<[Place; SLOTS], PlayerError> {
        let frames = [Some(spec.a), spec.b];
        let mapped = self.load(frames)?;
        let Some(b) = spec.b else {
            return Ok(std::array::from_fn(|c| {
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
        let att = self.attenuation;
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
        let input = |s: usize, f: u32, slot: usize, c: usize| -> &[u8] {
            let zero_copy = if mapped[s][slot] {
                pkg.plane_bytes(f as usize, c)
            } else {
                None
            };
            zero_copy.unwrap_or(&src[s][slot].bytes)
        };
        // Density eq. 2; attenuation eq. 6 or eq. 5; skylight eq. 6 (linear: eq. 5's exact form
        // does not carry over to a sum of exponentials, see FORMAT.md).
        let kernels = [
            Kernel::Lerp,
            match (*mode, exact.get(k).and_then(|t| t.as_ref())) {
                (BlendMode::Linear, _) => Kernel::Lerp,
                (BlendMode::Exact, Some(t)) if exact8 => Kernel::Table(t),
                (BlendMode::Exact, _) => Kernel::Exact16,
            },
            Kernel::Lerp,
        ];
        let [o0, o1, o2] = out;
        let (w, par) = (spec.w, *parallel);
        let channels = *channels;
        let job = |slot: usize, o: &mut Vec<u8>| {
            let Some((c, info)) = channels[slot] else {
                return;
            };
            let len = pkg.plane_len(c);
            if o.len() != len {
                o.resize(len, 0);
            }
            let (x, y) = (input(0, spec.a, slot, c), input(1, b, slot, c));
            kernels[slot].run(&info, w, x, y, o, par);
        };
        if par {
            rayon::join(|| job(0, o0), || rayon::join(|| job(1, o1), || job(2, o2)));
        } else {
            job(0, o0);
            job(1, o1);
            job(2, o2);
        }
        Ok([Place::Out; SLOTS])
    }

    /// Make the planes of `frames[s]` (s = 0: a, 1: b) available for every slot: zero-copy
    /// (true) or decoded into `src[s][slot]` (false); slots without a channel are false.
    fn load(&mut self, frames: [Option<u32>; 2]) -> Result<[[bool; SLOTS]; 2], PlayerError> {
        let pkg: &Package = &self.pkg;
        let (par, crc, cb, ch) = (
            self.parallel,
            self.check_raw_crc,
            self.chunk_bytes,
            self.channels,
        );
        let load = |s: usize, slot: usize, buf: &mut SourcePlane| match (frames[s], ch[slot]) {
            (Some(f), Some((c, _))) => buf.load(pkg, f as usize, c, cb[slot], par, crc),
            _ => Ok(false),
        };
        let [[b00, b01, b02], [b10, b11, b12]] = &mut self.src;
        if par {
            let (((r00, r01), r02), ((r10, r11), r12)) = rayon::join(
                || {
                    rayon::join(
                        || rayon::join(|| load(0, 0, b00), || load(0, 1, b01)),
                        || load(0, 2, b02),
                    )
                },
                || {
                    rayon::join(
                        || rayon::join(|| load(1, 0, b10), || load(1, 1, b11)),
                        || load(1, 2, b12),
                    )
                },
            );
            Ok([[r00?, r01?, r02?], [r10?, r11?, r12?]])
        } else {
            Ok([
                [load(0, 0, b00)?, load(0, 1, b01)?, load(0, 2, b02)?],
                [load(1, 0, b10)?, load(1, 1, b11)?, load(1, 2, b12)?],
            ])
        }
    }
}

impl SourcePlane {
    /// An empty buffer (it grows to one plane on first use and is reused after).
    pub fn new() -> SourcePlane {
        SourcePlane::default()
    }

    /// The quantized plane of source frame `frame`, channel `channel` (0 density, 1
    /// attenuation; layout as [`crate::FrameView::density`]): zero-copy from the map of a raw
    /// plane (with `check_crc`: after [`Package::check_unchanged`], its chunks' CRC-32 checked
    /// the first time, [`Package::check_chunk`]), or decoded in parallel on the global rayon
    /// pool into this buffer (decoding checks every chunk). `frame` and `channel` must exist in
    /// `pkg`; a damaged chunk or a package changed on disk is an error naming the package.
    pub fn read<'a>(
        &'a mut self,
        pkg: &'a Package,
        frame: u32,
        channel: usize,
        check_crc: bool,
    ) -> Result<&'a [u8], PlayerError> {
        let meta = pkg.meta();
        let chunk_bytes = meta.slice_voxels() as usize
            * meta.chunk_slices as usize
            * meta.channels[channel].bytes_per_voxel();
        let f = frame as usize;
        if check_crc {
            pkg.check_unchanged()?;
        }
        if self.load(pkg, f, channel, chunk_bytes, true, check_crc)? {
            if let Some(bytes) = pkg.plane_bytes(f, channel) {
                return Ok(bytes);
            }
        }
        Ok(&self.bytes)
    }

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
            // Once every chunk of the plane is remembered (the steady state), a serial pass over
            // its bits is all the check costs: no parallel job to start for each plane shown.
            if crc && !plane_checked(pkg, f, c) {
                let check = |k: usize| pkg.check_chunk(f, c, k);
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

/// Whether every chunk of frame `f`'s plane of channel `c` is remembered as checked
/// ([`Package::is_chunk_checked`]): a serial pass over the package's bits.
fn plane_checked(pkg: &Package, f: usize, c: usize) -> bool {
    (0..pkg.chunks_per_plane()).all(|k| pkg.is_chunk_checked(f, c, k))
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
