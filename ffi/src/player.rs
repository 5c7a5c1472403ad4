//! `cl_player_*`: the endless seeded stream, frame by frame.

use std::ffi::{c_int, c_void};
use std::ptr;

use cloudloop_format::ChannelInfo;
use cloudloop_player::{BlendMode, Player, PlayerOptions, ReadMode};

use crate::error::{guard, Failure, CL_ERR_ARGUMENT, CL_ERR_INVALID_PACKAGE, CL_ERR_SIZE};
use crate::package::{cl_package, open};
use crate::{deref, deref_mut, CL_READ_MAP, CL_READ_MEMORY, CL_READ_PACKAGE};

/// Crossfade attenuation read linearly, w·L_a + (1-w)·L_b (eq. 6; the default).
pub const CL_BLEND_LINEAR: u32 = 0;
/// Crossfade attenuation exactly, L_a^w · L_b^(1-w) (eq. 5).
pub const CL_BLEND_EXACT: u32 = 1;

/// A player: an endless, seeded, reproducible stream of frames from one package (opaque).
///
/// Thread safety: a player is not synchronised. Call it from one thread at a time (it may move
/// between threads). Several players, on several threads, may share one package.
#[derive(Debug)]
pub struct cl_player {
    player: Player,
    voxels: usize,
    /// The skylight plane of the last frame produced (pointer into the player's buffers or the
    /// map, valid until the next call on the player), for `cl_player_channel*`.
    sky: Option<(*const u8, usize, ChannelInfo)>,
}

/// Kind code of the skylight channel (sky visibility S, issue 14) in `cl_player_channel*`: the
/// package's channel kind code (FORMAT.md).
pub const CL_CHANNEL_SKYLIGHT: u32 = 128;

/// A quantized plane of an extra channel (`cl_player_channel`): valid until the next call on
/// the player.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct cl_plane {
    /// `dims[0]*dims[1]*dims[2]` values, z-major, x fastest.
    pub data: *const c_void,
    /// 8 or 16 (16-bit planes are little-endian uint16).
    pub bits: u32,
    /// value = stored * scale.
    pub scale: f32,
}

/// How `cl_player_new_with` plays. Fill it with `cl_player_options_default` (which sets
/// `struct_size`), then change fields. Newer libraries append fields: an older caller's
/// smaller struct is refused with `CL_ERR_SIZE` only if it lacks fields of this version.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct cl_player_options {
    /// sizeof(cl_player_options) as the caller was compiled.
    pub struct_size: usize,
    /// Seed of the walk: the same package, seed and start give the same frames everywhere
    /// (as `cloudloop-play stream --seed`).
    pub seed: u64,
    /// Source frame shown by output frame 0 (snapped into the reachable region if needed).
    pub start: u32,
    /// CL_BLEND_LINEAR (default) or CL_BLEND_EXACT.
    pub blend: u32,
    /// Worker threads for decoding and blending: 0 = one per core (default), 1 = everything on
    /// the calling thread.
    pub threads: u32,
    /// CL_READ_PACKAGE (default: the handle as opened), or CL_READ_MAP / CL_READ_MEMORY: the
    /// player opens its own copy of the package file in that mode.
    pub read_mode: u32,
    /// Nonzero (default): check the CRC-32 of raw chunks before handing them out zero-copy.
    pub check_raw_crc: u32,
}

/// One output frame. The plane pointers are valid until the next call on this player
/// (`cl_player_next`, `cl_player_next_f32`, `cl_player_free`).
///
/// Growth: this struct never changes. Channels added by newer packages (e.g. skylight) are
/// reached through new per-channel accessors taking a channel kind, added with a higher
/// `CL_ABI_VERSION`, never by new fields here.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct cl_frame {
    /// Output frame number l, from 0.
    pub index: u64,
    /// Sources shown: w*V_a + (1-w)*V_b (eq. 2); b = -1 when nothing is blended (w = 1).
    pub a: u32,
    pub b: i32,
    pub w: f32,
    /// x, y, z; planes are z-major, x fastest (as "zyx").
    pub dims: [u32; 3],
    /// 8 or 16 (16-bit planes are little-endian uint16), for both planes.
    pub bits: u32,
    /// Quantized density plane, `dims[0]*dims[1]*dims[2]` values.
    pub density: *const c_void,
    /// Quantized sun attenuation L (eq. 3) plane, same layout.
    pub attenuation: *const c_void,
    /// value = stored * scale.
    pub density_scale: f32,
    pub attenuation_scale: f32,
}

fn defaults() -> cl_player_options {
    let d = PlayerOptions::default();
    cl_player_options {
        struct_size: std::mem::size_of::<cl_player_options>(),
        seed: d.seed,
        start: d.start,
        blend: CL_BLEND_LINEAR,
        threads: 0,
        read_mode: CL_READ_PACKAGE,
        check_raw_crc: 1,
    }
}

/// Fill `*opts` with the defaults (seed 0, start 0, linear blend, one thread per core, the
/// package as opened, raw CRC checks on) and set its `struct_size`. NULL is a no-op.
///
/// # Safety
/// `opts` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn cl_player_options_default(opts: *mut cl_player_options) {
    const CALL: &str = "cl_player_options_default";
    guard(CALL, || {
        // SAFETY: the caller's contract.
        *unsafe { deref_mut(opts, CALL, "opts") }? = defaults();
        Ok(())
    });
}

/// A player with default options and `seed`. On success `*out` is a new handle to release with
/// `cl_player_free`; on failure NULL.
///
/// # Safety
/// `pkg` is NULL or a live package handle; `out` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn cl_player_new(
    pkg: *const cl_package,
    seed: u64,
    out: *mut *mut cl_player,
) -> c_int {
    let opts = cl_player_options { seed, ..defaults() };
    // SAFETY: forwarded contract; `opts` is a complete struct.
    unsafe { new_with("cl_player_new", pkg, &opts, out) }
}

/// A player with explicit options (see `cl_player_options`).
///
/// # Safety
/// `pkg` is NULL or a live package handle; `opts` is NULL or points to `opts->struct_size`
/// readable bytes; `out` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn cl_player_new_with(
    pkg: *const cl_package,
    opts: *const cl_player_options,
    out: *mut *mut cl_player,
) -> c_int {
    // SAFETY: forwarded contract.
    unsafe { new_with("cl_player_new_with", pkg, opts, out) }
}

/// # Safety
/// As `cl_player_new_with`.
unsafe fn new_with(
    call: &'static str,
    pkg: *const cl_package,
    opts: *const cl_player_options,
    out: *mut *mut cl_player,
) -> c_int {
    guard(call, || {
        // SAFETY: the caller's contract.
        let out = unsafe { deref_mut(out, call, "out") }?;
        *out = ptr::null_mut();
        // SAFETY: the caller's contract.
        let pkg = &unsafe { deref(pkg, call, "pkg") }?.pkg;
        // SAFETY: the caller's contract; only struct_size is read before it is checked.
        let size = unsafe { deref(opts.cast::<usize>(), call, "opts") }?;
        let want = std::mem::size_of::<cl_player_options>();
        if *size < want {
            return Err(Failure::new(
                CL_ERR_SIZE,
                format!(
                    "{call}: opts->struct_size is {size}, this library reads {want} bytes (fill \
                     the options with cl_player_options_default)"
                ),
            ));
        }
        // SAFETY: struct_size says the caller's struct holds all of ours.
        let o = *unsafe { deref(opts, call, "opts") }?;
        let blend = match o.blend {
            CL_BLEND_LINEAR => BlendMode::Linear,
            CL_BLEND_EXACT => BlendMode::Exact,
            b => {
                return Err(Failure::new(
                    CL_ERR_ARGUMENT,
                    format!("{call}: blend {b} is not CL_BLEND_LINEAR or CL_BLEND_EXACT"),
                ))
            }
        };
        let mode = match o.read_mode {
            CL_READ_PACKAGE => None,
            CL_READ_MAP => Some(ReadMode::Map),
            CL_READ_MEMORY => Some(ReadMode::Read),
            m => {
                return Err(Failure::new(
                    CL_ERR_ARGUMENT,
                    format!(
                        "{call}: read mode {m} is not CL_READ_PACKAGE, CL_READ_MAP or \
                         CL_READ_MEMORY"
                    ),
                ))
            }
        };
        let popts = PlayerOptions {
            seed: o.seed,
            start: o.start,
            blend,
            read_mode: mode.unwrap_or(ReadMode::Map),
            check_raw_crc: o.check_raw_crc != 0,
            threads: o.threads as usize,
        };
        let player = match mode {
            None => Player::from_shared(pkg.clone(), popts)?,
            Some(m) => Player::from_package(open(pkg.path(), m)?, popts)?,
        };
        let voxels = player.dims().iter().product();
        *out = Box::into_raw(Box::new(cl_player {
            player,
            voxels,
            sky: None,
        }));
        Ok(())
    })
}

/// Produce the next output frame into `*out` (quantized planes, zero-copy from the map for raw
/// packages). On failure (a damaged chunk, the file changed on disk) the stream has still moved
/// on by one frame: the next call tries the next one. `CL_ERR_INVALID_PACKAGE` if the package's
/// two channels differ in bits (use `cl_player_next_f32` for those).
///
/// # Safety
/// `player` is NULL or a live handle; `out` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn cl_player_next(player: *mut cl_player, out: *mut cl_frame) -> c_int {
    const CALL: &str = "cl_player_next";
    guard(CALL, || {
        // SAFETY: the caller's contract.
        let p = unsafe { deref_mut(player, CALL, "player") }?;
        // SAFETY: the caller's contract.
        let out = unsafe { deref_mut(out, CALL, "out") }?;
        let [dc, ac] = p.player.channels();
        if dc.bits != ac.bits {
            return Err(Failure::new(
                CL_ERR_INVALID_PACKAGE,
                format!(
                    "{}: density has {} bits and attenuation {}: cl_frame has one `bits`; use \
                     cl_player_next_f32",
                    p.player.package().path().display(),
                    dc.bits,
                    ac.bits
                ),
            ));
        }
        p.sky = None;
        let f = p.player.next_frame()?;
        let sky = f
            .skylight
            .zip(f.skylight_channel)
            .map(|(b, c)| (b.as_ptr(), b.len(), c));
        *out = cl_frame {
            index: f.spec.frame,
            a: f.spec.a,
            b: f.spec.b.map_or(-1, |b| b as i32),
            w: f.spec.w,
            dims: f.dims.map(|d| d as u32),
            bits: dc.bits.into(),
            density: f.density.as_ptr().cast(),
            attenuation: f.attenuation.as_ptr().cast(),
            density_scale: dc.scale,
            attenuation_scale: ac.scale,
        };
        p.sky = sky;
        Ok(())
    })
}

/// Advance the stream by one frame exactly like `cl_player_next`, and write the dequantized
/// density and attenuation (value = stored * scale) into the caller's buffers, each `voxels`
/// floats (`dims[0]*dims[1]*dims[2]`, z-major, x fastest). `CL_ERR_SIZE` (without advancing) if
/// `voxels` is not the frame's voxel count.
///
/// # Safety
/// `player` is NULL or a live handle; `density` and `attenuation` are NULL or hold `voxels`
/// writable floats each, not overlapping.
#[no_mangle]
pub unsafe extern "C" fn cl_player_next_f32(
    player: *mut cl_player,
    density: *mut f32,
    attenuation: *mut f32,
    voxels: usize,
) -> c_int {
    const CALL: &str = "cl_player_next_f32";
    guard(CALL, || {
        // SAFETY: the caller's contract.
        let p = unsafe { deref_mut(player, CALL, "player") }?;
        if density.is_null() {
            return Err(Failure::null(CALL, "density"));
        }
        if attenuation.is_null() {
            return Err(Failure::null(CALL, "attenuation"));
        }
        if voxels != p.voxels {
            return Err(Failure::new(
                CL_ERR_SIZE,
                format!(
                    "{}: {CALL}: buffers of {voxels} floats, the frame has {} voxels",
                    p.player.package().path().display(),
                    p.voxels
                ),
            ));
        }
        // SAFETY: non-NULL, `voxels` writable floats each, not overlapping (caller's contract).
        let d = unsafe { std::slice::from_raw_parts_mut(density, voxels) };
        // SAFETY: as above.
        let a = unsafe { std::slice::from_raw_parts_mut(attenuation, voxels) };
        p.sky = None;
        let f = p.player.next_frame()?;
        f.density_f32(d)?;
        f.attenuation_f32(a)?;
        p.sky = f
            .skylight
            .zip(f.skylight_channel)
            .map(|(b, c)| (b.as_ptr(), b.len(), c));
        Ok(())
    })
}

/// The plane of channel `kind` (`CL_CHANNEL_SKYLIGHT`) of the frame the last successful
/// `cl_player_next` / `cl_player_next_f32` produced, quantized, into `*out` (valid until the
/// next call on this player). In a crossfade it is the linear blend w·S_a + (1-w)·S_b (eq. 6).
/// `CL_ERR_ARGUMENT` if the package has no such channel (baked without `--skylight N`), `kind`
/// is not one of these codes, or no frame has been produced yet.
///
/// # Safety
/// `player` is NULL or a live handle; `out` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn cl_player_channel(
    player: *const cl_player,
    kind: u32,
    out: *mut cl_plane,
) -> c_int {
    const CALL: &str = "cl_player_channel";
    guard(CALL, || {
        // SAFETY: the caller's contract.
        let p = unsafe { deref(player, CALL, "player") }?;
        // SAFETY: the caller's contract.
        let out = unsafe { deref_mut(out, CALL, "out") }?;
        let (data, _, info) = last_plane(p, kind, CALL)?;
        *out = cl_plane {
            data: data.cast(),
            bits: info.bits.into(),
            scale: info.scale,
        };
        Ok(())
    })
}

/// Like `cl_player_channel`, dequantized (value = stored * scale) into `out`, `voxels` floats
/// (`dims[0]*dims[1]*dims[2]`), else `CL_ERR_SIZE`.
///
/// # Safety
/// `player` is NULL or a live handle; `out` is NULL or holds `voxels` writable floats.
#[no_mangle]
pub unsafe extern "C" fn cl_player_channel_f32(
    player: *const cl_player,
    kind: u32,
    out: *mut f32,
    voxels: usize,
) -> c_int {
    const CALL: &str = "cl_player_channel_f32";
    guard(CALL, || {
        // SAFETY: the caller's contract.
        let p = unsafe { deref(player, CALL, "player") }?;
        if out.is_null() {
            return Err(Failure::null(CALL, "out"));
        }
        let (data, len, info) = last_plane(p, kind, CALL)?;
        if voxels != p.voxels {
            return Err(Failure::new(
                CL_ERR_SIZE,
                format!(
                    "{}: {CALL}: a buffer of {voxels} floats, the frame has {} voxels",
                    p.player.package().path().display(),
                    p.voxels
                ),
            ));
        }
        // SAFETY: `data` points to the `len` bytes of the last frame's plane, alive until the
        // next call on this player (which cannot run: we hold its only reference here).
        let bytes = unsafe { std::slice::from_raw_parts(data, len) };
        // SAFETY: non-NULL and `voxels` writable floats (caller's contract).
        let dst = unsafe { std::slice::from_raw_parts_mut(out, voxels) };
        cloudloop_player::blend::dequantize(&info, bytes, dst);
        Ok(())
    })
}

fn last_plane(
    p: &cl_player,
    kind: u32,
    call: &str,
) -> Result<(*const u8, usize, ChannelInfo), Failure> {
    let path = p.player.package().path().display();
    if kind != CL_CHANNEL_SKYLIGHT {
        return Err(Failure::new(
            CL_ERR_ARGUMENT,
            format!("{path}: {call}: unknown channel kind {kind} (CL_CHANNEL_SKYLIGHT is 128)"),
        ));
    }
    if p.player.skylight_channel().is_none() {
        return Err(Failure::new(
            CL_ERR_ARGUMENT,
            format!(
                "{path}: {call}: the package has no skylight channel (bake it with --skylight N)"
            ),
        ));
    }
    p.sky.ok_or_else(|| {
        Failure::new(
            CL_ERR_ARGUMENT,
            format!("{path}: {call}: no frame produced yet (call cl_player_next first)"),
        )
    })
}

/// Release a player (and its threads). NULL is a no-op. Frames it returned become invalid.
///
/// # Safety
/// `player` is NULL or a live handle from `cl_player_new*` not freed yet.
#[no_mangle]
pub unsafe extern "C" fn cl_player_free(player: *mut cl_player) {
    guard("cl_player_free", || {
        if !player.is_null() {
            // SAFETY: a live handle made by Box::into_raw in new_with.
            drop(unsafe { Box::from_raw(player) });
        }
        Ok(())
    });
}
