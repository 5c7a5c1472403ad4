//! The schedule against an independent reconstruction of the playback semantics.

mod common;

use cloudloop_format::TransitionTable;
use cloudloop_player::{FrameSpec, Schedule};

/// The effective start and first decision frame by the documented rules.
fn start_rules(t: &TransitionTable, n: u32, m: u32, start: u32) -> (u32, u64, u32) {
    let comp = |d: u32| t.in_component[d as usize];
    let from = |lo: u32| (lo..n).find(|&d| comp(d));
    let s = if from(start).is_some() {
        start
    } else {
        from(0).unwrap()
    };
    let d = from(s + m).or_else(|| from(s)).unwrap();
    (s, (d - s) as u64, d)
}

/// Rebuild the whole stream from the choices it shows at the decision frames and the rules
/// (eq. 2 around every leap), and compare. Returns the number of leaps.
fn check_structure(specs: &[FrameSpec], t: &TransitionTable, n: u32, m: u32, start: u32) -> usize {
    let (s, d0, node0) = start_rules(t, n, m, start);
    let len = specs.len() as u64;
    // expected[l] = (a, b, w); fill plain continuation, then overwrite blend windows.
    let mut expected: Vec<(u32, Option<u32>, f32)> = vec![(u32::MAX, None, 1.0); specs.len()];
    // Before the first decision: start, start + 1, ...
    for l in 0..d0.min(len) {
        expected[l as usize] = (s + l as u32, None, 1.0);
    }
    let (mut l, mut i, mut leaps) = (d0, node0, 0);
    while l < len {
        assert!(
            t.in_component[i as usize],
            "decision node {i} outside the component"
        );
        let shown = specs[l as usize];
        assert_eq!(shown.b, None, "decision frame {l} is blended");
        let j = shown.a;
        assert!(
            t.rows[i as usize].targets.contains(&j),
            "frame {l}: {j} is not a target of row {i}"
        );
        // Frames l .. l+m-1 show j, j+1, ... (until the next decision's blend overwrites).
        for k in 0..m as u64 {
            if l + k < len {
                expected[(l + k) as usize] = (j + k as u32, None, 1.0);
            }
        }
        if j != i {
            leaps += 1;
            for k in 1..m as u64 {
                if l >= k {
                    let w = k as f32 / m as f32;
                    expected[(l - k) as usize] = (i - k as u32, Some(j - k as u32), w);
                }
            }
        }
        i = j + m;
        l += m as u64;
    }
    // The last m frames may belong to a decision beyond the end of the run.
    let checked = specs.len().saturating_sub(m as usize);
    for (l, (sp, e)) in specs.iter().zip(&expected).take(checked).enumerate() {
        assert_eq!(sp.frame, l as u64);
        assert!(sp.a < n && sp.b.is_none_or(|b| b < n), "frame {l}: {sp:?}");
        assert!(sp.w > 0.0 && sp.w <= 1.0);
        assert_eq!(sp.b.is_none(), sp.w == 1.0, "frame {l}: {sp:?}");
        assert_eq!(
            (sp.a, sp.b),
            (e.0, e.1),
            "frame {l}: {sp:?}, expected {e:?}"
        );
        assert!(
            (sp.w - e.2).abs() < 1e-6,
            "frame {l}: {sp:?}, expected {e:?}"
        );
    }
    leaps
}

fn run(t: &TransitionTable, n: u32, m: u32, seed: u64, start: u32, len: usize) -> Vec<FrameSpec> {
    Schedule::new(t, n, m, seed, start)
        .unwrap()
        .take(len)
        .collect()
}

#[test]
fn long_run_has_the_eq2_structure() {
    let (n, m) = (30, 3);
    let t = common::table(n, m, 6, 29, 11);
    let specs = run(&t, n, m, 2024, 0, 20_000);
    let leaps = check_structure(&specs, &t, n, m, 0);
    let fades = specs.iter().filter(|s| s.is_crossfade()).count();
    assert_eq!(fades, leaps * (m as usize - 1));
    assert!(
        leaps > 1000,
        "only {leaps} leaps: the table has real choices"
    );
    // Every frame from the first component node to n - 2 is shown (n - 1 never is: a landing
    // j <= n - 1 - m shows at most j + m - 1 before the next decision).
    for f in 6..29u32 {
        assert!(specs.iter().any(|s| s.a == f), "frame {f} never shown");
    }
}

#[test]
fn other_intervals_and_tables() {
    for (n, m, lo, hi, seed) in [
        (40, 4, 8, 39, 1),
        (25, 2, 2, 24, 2),
        (30, 5, 10, 29, 3),
        (12, 1, 1, 11, 4),
    ] {
        let t = common::table(n, m, lo, hi, seed);
        let specs = run(&t, n, m, seed, 0, 5000);
        let leaps = check_structure(&specs, &t, n, m, 0);
        assert!(leaps > 100, "{n} {m}: {leaps} leaps");
    }
}

#[test]
fn deterministic_per_seed_and_seed_sensitive() {
    let (n, m) = (30, 3);
    let t = common::table(n, m, 6, 29, 11);
    let a = run(&t, n, m, 7, 4, 20_000);
    let b = run(&t, n, m, 7, 4, 20_000);
    assert_eq!(a, b);
    let c = run(&t, n, m, 8, 4, 20_000);
    assert_ne!(a, c);
    // Iterator and next_spec agree, and a clone continues identically.
    let mut s = Schedule::new(&t, n, m, 7, 4).unwrap();
    for e in &a[..100] {
        assert_eq!(s.next_spec(), *e);
    }
    let mut s2 = s.clone();
    for _ in 0..1000 {
        assert_eq!(s.next_spec(), s2.next().unwrap());
    }
}

#[test]
fn every_start_including_snapped_ones() {
    let (n, m) = (30, 3);
    // Component 6..=20: starts 21..29 lie past it and snap to 6.
    // (9, 10): start 7 or 8 has its first decision 1-2 frames in (blends cut at frame 0).
    for (lo, hi) in [(6, 20), (3, 29), (9, 15), (9, 10)] {
        let t = common::table(n, m, lo, hi, 3);
        for start in 0..n {
            let s = Schedule::new(&t, n, m, 99, start).unwrap();
            let (eff, d0, node) = start_rules(&t, n, m, start);
            assert_eq!(s.start(), eff);
            assert_eq!(s.start_adjusted(), eff != start);
            assert_eq!(
                (s.first_decision().frame, s.first_decision().node),
                (d0, node)
            );
            let specs: Vec<_> = s.take(2000).collect();
            check_structure(&specs, &t, n, m, start);
            if d0 >= m as u64 {
                // Frames 0 ..= d0 - m are plain from the (effective) start; frame 0 shows it.
                for (l, sp) in specs[..=(d0 - m as u64) as usize].iter().enumerate() {
                    assert_eq!((sp.a, sp.b), (eff + l as u32, None));
                }
            }
        }
    }
    let t = common::table(n, m, 6, 20, 3);
    let s = Schedule::new(&t, n, m, 0, 25).unwrap();
    assert_eq!(
        (s.start(), s.requested_start(), s.start_adjusted()),
        (6, 25, true)
    );
}

#[test]
fn choice_frequencies_follow_the_probabilities() {
    let (n, m) = (30, 3);
    let t = common::table(n, m, 6, 29, 11);
    let specs = run(&t, n, m, 5, 0, 300_000);
    let (_, d0, node0) = start_rules(&t, n, m, 0);
    let mut counts = vec![vec![0u64; 0]; n as usize];
    for (i, r) in t.rows.iter().enumerate() {
        counts[i] = vec![0; r.targets.len()];
    }
    let (mut l, mut i) = (d0 as usize, node0);
    while l < specs.len() {
        let j = specs[l].a;
        let k = t.rows[i as usize]
            .targets
            .iter()
            .position(|&x| x == j)
            .unwrap();
        counts[i as usize][k] += 1;
        i = j + m;
        l += m as usize;
    }
    let mut tested = 0;
    for (i, c) in counts.iter().enumerate() {
        let total: u64 = c.iter().sum();
        if total < 1000 {
            continue;
        }
        for (k, &x) in c.iter().enumerate() {
            let p = t.rows[i].probs[k] as f64;
            let sd = (p * (1.0 - p) / total as f64).sqrt();
            let f = x as f64 / total as f64;
            assert!(
                (f - p).abs() < 5.0 * sd + 1e-3,
                "row {i} target {k}: {f} vs {p}"
            );
        }
        tested += 1;
    }
    assert!(tested >= 10, "{tested} rows with enough visits");
}

#[test]
fn errors_instead_of_panics() {
    let t = common::table(30, 3, 6, 29, 1);
    assert!(Schedule::new(&t, 30, 3, 0, 30).is_err());
    assert!(Schedule::new(&t, 31, 3, 0, 0).is_err());
    let mut none = t.clone();
    none.in_component.iter_mut().for_each(|c| *c = false);
    let e = Schedule::new(&none, 30, 3, 0, 0).unwrap_err();
    assert!(e.to_string().contains("component"), "{e}");
    // The same table read with a larger interval breaks the leap rules.
    let e = Schedule::new(&t, 30, 7, 0, 0).unwrap_err();
    assert!(e.to_string().contains("row"), "{e}");
}

/// inspect's "expected segment length" is the long-run number of output frames per leap: compare
/// it with a count over a long stream of the package's own schedule.
#[test]
fn inspect_expected_segment_length_matches_a_long_stream() {
    let dir = tempfile::tempdir().unwrap();
    for (lo, hi, seed) in [(6, 29, 11), (3, 29, 4), (9, 20, 7)] {
        let path = dir.path().join(format!("t{seed}.cloudloop"));
        let o = common::Opts {
            frames: 30,
            interval: 3,
            lo,
            hi,
            seed,
            ..common::Opts::default()
        };
        common::write(&path, &o);
        let pkg = cloudloop_format::Package::open(&path).unwrap();
        let expected = cloudloop_format::Inspection::of(&pkg)
            .transitions
            .expected_segment_length;
        let mut s = Schedule::for_package(&pkg, 12345, 0).unwrap();
        let (mut leaps, mut first, mut last) = (0u64, None, 0u64);
        for _ in 0..200_000 {
            let d = s.pending_decision();
            if s.position() == d.frame {
                first.get_or_insert(d.frame);
                last = d.frame;
                leaps += (d.choice != d.node) as u64;
            }
            s.next_spec();
        }
        let measured = (last - first.unwrap()) as f64 / leaps as f64;
        eprintln!("lo {lo} hi {hi}: inspect {expected:.3}, stream {measured:.3} ({leaps} leaps)");
        assert!(leaps > 5000, "{leaps} leaps");
        assert!(
            (measured - expected).abs() < 0.02 * expected,
            "inspect says {expected} frames per leap, a 200 000-frame stream shows {measured}"
        );
    }
}
