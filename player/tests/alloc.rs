//! Steady-state playback allocates nothing: a counting global allocator around warm-up and a
//! measured run, for inline and pool engines, raw and zstd packages, 8- and 16-bit channels,
//! both blend modes, a seamless loop (scripted schedule), and the prefetcher.
//!
//! One test function only: the counter is process-wide, so nothing else may run meanwhile.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use cloudloop_format::Codec;
use cloudloop_player::{find_loop, BlendMode, Player, PlayerOptions, Prefetcher};
use common::Opts;

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(p, l, new) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocs() -> u64 {
    ALLOCS.load(Ordering::SeqCst)
}

const WARM: usize = 300;
const MEASURED: usize = 500;

/// Allocations during `MEASURED` frames after `WARM` frames of warm-up, and the crossfades in
/// the measured run. Touches every frame's bytes so nothing is optimised away.
fn measure(p: &mut Player) -> (u64, u64) {
    let mut sum = 0u64;
    for _ in 0..WARM {
        let f = p.next_frame().unwrap();
        sum += f.density[0] as u64;
    }
    let fades0 = p.stats().crossfades;
    let before = allocs();
    for _ in 0..MEASURED {
        let f = p.next_frame().unwrap();
        sum += f.density[f.density.len() - 1] as u64 + f.attenuation[0] as u64;
    }
    let n = allocs() - before;
    std::hint::black_box(sum);
    (n, p.stats().crossfades - fades0)
}

#[test]
fn steady_state_allocates_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let mut report = Vec::new();
    for (bits, codec) in [
        ([8, 8], Codec::Zstd),
        ([16, 16], Codec::Zstd),
        ([8, 8], Codec::Raw),
    ] {
        let path = dir.path().join(format!("{}{codec:?}.cloudloop", bits[0]));
        common::write(
            &path,
            &Opts {
                bits,
                codec,
                dims: [32, 16, 8],
                ..Opts::default()
            },
        );
        for blend in [BlendMode::Linear, BlendMode::Exact] {
            for threads in [1, 2] {
                let opts = PlayerOptions {
                    seed: 4,
                    blend,
                    threads,
                    ..PlayerOptions::default()
                };
                let at_open = allocs();
                let mut p = Player::open_with(&path, opts).unwrap();
                // The counter sees the allocations of opening (so a 0 below means something).
                assert!(allocs() > at_open);
                let (n, fades) = measure(&mut p);
                assert!(fades > 50, "only {fades} crossfades measured");
                report.push(format!(
                    "{bits:?} {codec:?} {blend:?} threads {threads}: {n} allocations"
                ));
                assert_eq!(n, 0, "{}", report.last().unwrap());
            }
        }
    }
    // A package with a skylight channel (three planes per frame) allocates nothing either.
    let sky = dir.path().join("sky.cloudloop");
    let o = Opts {
        dims: [32, 16, 8],
        ..Opts::default()
    };
    let info = cloudloop_format::ChannelInfo {
        kind: cloudloop_format::ChannelKind::Skylight,
        bits: 8,
        scale: 1.0 / 255.0,
    };
    common::write_channels(
        &sky,
        &o,
        common::table(o.frames, o.interval, o.lo, o.hi, o.seed),
        Some(info),
    );
    for threads in [1, 2] {
        let opts = PlayerOptions {
            seed: 4,
            threads,
            ..PlayerOptions::default()
        };
        let mut p = Player::open_with(&sky, opts).unwrap();
        assert!(p.next_frame().unwrap().has_skylight());
        let (n, fades) = measure(&mut p);
        assert!(fades > 50, "skylight: only {fades} crossfades measured");
        assert_eq!(n, 0, "skylight, threads {threads}: {n} allocations");
    }
    // A seamless loop played forever (a scripted schedule) allocates nothing either.
    let path = dir.path().join("8Zstd.cloudloop");
    let pkg = std::sync::Arc::new(cloudloop_format::Package::open(&path).unwrap());
    let lp = find_loop(&pkg, 24, 0).unwrap();
    for threads in [1, 2] {
        let opts = PlayerOptions {
            threads,
            ..PlayerOptions::default()
        };
        let mut p = Player::with_schedule(pkg.clone(), lp.schedule(), opts).unwrap();
        let (n, fades) = measure(&mut p);
        assert!(fades > 50, "loop: only {fades} crossfades measured");
        assert_eq!(n, 0, "loop, threads {threads}: {n} allocations");
    }
    // Prefetcher: consumer receives and recycles.
    let path = dir.path().join("8Zstd.cloudloop");
    let player = Player::open_with(
        &path,
        PlayerOptions {
            threads: 2,
            ..PlayerOptions::default()
        },
    )
    .unwrap();
    let pre = Prefetcher::spawn(player, 3).unwrap();
    for _ in 0..WARM {
        let f = pre.recv().unwrap();
        pre.recycle(f);
    }
    let before = allocs();
    let mut fades = 0;
    for _ in 0..MEASURED {
        let f = pre.recv().unwrap();
        fades += f.spec.is_crossfade() as u32;
        pre.recycle(f);
    }
    let n = allocs() - before;
    drop(pre);
    assert!(fades > 50);
    assert_eq!(n, 0, "prefetcher: {n} allocations");
    eprintln!("{}", report.join("\n"));
}
