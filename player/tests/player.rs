//! Frames produced by the player against references computed from the stored planes with the
//! scalar equations; zero copy; damage and change detection; threads; prefetching.

mod common;

use std::sync::Arc;

use cloudloop_format::{Codec, Package, ReadMode};
use cloudloop_player::blend::{attenuation_linear, crossfade};
use cloudloop_player::{BlendMode, FrameSpec, Player, PlayerOptions, Prefetcher, Schedule};
use common::{q, Built, Opts};

/// The expected quantized value of voxel v by the scalar equations (f64 rounding).
fn expected(b: &Built, spec: &FrameSpec, c: usize, v: usize, mode: BlendMode) -> f64 {
    let info = b.meta.channels[c];
    let qa = q(&b.planes[spec.a as usize][c], info.bits, v) as f32;
    let Some(fb) = spec.b else { return qa as f64 };
    let qb = q(&b.planes[fb as usize][c], info.bits, v) as f32;
    let w = spec.w;
    if c == 0 {
        crossfade(w, qa, qb) as f64
    } else {
        let s = info.scale;
        match mode {
            BlendMode::Linear => attenuation_linear(w, qa * s, qb * s) as f64 / s as f64,
            BlendMode::Exact => {
                let (la, lb) = (qa as f64 * s as f64, qb as f64 * s as f64);
                la.powf(w as f64) * lb.powf(1.0 - w as f64) / s as f64
            }
        }
    }
}

fn check_stream(b: &Built, p: &mut Player, frames: usize, mode: BlendMode) -> usize {
    let voxels: usize = b.meta.dims.iter().map(|&d| d as usize).product();
    let mut fades = 0;
    let mut reference = Schedule::new(
        &b.table,
        b.meta.frames,
        b.meta.interval,
        p.options().seed,
        p.options().start,
    )
    .unwrap();
    let mut dens = vec![0f32; voxels];
    for _ in 0..frames {
        let f = p.next_frame().unwrap();
        assert_eq!(f.spec, reference.next_spec());
        fades += f.spec.is_crossfade() as usize;
        for (c, plane) in [f.density, f.attenuation].into_iter().enumerate() {
            let bits = b.meta.channels[c].bits;
            assert_eq!(plane.len(), voxels * if bits > 8 { 2 } else { 1 });
            for v in 0..voxels {
                let got = q(plane, bits, v) as f64;
                let want = expected(b, &f.spec, c, v, mode);
                // Round-to-nearest of the equation; f32 arithmetic may flip a tie.
                let tol = if f.spec.is_crossfade() {
                    0.5 + 0.02
                } else {
                    0.0
                };
                assert!(
                    (got - want).abs() <= tol,
                    "frame {:?} channel {c} voxel {v}: {got} vs {want}",
                    f.spec
                );
            }
        }
        f.density_f32(&mut dens).unwrap();
        let s = b.meta.channels[0].scale;
        assert_eq!(dens[7], q(f.density, b.meta.channels[0].bits, 7) as f32 * s);
    }
    fades
}

fn options(seed: u64, blend: BlendMode, threads: usize) -> PlayerOptions {
    PlayerOptions {
        seed,
        blend,
        threads,
        ..PlayerOptions::default()
    }
}

#[test]
fn frames_match_the_equations() {
    let dir = tempfile::tempdir().unwrap();
    for (bits, codec) in [
        ([8, 8], Codec::Zstd),
        ([16, 16], Codec::Zstd),
        ([8, 16], Codec::Raw),
        ([16, 8], Codec::Raw),
    ] {
        let path = dir
            .path()
            .join(format!("p{}{}{:?}.cloudloop", bits[0], bits[1], codec));
        let b = common::write(
            &path,
            &Opts {
                bits,
                codec,
                ..Opts::default()
            },
        );
        for mode in [BlendMode::Linear, BlendMode::Exact] {
            for threads in [1, 3] {
                let mut p = Player::open_with(&path, options(17, mode, threads)).unwrap();
                let fades = check_stream(&b, &mut p, 150, mode);
                assert!(fades > 10, "{fades} crossfades");
                assert_eq!(p.stats().frames, 150);
                assert_eq!(p.stats().crossfades, fades as u64);
            }
        }
    }
}

#[test]
fn zstd_and_raw_packages_play_identically() {
    let dir = tempfile::tempdir().unwrap();
    let z = dir.path().join("z.cloudloop");
    let r = dir.path().join("r.cloudloop");
    common::write(
        &z,
        &Opts {
            codec: Codec::Zstd,
            ..Opts::default()
        },
    );
    common::write(
        &r,
        &Opts {
            codec: Codec::Raw,
            ..Opts::default()
        },
    );
    let pz = Package::open(&z).unwrap();
    let zstd_chunks = pz
        .records()
        .iter()
        .filter(|c| c.codec == Codec::Zstd)
        .count();
    assert!(
        zstd_chunks > pz.records().len() / 2,
        "{zstd_chunks} zstd chunks"
    );
    for mode in [BlendMode::Linear, BlendMode::Exact] {
        let mut a = Player::from_package(pz_clone(&z), options(3, mode, 2)).unwrap();
        let mut b = Player::open_with(
            &r,
            PlayerOptions {
                read_mode: ReadMode::Read,
                ..options(3, mode, 1)
            },
        )
        .unwrap();
        for _ in 0..300 {
            let fa = a.next_frame().unwrap();
            let fb = b.next_frame().unwrap();
            assert_eq!(fa.spec, fb.spec);
            assert_eq!(fa.density, fb.density);
            assert_eq!(fa.attenuation, fb.attenuation);
        }
    }
}

/// The default test package in `dir`, once raw and once zstd.
fn package_per_codec(dir: &std::path::Path) -> [(Codec, std::path::PathBuf); 2] {
    [Codec::Raw, Codec::Zstd].map(|codec| {
        let path = dir.join(format!("{codec:?}.cloudloop"));
        common::write(
            &path,
            &Opts {
                codec,
                ..Opts::default()
            },
        );
        (codec, path)
    })
}

#[test]
fn blended_planes_are_handed_over_and_the_stream_is_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    for (codec, path) in package_per_codec(dir.path()) {
        for threads in [1, 2] {
            let opts = options(5, BlendMode::Linear, threads);
            let mut plain = Player::open_with(&path, opts).unwrap();
            let mut taker = Player::open_with(&path, opts).unwrap();
            let mut spare = Vec::new();
            assert!(!taker.take_blended(0, &mut spare), "no frame yet");
            let (mut taken, mut fades) = (Vec::new(), 0);
            for _ in 0..200 {
                let want = plain.next_frame().unwrap();
                let (spec, density, attenuation) = {
                    let f = taker.next_frame().unwrap();
                    (f.spec, f.density.to_vec(), f.attenuation.to_vec())
                };
                assert_eq!(
                    (spec, &density[..], &attenuation[..]),
                    (want.spec, want.density, want.attenuation)
                );
                for (slot, shown) in [(0, density), (1, attenuation)] {
                    // A later crossfade is blended into the buffer given in exchange: one of
                    // the right length from the frame before last, or an empty one.
                    let mut buf = if taken.len() > 2 {
                        taken.remove(0)
                    } else {
                        Vec::new()
                    };
                    let took = taker.take_blended(slot, &mut buf);
                    assert_eq!(took, spec.is_crossfade(), "{codec:?} {spec:?} slot {slot}");
                    if took {
                        assert_eq!(buf, shown, "the plane handed over is the one shown");
                        assert!(!taker.take_blended(slot, &mut spare), "taken twice");
                        taken.push(buf);
                    }
                }
                assert!(!taker.take_blended(2, &mut spare), "no skylight channel");
                fades += usize::from(spec.is_crossfade());
            }
            assert!(fades > 20, "{fades} crossfades");
            assert!(spare.is_empty());
        }
    }
}

fn pz_clone(path: &std::path::Path) -> Package {
    Package::open(path).unwrap()
}

#[test]
fn raw_plain_frames_are_zero_copy() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.cloudloop");
    common::write(
        &path,
        &Opts {
            codec: Codec::Raw,
            ..Opts::default()
        },
    );
    let pkg = Arc::new(Package::open(&path).unwrap());
    let mut p = Player::from_shared(pkg.clone(), options(1, BlendMode::Linear, 2)).unwrap();
    let (mut plain, mut fades) = (0, 0);
    for _ in 0..200 {
        let f = p.next_frame().unwrap();
        let map = pkg.plane_bytes(f.spec.a as usize, 0).unwrap();
        if f.spec.is_crossfade() {
            fades += 1;
            assert_ne!(f.density.as_ptr(), map.as_ptr());
        } else {
            plain += 1;
            assert_eq!(f.density.as_ptr(), map.as_ptr(), "plain frame copied");
            assert_eq!(
                f.attenuation.as_ptr(),
                pkg.plane_bytes(f.spec.a as usize, 1).unwrap().as_ptr()
            );
        }
    }
    assert!(plain > 50 && fades > 20);
}

/// Offset of the first byte of chunk k of (frame, channel).
fn chunk_offset(path: &std::path::Path, f: usize, c: usize, k: usize) -> u64 {
    Package::open(path).unwrap().chunk(f, c, k).record.offset
}

fn flip(path: &std::path::Path, at: u64) {
    let mut bytes = std::fs::read(path).unwrap();
    bytes[at as usize] ^= 0x5a;
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn damaged_chunks_are_reported_with_their_place() {
    let dir = tempfile::tempdir().unwrap();
    for (codec, path) in package_per_codec(dir.path()) {
        // Damage frame 12's attenuation chunk 1.
        flip(&path, chunk_offset(&path, 12, 1, 1) + 3);
        let mut p = Player::open_with(&path, options(9, BlendMode::Linear, 2)).unwrap();
        let mut hit = None;
        for _ in 0..2000 {
            let spec = p.schedule().clone().next_spec();
            match p.next_frame() {
                Ok(f) => assert!(
                    f.spec.a != 12 && f.spec.b != Some(12),
                    "{:?} served",
                    f.spec
                ),
                Err(e) => {
                    assert!(spec.a == 12 || spec.b == Some(12), "{spec:?}: {e}");
                    hit = Some(e.to_string());
                    break;
                }
            }
        }
        let msg = hit.expect("frame 12 never played");
        assert!(msg.contains("frame 12 attenuation chunk 1"), "{msg}");
        assert!(msg.contains(&path.display().to_string()), "{msg}");
        if codec == Codec::Raw {
            // Without the raw CRC check the damaged bytes are served as they are.
            let opts = PlayerOptions {
                check_raw_crc: false,
                ..options(9, BlendMode::Linear, 1)
            };
            let mut p = Player::open_with(&path, opts).unwrap();
            for _ in 0..2000 {
                p.next_frame().unwrap();
            }
        }
    }
}

#[test]
fn a_truncated_file_is_an_error_not_a_crash() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.cloudloop");
    common::write(
        &path,
        &Opts {
            codec: Codec::Raw,
            ..Opts::default()
        },
    );
    let mut p = Player::open(&path).unwrap();
    p.next_frame().unwrap();
    let len = std::fs::metadata(&path).unwrap().len();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&path)
        .unwrap()
        .set_len(len / 2)
        .unwrap();
    let e = p.next_frame().unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("changed on disk") && msg.contains(&path.display().to_string()),
        "{msg}"
    );
}

/// Issue 15: a raw package's chunks are CRC-checked the first time they are shown, not at every
/// showing; a rewrite in place after that is still an error for the next frame.
#[test]
fn raw_chunks_are_checked_once_and_a_later_rewrite_is_still_caught() {
    use std::io::{Seek, SeekFrom, Write};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("once.cloudloop");
    common::write(
        &path,
        &Opts {
            codec: Codec::Raw,
            ..Opts::default()
        },
    );
    std::thread::sleep(cloudloop_format::RACY_FINE + std::time::Duration::from_millis(20));
    for threads in [1, 2] {
        let mut p = Player::open_with(&path, options(3, BlendMode::Linear, threads)).unwrap();
        let chunks = p.package().records().len() as u64;
        let mut fades = 0;
        for _ in 0..3000 {
            fades += p.next_frame().unwrap().spec.is_crossfade() as usize;
        }
        assert!(fades > 100, "{fades} crossfades");
        let computed = p.package().chunk_checks_computed();
        assert!(
            computed > 0 && computed <= chunks,
            "{computed} checksums computed for {chunks} chunks"
        );
    }
    let mut p = Player::open_with(&path, options(3, BlendMode::Linear, 2)).unwrap();
    for _ in 0..100 {
        p.next_frame().unwrap();
    }
    // Write a chunk's first byte back unchanged: still a write, so the stamp moves.
    std::thread::sleep(cloudloop_format::RACY_FINE);
    let at = chunk_offset(&path, 0, 0, 0);
    let byte = p.package().chunk(0, 0, 0).stored[0];
    let mut f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
    f.seek(SeekFrom::Start(at)).unwrap();
    f.write_all(&[byte]).unwrap();
    drop(f);
    let msg = p.next_frame().unwrap_err().to_string();
    assert!(
        msg.contains("changed on disk")
            && msg.contains("rewritten in place")
            && msg.contains(&path.display().to_string()),
        "{msg}"
    );
}

#[test]
fn unplayable_tables_and_bad_buffers_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.cloudloop");
    common::write(&path, &Opts::default());
    // A table valid for m = 1 (component from node 2) cannot be written into an m = 3 package:
    // row 2 leaps although a leap needs i >= m. (Opening such a file fails the same check:
    // format/tests/package.rs, `open_refuses_an_unplayable_table`.)
    let t = common::table(30, 1, 2, 29, 5);
    assert!(t.rows[2].targets.iter().any(|&j| j != 2));
    let e = Schedule::new(&t, 30, 3, 0, 0).unwrap_err().to_string();
    assert!(e.contains("row 2"), "{e}");
    // A wrong-length output buffer.
    let mut p = Player::open(&path).unwrap();
    let f = p.next_frame().unwrap();
    let e = f.density_f32(&mut [0.0; 3]).unwrap_err().to_string();
    assert!(e.contains("bad.cloudloop") && e.contains("buffer"), "{e}");
    // Missing file.
    let e = Player::open(dir.path().join("nope.cloudloop"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("nope.cloudloop"), "{e}");
}

fn fingerprint(p: &mut Player, frames: usize) -> Vec<(FrameSpec, u64)> {
    (0..frames)
        .map(|_| {
            let f = p.next_frame().unwrap();
            let mut h = 0xcbf2_9ce4_8422_2325u64;
            for &x in f.density.iter().chain(f.attenuation) {
                h = (h ^ x as u64).wrapping_mul(0x100_0000_01b3);
            }
            (f.spec, h)
        })
        .collect()
}

#[test]
fn four_threads_share_one_package() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.cloudloop");
    common::write(
        &path,
        &Opts {
            dims: [16, 12, 10],
            ..Opts::default()
        },
    );
    let pkg = Arc::new(Package::open(&path).unwrap());
    let reference = fingerprint(
        &mut Player::from_shared(pkg.clone(), options(5, BlendMode::Exact, 1)).unwrap(),
        400,
    );
    let handles: Vec<_> = (0..4)
        .map(|t| {
            let pkg = pkg.clone();
            std::thread::spawn(move || {
                let mut p =
                    Player::from_shared(pkg, options(5, BlendMode::Exact, 1 + t % 2)).unwrap();
                fingerprint(&mut p, 400)
            })
        })
        .collect();
    for h in handles {
        assert_eq!(h.join().unwrap(), reference);
    }
    // Another seed gives another stream.
    let other = fingerprint(
        &mut Player::from_shared(pkg, options(6, BlendMode::Exact, 1)).unwrap(),
        400,
    );
    assert_ne!(other, reference);
}

#[test]
fn prefetcher_hands_out_the_same_frames() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.cloudloop");
    common::write(&path, &Opts::default());
    let mut direct = Player::open_with(&path, options(8, BlendMode::Linear, 1)).unwrap();
    let pre = Prefetcher::spawn(
        Player::open_with(&path, options(8, BlendMode::Linear, 2)).unwrap(),
        4,
    )
    .unwrap();
    let mut dens = vec![0f32; 16 * 12 * 6];
    for i in 0..300 {
        let got = if i % 2 == 0 {
            pre.recv().unwrap()
        } else {
            loop {
                if let Some(r) = pre.try_recv() {
                    break r.unwrap();
                }
                std::thread::yield_now();
            }
        };
        let want = direct.next_frame().unwrap();
        assert_eq!(got.spec, want.spec);
        assert_eq!(got.density, want.density);
        assert_eq!(got.attenuation, want.attenuation);
        got.view().density_f32(&mut dens).unwrap();
        pre.recycle(got);
    }
    drop(pre); // joins the producer
}

#[test]
fn start_is_honoured_and_snapped() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("st.cloudloop");
    common::write(
        &path,
        &Opts {
            lo: 6,
            hi: 20,
            ..Opts::default()
        },
    );
    let mut p = Player::open_with(
        &path,
        PlayerOptions {
            start: 4,
            ..PlayerOptions::default()
        },
    )
    .unwrap();
    assert_eq!(p.next_frame().unwrap().spec.a, 4);
    let mut p = Player::open_with(
        &path,
        PlayerOptions {
            start: 25,
            ..PlayerOptions::default()
        },
    )
    .unwrap();
    assert!(p.schedule().start_adjusted());
    assert_eq!(p.next_frame().unwrap().spec.a, 6);
    let e = Player::open_with(
        &path,
        PlayerOptions {
            start: 30,
            ..PlayerOptions::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("start frame 30"), "{e}");
}

/// The channel rule: a package with an appended channel of a kind the player does not know
/// (ancillary) plays exactly like the same package without it.
#[test]
fn an_unknown_ancillary_channel_is_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let o = Opts::default();
    let table = || common::table(o.frames, o.interval, o.lo, o.hi, o.seed);
    let plain = dir.path().join("plain.cloudloop");
    let extra = dir.path().join("extra.cloudloop");
    common::write_with(&plain, &o, table());
    let info = cloudloop_format::ChannelInfo {
        kind: cloudloop_format::ChannelKind::Unknown(130),
        bits: 8,
        scale: 1.0,
    };
    common::write_channels(&extra, &o, table(), Some(info));
    assert_eq!(Package::open(&extra).unwrap().meta().channels.len(), 3);
    let mut a = Player::open(&plain).unwrap();
    let mut b = Player::open(&extra).unwrap();
    for _ in 0..300 {
        let fa = a.next_frame().unwrap();
        let (spec, dens, att) = (fa.spec, fa.density.to_vec(), fa.attenuation.to_vec());
        let fb = b.next_frame().unwrap();
        assert_eq!(
            (spec, &dens[..], &att[..]),
            (fb.spec, fb.density, fb.attenuation)
        );
    }
}

/// Issue 14: a package with a skylight channel hands out the sky visibility plane with every
/// frame, blended linearly in crossfades (eq. 6: `round(w·q_a + (1-w)·q_b)`), inline, on a pool
/// and through the prefetcher; density and attenuation play exactly as without it; a package
/// without the channel says so (`has_skylight`, `skylight_f32` → false).
#[test]
fn the_skylight_plane_is_blended_linearly() {
    let dir = tempfile::tempdir().unwrap();
    for (bits, codec) in [([8, 8], Codec::Zstd), ([16, 16], Codec::Raw)] {
        let o = Opts {
            bits,
            codec,
            ..Opts::default()
        };
        let table = || common::table(o.frames, o.interval, o.lo, o.hi, o.seed);
        let plain = dir.path().join("plain.cloudloop");
        let sky = dir.path().join("sky.cloudloop");
        common::write_with(&plain, &o, table());
        let info = cloudloop_format::ChannelInfo {
            kind: cloudloop_format::ChannelKind::Skylight,
            bits: bits[1],
            scale: 1.0 / ((1u32 << bits[1]) - 1) as f32,
        };
        let b = common::write_channels(&sky, &o, table(), Some(info));
        let voxels: usize = o.dims.iter().map(|&d| d as usize).product();
        let mut out = vec![0f32; voxels];
        let mut p = Player::open(&plain).unwrap();
        let f = p.next_frame().unwrap();
        assert!(!f.has_skylight() && f.skylight_channel.is_none());
        assert!(!f.skylight_f32(&mut out).unwrap());
        for threads in [1, 4] {
            let mut a = Player::open_with(&plain, options(3, BlendMode::Linear, threads)).unwrap();
            let mut p = Player::open_with(&sky, options(3, BlendMode::Linear, threads)).unwrap();
            assert_eq!(p.skylight_channel(), Some(info));
            let mut fades = 0;
            for _ in 0..300 {
                let fa = a.next_frame().unwrap();
                let (dens, att) = (fa.density.to_vec(), fa.attenuation.to_vec());
                let f = p.next_frame().unwrap();
                assert_eq!((&dens[..], &att[..]), (f.density, f.attenuation));
                let plane = f.skylight.expect("skylight plane");
                assert_eq!(plane.len(), voxels * info.bytes_per_voxel());
                fades += f.spec.is_crossfade() as usize;
                for v in 0..voxels {
                    let qa = q(&b.extra[f.spec.a as usize], bits[1], v) as f32;
                    let want = match f.spec.b {
                        Some(fb) => {
                            let qb = q(&b.extra[fb as usize], bits[1], v) as f32;
                            attenuation_linear(f.spec.w, qa, qb)
                        }
                        None => qa,
                    };
                    let got = q(plane, bits[1], v) as f32;
                    assert!(
                        (got - want).abs() <= 0.52,
                        "{bits:?} frame {:?} voxel {v}: {got} vs {want}",
                        f.spec
                    );
                }
                assert!(f.skylight_f32(&mut out).unwrap());
                assert_eq!(out[5], q(plane, bits[1], 5) as f32 * info.scale);
                assert!(
                    f.skylight_f32(&mut out[1..]).is_err(),
                    "buffer size checked"
                );
            }
            assert!(fades > 20, "only {fades} crossfades");
        }
        // The prefetcher carries the plane too.
        let mut direct = Player::open_with(&sky, options(9, BlendMode::Linear, 2)).unwrap();
        let ahead = Player::open_with(&sky, options(9, BlendMode::Linear, 2)).unwrap();
        let pre = Prefetcher::spawn(ahead, 3).unwrap();
        for _ in 0..50 {
            let f = direct.next_frame().unwrap();
            let want = f.skylight.unwrap().to_vec();
            let got = pre.recv().unwrap();
            assert_eq!(got.view().skylight, Some(&want[..]));
            pre.recycle(got);
        }
    }
}
