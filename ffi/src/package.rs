//! `cl_package_*`: open, describe and close a package.

use std::ffi::{c_char, c_int};
use std::ptr;
use std::sync::Arc;

use cloudloop_format::{OpenOptions, Package, ReadMode};

use crate::error::{guard, guard_value, Failure, CL_ERR_ARGUMENT, CL_ERR_SIZE};
use crate::{c_path, deref, deref_mut, CL_READ_MAP, CL_READ_MEMORY};

/// An open, validated package (opaque).
///
/// Thread safety: a package is immutable. Any number of threads may call `cl_package_*`
/// queries and `cl_player_new*` on the same handle at once; `cl_package_close` must not run
/// concurrently with another call on the same handle. Players keep the package alive: closing
/// it while players still use it is allowed (the last `cl_player_free` releases it).
#[derive(Debug)]
pub struct cl_package {
    pub(crate) pkg: Arc<Package>,
}

/// Everything an engine needs to place and shade the volume. Set `struct_size` to
/// `sizeof(cl_package_info)` before the call; the call fills every field it knows and sets
/// `struct_size` to the size it filled (newer libraries append fields, never reorder them).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct cl_package_info {
    /// In: sizeof(cl_package_info) as the caller was compiled. Out: the bytes filled.
    pub struct_size: usize,
    /// Major and minor format version of the file.
    pub format_major: u16,
    pub format_minor: u16,
    /// Source frames n.
    pub frames: u32,
    /// Voxels x, y, z; planes are z-major, x fastest ("zyx").
    pub dims: [u32; 3],
    /// Leap interval m (crossfades last m-1 frames).
    pub interval: u32,
    /// Distinct source frames endless playback shows.
    pub reachable_frames: u32,
    /// Quantization of the density and attenuation planes: 8 or 16 bits
    /// (16-bit planes are little-endian uint16).
    pub density_bits: u32,
    pub attenuation_bits: u32,
    /// value = stored * scale.
    pub density_scale: f32,
    pub attenuation_scale: f32,
    /// Extinction K per unit density per voxel length used by the bake (eq. 3).
    pub extinction: f32,
    /// Direction toward the sun in index space, unit length.
    pub sun_direction: [f32; 3],
    /// Density of the source grid outside its stored box.
    pub background: f32,
    /// World size of one voxel.
    pub voxel_size: [f64; 3],
    /// Row-major affine map from voxel index (x, y, z, 1) to world coordinates.
    pub index_to_world: [[f64; 4]; 4],
}

fn read_mode(mode: u32, call: &str) -> Result<ReadMode, Failure> {
    match mode {
        CL_READ_MAP => Ok(ReadMode::Map),
        CL_READ_MEMORY => Ok(ReadMode::Read),
        other => Err(Failure::new(
            CL_ERR_ARGUMENT,
            format!("{call}: read mode {other} is not CL_READ_MAP or CL_READ_MEMORY"),
        )),
    }
}

/// Open a package from a path, the way the reader checks everything once.
pub(crate) fn open(path: &std::path::Path, mode: ReadMode) -> Result<Package, Failure> {
    Ok(Package::open_with(
        path,
        OpenOptions {
            mode,
            ..OpenOptions::default()
        },
    )?)
}

/// Open and validate the package at `path` (memory-mapped). On success `*out` is a new
/// handle to release with `cl_package_close`; on failure `*out` is NULL and `cl_last_error`
/// names the file and the problem.
///
/// # Safety
/// `path` is NULL or NUL-terminated; `out` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn cl_package_open(path: *const c_char, out: *mut *mut cl_package) -> c_int {
    // SAFETY: forwarded contract.
    unsafe { cl_package_open_with(path, CL_READ_MAP, out) }
}

/// `cl_package_open` with a read mode: `CL_READ_MAP` or `CL_READ_MEMORY` (the whole file in
/// memory, for files that may be rewritten or truncated while in use: a truncated map would
/// otherwise end the process with SIGBUS).
///
/// # Safety
/// As `cl_package_open`.
#[no_mangle]
pub unsafe extern "C" fn cl_package_open_with(
    path: *const c_char,
    read_mode_: u32,
    out: *mut *mut cl_package,
) -> c_int {
    const CALL: &str = "cl_package_open";
    guard(CALL, || {
        // SAFETY: the caller's contract.
        let out = unsafe { deref_mut(out, CALL, "out") }?;
        *out = ptr::null_mut();
        // SAFETY: the caller's contract.
        let path = unsafe { c_path(path, CALL) }?;
        let pkg = open(&path, read_mode(read_mode_, CALL)?)?;
        *out = Box::into_raw(Box::new(cl_package { pkg: Arc::new(pkg) }));
        Ok(())
    })
}

/// Release a package handle. NULL is a no-op. Players made from it keep working.
///
/// # Safety
/// `pkg` is NULL or a handle from `cl_package_open*` not closed yet.
#[no_mangle]
pub unsafe extern "C" fn cl_package_close(pkg: *mut cl_package) {
    guard("cl_package_close", || {
        if !pkg.is_null() {
            // SAFETY: a live handle made by Box::into_raw in cl_package_open_with.
            drop(unsafe { Box::from_raw(pkg) });
        }
        Ok(())
    });
}

/// Source frames n; 0 if `pkg` is NULL.
///
/// # Safety
/// `pkg` is NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn cl_package_frames(pkg: *const cl_package) -> u32 {
    const CALL: &str = "cl_package_frames";
    guard_value(CALL, 0, || {
        // SAFETY: the caller's contract.
        Ok(unsafe { deref(pkg, CALL, "pkg") }?.pkg.meta().frames)
    })
}

/// Voxels x, y, z into `dims[0..3]`; zeros if `pkg` is NULL, nothing if `dims` is NULL.
///
/// # Safety
/// `pkg` is NULL or a live handle; `dims` is NULL or holds 3 writable values.
#[no_mangle]
pub unsafe extern "C" fn cl_package_dims(pkg: *const cl_package, dims: *mut u32) {
    const CALL: &str = "cl_package_dims";
    guard(CALL, || {
        // SAFETY: the caller's contract: 3 writable values.
        let out = unsafe { deref_mut(dims.cast::<[u32; 3]>(), CALL, "dims") }?;
        *out = [0; 3];
        // SAFETY: the caller's contract.
        *out = unsafe { deref(pkg, CALL, "pkg") }?.pkg.meta().dims;
        Ok(())
    });
}

/// Fill `*info` (see `cl_package_info`; the function cannot share the struct's name, since a C
/// typedef and a function live in one namespace). `CL_ERR_SIZE` if `info->struct_size` is smaller than
/// this library's `cl_package_info`.
///
/// # Safety
/// `pkg` is NULL or a live handle; `info` is NULL or points to `info->struct_size` writable
/// bytes.
#[no_mangle]
pub unsafe extern "C" fn cl_package_get_info(
    pkg: *const cl_package,
    info: *mut cl_package_info,
) -> c_int {
    const CALL: &str = "cl_package_get_info";
    guard(CALL, || {
        // SAFETY: the caller's contract.
        let p = &unsafe { deref(pkg, CALL, "pkg") }?.pkg;
        // SAFETY: the caller's contract.
        let out = unsafe { deref_mut(info, CALL, "info") }?;
        let size = std::mem::size_of::<cl_package_info>();
        if out.struct_size < size {
            return Err(Failure::new(
                CL_ERR_SIZE,
                format!(
                    "{CALL}: info->struct_size is {}, this library fills {size} bytes (set it \
                     to sizeof(cl_package_info))",
                    out.struct_size
                ),
            ));
        }
        *out = describe(p);
        Ok(())
    })
}

fn describe(p: &Package) -> cl_package_info {
    let m = p.meta();
    let h = p.header();
    cl_package_info {
        struct_size: std::mem::size_of::<cl_package_info>(),
        format_major: h.version_major,
        format_minor: h.version_minor,
        frames: m.frames,
        dims: m.dims,
        interval: m.interval,
        reachable_frames: p.transitions().reachable_frames,
        density_bits: m.channels[0].bits.into(),
        attenuation_bits: m.channels[1].bits.into(),
        density_scale: m.channels[0].scale,
        attenuation_scale: m.channels[1].scale,
        extinction: m.extinction,
        sun_direction: m.sun_direction,
        background: m.background,
        voxel_size: m.voxel_size,
        index_to_world: m.index_to_world,
    }
}

/// Decode source frame `frame`, channel `channel` (0 density, 1 attenuation, 2 skylight where
/// the package has it) as stored
/// (quantized, `bits` per value, z-major, x fastest) into `out`, which holds `bytes` bytes:
/// exactly `dims[0]*dims[1]*dims[2]*bits/8`, else `CL_ERR_SIZE`. For crossfading on the GPU:
/// upload sources `a` and `b` of each `cl_frame` and blend with its `w` in the shader. Checks
/// the chunks' checksums (`CL_ERR_DAMAGED`).
///
/// # Safety
/// `pkg` is NULL or a live handle; `out` is NULL or holds `bytes` writable bytes.
#[no_mangle]
pub unsafe extern "C" fn cl_package_source_plane(
    pkg: *const cl_package,
    frame: u32,
    channel: u32,
    out: *mut u8,
    bytes: usize,
) -> c_int {
    const CALL: &str = "cl_package_source_plane";
    guard(CALL, || {
        // SAFETY: the caller's contract.
        let p = &unsafe { deref(pkg, CALL, "pkg") }?.pkg;
        if out.is_null() {
            return Err(Failure::null(CALL, "out"));
        }
        let path = p.path().display();
        let channels = p.meta().channels.len();
        if frame as usize >= p.frames() || channel as usize >= channels {
            return Err(Failure::new(
                CL_ERR_ARGUMENT,
                format!(
                    "{path}: {CALL}: frame {frame} channel {channel} does not exist (frames \
                     0..{}, channels 0..{channels})",
                    p.frames()
                ),
            ));
        }
        let want = p.plane_len(channel as usize);
        if bytes != want {
            return Err(Failure::new(
                CL_ERR_SIZE,
                format!("{path}: {CALL}: a buffer of {bytes} bytes, the plane has {want}"),
            ));
        }
        // SAFETY: non-NULL and `bytes` writable bytes (caller's contract).
        let dst = unsafe { std::slice::from_raw_parts_mut(out, bytes) };
        let mut dec = cloudloop_format::Decoder::new().map_err(|e| {
            Failure::new(
                crate::error::CL_ERR_IO,
                format!("{path}: {CALL}: cannot create a zstd decoder: {e}"),
            )
        })?;
        p.decode_plane(&mut dec, frame as usize, channel as usize, dst)?;
        Ok(())
    })
}
