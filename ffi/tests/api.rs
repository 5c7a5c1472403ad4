//! The C entry points called from Rust: null pointers, sizes, enum values, lifetimes and errors.

mod common;

use std::ffi::{c_char, CStr, CString};
use std::ptr;

use cloudloop::*;
use cloudloop_player::{Player, PlayerOptions};

fn last() -> String {
    // SAFETY: cl_last_error returns a NUL-terminated string, never NULL.
    unsafe { CStr::from_ptr(cl_last_error()) }
        .to_string_lossy()
        .into_owned()
}

fn c(path: &std::path::Path) -> CString {
    CString::new(path.to_str().unwrap()).unwrap()
}

fn open(path: &std::path::Path) -> *mut cl_package {
    let mut pkg = ptr::null_mut();
    // SAFETY: valid C string and out pointer.
    let rc = unsafe { cl_package_open(c(path).as_ptr(), &mut pkg) };
    assert_eq!(rc, CL_OK, "{}", last());
    pkg
}

#[test]
fn null_pointers_are_errors_not_crashes() {
    let pkg = open(&common::packages().zstd);
    let mut out = ptr::null_mut();
    // SAFETY (whole test): every pointer is NULL or valid.
    unsafe {
        assert_eq!(cl_package_open(ptr::null(), &mut out), CL_ERR_NULL);
        assert_eq!(last(), "cl_package_open: path is NULL");
        let p = c(&common::packages().zstd);
        assert_eq!(cl_package_open(p.as_ptr(), ptr::null_mut()), CL_ERR_NULL);
        let empty = CString::new("").unwrap();
        assert_eq!(cl_package_open(empty.as_ptr(), &mut out), CL_ERR_ARGUMENT);
        assert_eq!(cl_package_frames(ptr::null()), 0);
        assert_eq!(last(), "cl_package_frames: pkg is NULL");
        let mut dims = [9u32; 3];
        cl_package_dims(ptr::null(), dims.as_mut_ptr());
        assert_eq!(dims, [0, 0, 0]);
        cl_package_dims(pkg, ptr::null_mut());
        assert_eq!(cl_package_get_info(pkg, ptr::null_mut()), CL_ERR_NULL);
        let mut player = ptr::null_mut();
        assert_eq!(cl_player_new(ptr::null(), 0, &mut player), CL_ERR_NULL);
        assert!(player.is_null());
        assert_eq!(cl_player_new(pkg, 0, ptr::null_mut()), CL_ERR_NULL);
        assert_eq!(
            cl_player_new_with(pkg, ptr::null(), &mut player),
            CL_ERR_NULL
        );
        let mut f = std::mem::zeroed::<cl_frame>();
        assert_eq!(cl_player_next(ptr::null_mut(), &mut f), CL_ERR_NULL);
        assert_eq!(last(), "cl_player_next: player is NULL");
        assert_eq!(cl_player_new(pkg, 0, &mut player), CL_OK);
        assert_eq!(cl_player_next(player, ptr::null_mut()), CL_ERR_NULL);
        let mut buf = vec![0f32; 8];
        assert_eq!(
            cl_player_next_f32(player, ptr::null_mut(), buf.as_mut_ptr(), 8),
            CL_ERR_NULL
        );
        assert_eq!(last(), "cl_player_next_f32: density is NULL");
        cl_player_free(player);
        cl_player_free(ptr::null_mut());
        cl_package_close(pkg);
        cl_package_close(ptr::null_mut());
        cl_player_options_default(ptr::null_mut());
    }
}

#[test]
fn info_and_dims_describe_the_package() {
    let path = &common::packages().bits16;
    let pkg = open(path);
    let rust = cloudloop_format::Package::open(path).unwrap();
    let m = rust.meta();
    // SAFETY (whole test): valid pointers.
    unsafe {
        assert_eq!(cl_package_frames(pkg), m.frames);
        let mut dims = [0u32; 3];
        cl_package_dims(pkg, dims.as_mut_ptr());
        assert_eq!(dims, m.dims);
        let mut info = std::mem::zeroed::<cl_package_info>();
        info.struct_size = std::mem::size_of::<cl_package_info>() - 8;
        assert_eq!(cl_package_get_info(pkg, &mut info), CL_ERR_SIZE);
        assert!(last().contains("struct_size"), "{}", last());
        assert_eq!(info.frames, 0, "nothing written on a size error");
        info.struct_size = std::mem::size_of::<cl_package_info>() + 64;
        assert_eq!(cl_package_get_info(pkg, &mut info), CL_OK);
        assert_eq!(info.struct_size, std::mem::size_of::<cl_package_info>());
        assert_eq!(
            (info.frames, info.dims, info.interval),
            (m.frames, m.dims, m.interval)
        );
        assert_eq!((info.density_bits, info.attenuation_bits), (16, 16));
        assert_eq!(info.density_scale, m.channels[0].scale);
        assert_eq!(info.attenuation_scale, m.channels[1].scale);
        assert_eq!(info.sun_direction, m.sun_direction);
        assert_eq!(info.extinction, m.extinction);
        assert_eq!(info.voxel_size, m.voxel_size);
        assert_eq!(info.index_to_world, m.index_to_world);
        assert_eq!(info.reachable_frames, rust.transitions().reachable_frames);
        assert_eq!((info.format_major, info.format_minor), (1, 1));
        cl_package_close(pkg);
    }
}

#[test]
fn options_are_checked_and_honoured() {
    let path = &common::packages().zstd;
    let pkg = open(path);
    // SAFETY (whole test): valid pointers.
    unsafe {
        let mut o = std::mem::zeroed::<cl_player_options>();
        cl_player_options_default(&mut o);
        assert_eq!(o.struct_size, std::mem::size_of::<cl_player_options>());
        assert_eq!((o.seed, o.threads, o.check_raw_crc), (0, 0, 1));
        let mut player = ptr::null_mut();
        let mut small = o;
        small.struct_size = 8;
        assert_eq!(cl_player_new_with(pkg, &small, &mut player), CL_ERR_SIZE);
        let mut bad = o;
        bad.blend = 7;
        assert_eq!(cl_player_new_with(pkg, &bad, &mut player), CL_ERR_ARGUMENT);
        assert!(last().contains("blend 7"), "{}", last());
        bad = o;
        bad.read_mode = 9;
        assert_eq!(cl_player_new_with(pkg, &bad, &mut player), CL_ERR_ARGUMENT);
        assert!(player.is_null());
        // Seed, start, exact blend, one thread, the file read into memory: same frames as Rust.
        let o = cl_player_options {
            seed: 3,
            start: 11,
            blend: CL_BLEND_EXACT,
            threads: 1,
            read_mode: CL_READ_MEMORY,
            ..o
        };
        assert_eq!(
            cl_player_new_with(pkg, &o, &mut player),
            CL_OK,
            "{}",
            last()
        );
        let mut rust = Player::open_with(
            path,
            PlayerOptions {
                seed: 3,
                start: 11,
                blend: cloudloop_player::BlendMode::Exact,
                threads: 1,
                ..Default::default()
            },
        )
        .unwrap();
        let mut blended = 0;
        for _ in 0..120 {
            let mut f = std::mem::zeroed::<cl_frame>();
            assert_eq!(cl_player_next(player, &mut f), CL_OK, "{}", last());
            let r = rust.next_frame().unwrap();
            assert_eq!((f.index, f.a, f.w), (r.spec.frame, r.spec.a, r.spec.w));
            assert_eq!(f.b, r.spec.b.map_or(-1, |b| b as i32));
            blended += (f.b >= 0) as u32;
            let n = r.voxels();
            assert_eq!(
                std::slice::from_raw_parts(f.density.cast::<u8>(), n),
                r.density
            );
            assert_eq!(
                std::slice::from_raw_parts(f.attenuation.cast::<u8>(), n),
                r.attenuation
            );
        }
        assert!(blended > 0, "no crossfade in 120 frames");
        cl_player_free(player);
        cl_package_close(pkg);
    }
}

#[test]
fn next_f32_advances_like_next_and_checks_sizes_first() {
    let path = &common::packages().raw;
    let pkg = open(path);
    // SAFETY (whole test): valid pointers and buffer lengths.
    unsafe {
        let (mut p1, mut p2) = (ptr::null_mut(), ptr::null_mut());
        assert_eq!(cl_player_new(pkg, 5, &mut p1), CL_OK);
        assert_eq!(cl_player_new(pkg, 5, &mut p2), CL_OK);
        // The players keep the package alive after its handle is closed.
        cl_package_close(pkg);
        let mut rust = Player::open_with(
            path,
            PlayerOptions {
                seed: 5,
                ..Default::default()
            },
        )
        .unwrap();
        let n = rust.package().voxels();
        let (mut d, mut a) = (vec![0f32; n + 1], vec![0f32; n + 1]);
        assert_eq!(
            cl_player_next_f32(p2, d.as_mut_ptr(), a.as_mut_ptr(), n + 1),
            CL_ERR_SIZE
        );
        assert!(
            last().contains(&format!("the frame has {n} voxels")),
            "{}",
            last()
        );
        assert!(last().contains(path.to_str().unwrap()), "{}", last());
        let (mut rd, mut ra) = (vec![0f32; n], vec![0f32; n]);
        for l in 0..60 {
            let mut f = std::mem::zeroed::<cl_frame>();
            let rc = if l % 2 == 0 {
                cl_player_next(p1, &mut f)
            } else {
                cl_player_next_f32(p1, d.as_mut_ptr(), a.as_mut_ptr(), n)
            };
            assert_eq!(rc, CL_OK, "{}", last());
            assert_eq!(
                cl_player_next_f32(p2, d.as_mut_ptr(), a.as_mut_ptr(), n),
                CL_OK
            );
            let r = rust.next_frame().unwrap();
            if l % 2 == 0 {
                assert_eq!(f.index, l);
                assert_eq!(
                    std::slice::from_raw_parts(f.density.cast::<u8>(), n),
                    r.density
                );
            }
            r.density_f32(&mut rd).unwrap();
            r.attenuation_f32(&mut ra).unwrap();
            assert_eq!(&d[..n], &rd[..], "frame {l}");
            assert_eq!(&a[..n], &ra[..], "frame {l}");
        }
        cl_player_free(p1);
        cl_player_free(p2);
    }
}

#[test]
fn damaged_and_missing_packages_fail_with_the_file_named() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.cloudloop");
    let mut pkg = ptr::null_mut();
    // SAFETY (whole test): valid pointers.
    unsafe {
        assert_eq!(cl_package_open(c(&missing).as_ptr(), &mut pkg), CL_ERR_IO);
        assert!(last().contains(missing.to_str().unwrap()), "{}", last());
        let garbage = dir.path().join("garbage.cloudloop");
        std::fs::write(&garbage, b"not a package at all").unwrap();
        assert_eq!(
            cl_package_open(c(&garbage).as_ptr(), &mut pkg),
            CL_ERR_INVALID_PACKAGE
        );
        assert!(last().contains("garbage.cloudloop"), "{}", last());
        assert!(pkg.is_null());

        // One flipped byte in the frame data of a raw package: that frame's chunk fails its
        // CRC when played, the error names the file, and the stream goes on.
        let src = &common::packages().raw;
        let bad = dir.path().join("flipped.cloudloop");
        let mut bytes = std::fs::read(src).unwrap();
        let rust = cloudloop_format::Package::open(src).unwrap();
        let rec = rust.chunk(0, 0, 0).record;
        bytes[rec.offset as usize] ^= 0x5a;
        std::fs::write(&bad, &bytes).unwrap();
        let pkg = open(&bad);
        let mut player = ptr::null_mut();
        assert_eq!(cl_player_new(pkg, 0, &mut player), CL_OK);
        let mut f = std::mem::zeroed::<cl_frame>();
        assert_eq!(cl_player_next(player, &mut f), CL_ERR_DAMAGED);
        assert!(last().contains("flipped.cloudloop"), "{}", last());
        assert_eq!(cl_player_next(player, &mut f), CL_OK, "{}", last());
        assert_eq!(f.index, 1);

        // Truncated on disk while mapped: detected before the next frame.
        let file = std::fs::OpenOptions::new().write(true).open(&bad).unwrap();
        file.set_len(rec.offset).unwrap();
        assert_eq!(cl_player_next(player, &mut f), CL_ERR_CHANGED);
        assert!(last().contains("changed on disk"), "{}", last());
        cl_player_free(player);
        cl_package_close(pkg);
    }
}

#[test]
fn version_strings() {
    assert_eq!(cl_abi_version(), CL_ABI_VERSION);
    // SAFETY: a static NUL-terminated string.
    let v = unsafe { CStr::from_ptr(cl_version() as *const c_char) };
    assert_eq!(v.to_str().unwrap(), env!("CARGO_PKG_VERSION"));
}

#[test]
fn source_planes_are_the_stored_frames() {
    let path = &common::packages().zstd;
    let pkg = open(path);
    let rust = cloudloop_format::Package::open(path).unwrap();
    let n = rust.plane_len(1);
    let mut buf = vec![0u8; n];
    // SAFETY (whole test): valid pointers and lengths.
    unsafe {
        assert_eq!(
            cl_package_source_plane(pkg, 3, 1, buf.as_mut_ptr(), n),
            CL_OK,
            "{}",
            last()
        );
        let mut want = vec![0u8; n];
        let mut dec = cloudloop_format::Decoder::new().unwrap();
        rust.decode_plane(&mut dec, 3, 1, &mut want).unwrap();
        assert_eq!(buf, want);
        assert_eq!(
            cl_package_source_plane(pkg, 3, 1, buf.as_mut_ptr(), n - 1),
            CL_ERR_SIZE
        );
        let frames = rust.frames() as u32;
        assert_eq!(
            cl_package_source_plane(pkg, frames, 0, buf.as_mut_ptr(), n),
            CL_ERR_ARGUMENT
        );
        assert_eq!(
            cl_package_source_plane(pkg, 0, 2, buf.as_mut_ptr(), n),
            CL_ERR_ARGUMENT
        );
        assert_eq!(
            cl_package_source_plane(pkg, 0, 0, ptr::null_mut(), n),
            CL_ERR_NULL
        );
        cl_package_close(pkg);
    }
}

/// Issue 14: the skylight plane of each frame through `cl_player_channel` (quantized, valid until
/// the next call) and `cl_player_channel_f32`, equal to the Rust player's; refused, naming the
/// file, for a package without the channel, before the first frame, and for unknown kinds.
#[test]
fn the_skylight_channel_is_reached_by_kind() {
    let sky = &common::packages().skylight;
    let pkg = open(sky);
    let mut reference = Player::open_with(
        sky,
        PlayerOptions {
            seed: 5,
            ..Default::default()
        },
    )
    .unwrap();
    // SAFETY (whole test): every pointer is NULL or valid, buffers sized as passed.
    unsafe {
        let mut player = ptr::null_mut();
        assert_eq!(cl_player_new(pkg, 5, &mut player), CL_OK);
        let mut plane = std::mem::zeroed::<cl_plane>();
        assert_eq!(
            cl_player_channel(player, CL_CHANNEL_SKYLIGHT, &mut plane),
            CL_ERR_ARGUMENT
        );
        assert!(last().contains("no frame produced yet"), "{}", last());
        let voxels = reference.dims().iter().product::<usize>();
        let mut f = std::mem::zeroed::<cl_frame>();
        let mut values = vec![0f32; voxels];
        let mut want = vec![0f32; voxels];
        let mut fades = 0;
        for _ in 0..400 {
            assert_eq!(cl_player_next(player, &mut f), CL_OK, "{}", last());
            let r = reference.next_frame().unwrap();
            fades += r.spec.is_crossfade() as usize;
            assert_eq!(
                cl_player_channel(player, CL_CHANNEL_SKYLIGHT, &mut plane),
                CL_OK,
                "{}",
                last()
            );
            assert_eq!((plane.bits, plane.scale), (8, 1.0 / 255.0));
            let got = std::slice::from_raw_parts(plane.data.cast::<u8>(), voxels);
            assert_eq!(Some(got), r.skylight);
            assert_eq!(
                cl_player_channel_f32(player, CL_CHANNEL_SKYLIGHT, values.as_mut_ptr(), voxels),
                CL_OK
            );
            assert!(r.skylight_f32(&mut want).unwrap());
            assert_eq!(values, want);
        }
        assert!(fades > 0);
        assert_eq!(
            cl_player_channel_f32(player, CL_CHANNEL_SKYLIGHT, values.as_mut_ptr(), voxels - 1),
            CL_ERR_SIZE
        );
        assert_eq!(cl_player_channel(player, 7, &mut plane), CL_ERR_ARGUMENT);
        assert!(last().contains("unknown channel kind 7"), "{}", last());
        assert_eq!(
            cl_player_channel(player, CL_CHANNEL_SKYLIGHT, ptr::null_mut()),
            CL_ERR_NULL
        );
        // The stored source plane, channel 2.
        let mut buf = vec![0u8; voxels];
        assert_eq!(
            cl_package_source_plane(pkg, 3, 2, buf.as_mut_ptr(), voxels),
            CL_OK,
            "{}",
            last()
        );
        cl_player_free(player);
        cl_package_close(pkg);
        // Without the channel.
        let plain = open(&common::packages().zstd);
        assert_eq!(cl_player_new(plain, 5, &mut player), CL_OK);
        assert_eq!(cl_player_next(player, &mut f), CL_OK);
        assert_eq!(
            cl_player_channel(player, CL_CHANNEL_SKYLIGHT, &mut plane),
            CL_ERR_ARGUMENT
        );
        let e = last();
        assert!(
            e.contains("zstd.cloudloop") && e.contains("no skylight channel"),
            "{e}"
        );
        cl_player_free(player);
        cl_package_close(plain);
    }
}
