use super::*;
use cloudloop_format::testing::xorshift;
use cloudloop_format::TransitionRow;
use proptest::prelude::*;

fn row(t: &[u32]) -> TransitionRow {
    TransitionRow {
        targets: t.to_vec(),
        probs: vec![1.0 / t.len() as f32; t.len()],
    }
}

/// A random playable table: component `m..n`, every row the no leap where legal plus one or two
/// random leaps that stay in the component; D symmetric, zero diagonal, random.
fn random(n: u32, m: u32, seed: u64) -> (TransitionTable, Vec<f64>) {
    let mut s = seed | 1;
    let rows = (0..n)
        .map(|i| {
            if i < m {
                return row(&[0]);
            }
            let mut t = Vec::new();
            if i + m < n {
                t.push(i);
            }
            for _ in 0..1 + xorshift(&mut s) % 2 {
                // m <= j <= n-1-m, and j + m >= m holds.
                let j = m + (xorshift(&mut s) % (n - 2 * m) as u64) as u32;
                if j != i {
                    t.push(j);
                }
            }
            if t.is_empty() {
                t.push(if i == m { m + 1 } else { m });
            }
            t.sort_unstable();
            t.dedup();
            row(&t)
        })
        .collect();
    let nn = n as usize;
    let mut d = vec![0.0; nn * nn];
    for i in 0..nn {
        for j in i + 1..nn {
            let x = (xorshift(&mut s) % 1000) as f64 / 10.0;
            d[i * nn + j] = x;
            d[j * nn + i] = x;
        }
    }
    let table = TransitionTable {
        rows,
        in_component: (0..n).map(|i| i >= m).collect(),
        reachable_frames: 0,
    };
    (table, d)
}

/// Every closed walk of exactly `k` decisions, by depth-first search from every node: the best
/// `(max, sum)` of its leap costs.
fn brute(t: &TransitionTable, d: &[f64], n: usize, m: usize, k: usize) -> Option<(f64, f64)> {
    let c = playback::window_weights(m);
    let cost = |i: usize, j: usize| {
        if i == j {
            0.0
        } else {
            playback::leap_window_cost(d, n, &c, i, j)
        }
    };
    let mut best: Option<(f64, f64)> = None;
    fn walk(
        t: &TransitionTable,
        (m, start): (usize, usize),
        v: usize,
        left: usize,
        acc: (f64, f64),
        cost: &dyn Fn(usize, usize) -> f64,
        best: &mut Option<(f64, f64)>,
    ) {
        if left == 0 {
            if v == start {
                let better = best.is_none_or(|b| acc.0 < b.0 || (acc.0 == b.0 && acc.1 < b.1));
                if better {
                    *best = Some(acc);
                }
            }
            return;
        }
        for &j in &t.rows[v].targets {
            let x = cost(v, j as usize);
            let next = (acc.0.max(x), acc.1 + x);
            walk(t, (m, start), j as usize + m, left - 1, next, cost, best);
        }
    }
    for s in (0..n).filter(|&s| t.in_component[s]) {
        walk(t, (m, s), s, k, (0.0, 0.0), &cost, &mut best);
    }
    best
}

/// The trace of two periods obeys the contract: every decision point t·m shows the landing of a
/// kept choice of node `choice_{t-1} + m`, the frames before a leap crossfade by eq. 2, the
/// others continue the landing run; and period two repeats period one.
fn check_trace(t: &TransitionTable, lp: &Loop, n: u32, m: u32) {
    let len = lp.length() as usize;
    let specs: Vec<FrameSpec> = lp.schedule().take(2 * len).collect();
    assert_eq!(&specs[..len], &lp.specs()[..]);
    for l in 0..len {
        let (a, b) = (specs[l], specs[l + len]);
        assert_eq!(
            (a.a, a.b, a.w),
            (b.a, b.b, b.w),
            "frame {l} differs across periods"
        );
    }
    let k = lp.decisions().len();
    let mut real = 0;
    for (l, &s) in specs.iter().enumerate() {
        let tt = l / m as usize;
        let r = (l % m as usize) as u32;
        let (node, choice) = lp.decisions()[tt % k];
        let (next_node, next_choice) = lp.decisions()[(tt + 1) % k];
        assert!(t.rows[node as usize].targets.contains(&choice));
        assert!(playback::is_legal_choice(
            node as usize,
            choice as usize,
            n as usize,
            m as usize
        ));
        assert_eq!(
            next_node,
            choice + m,
            "decision {} does not follow {tt}",
            tt + 1
        );
        if r == 0 {
            assert_eq!((s.a, s.b, s.w), (choice, None, 1.0), "landing at {l}");
        } else if next_choice != next_node {
            let kk = m - r;
            let w = playback::leap_weight(kk, m);
            assert_eq!(
                (s.a, s.b, s.w),
                (next_node - kk, Some(next_choice - kk), w),
                "crossfade at {l}"
            );
        } else {
            assert_eq!((s.a, s.b, s.w), (choice + r, None, 1.0), "plain at {l}");
        }
        real += (l < len && s.b.is_none()) as usize;
    }
    assert!((lp.real_frames() - real as f64 / len as f64).abs() < 1e-12);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn optimal_against_brute_force(n in 7u32..13, m in 1u32..3, k in 1usize..7, seed in any::<u64>()) {
        let (t, d) = random(n, m, seed);
        playback::check_table(&t, n as usize, m as usize).unwrap();
        let c = playback::window_weights(m as usize);
        let len = k as u64 * m as u64;
        let want = brute(&t, &d, n as usize, m as usize, k);
        match find_loop_in(&t, &d, n, m, &c, len, 0) {
            Ok(lp) => {
                let (mx, sum) = want.expect("found a loop brute force does not know");
                prop_assert_eq!(lp.length(), len);
                prop_assert_eq!(lp.max_cost(), mx);
                prop_assert!((lp.total_cost() - sum).abs() < 1e-9, "{} vs {}", lp.total_cost(), sum);
                check_trace(&t, &lp, n, m);
            }
            Err(LoopError::NoLoop { below, above, .. }) => {
                prop_assert!(want.is_none());
                // The nearest achievable lengths really are achievable, and none lies between.
                for x in below.iter().chain(&above) {
                    prop_assert!(brute(&t, &d, n as usize, m as usize, (*x / m as u64) as usize).is_some());
                }
                let lo = below.map_or(1, |b| b / m as u64 + 1);
                let hi = above.map_or(k as u64 + 4, |a| a / m as u64);
                for kk in lo..hi {
                    prop_assert!(brute(&t, &d, n as usize, m as usize, kk as usize).is_none(), "{}", kk);
                }
            }
            Err(e) => prop_assert!(false, "{e}"),
        }
    }

    #[test]
    fn tolerance_picks_the_best_length(n in 7u32..12, seed in any::<u64>()) {
        let (t, d) = random(n, 1, seed);
        let c = [1.0];
        let Ok(lp) = find_loop_in(&t, &d, n, 1, &c, 4, 2) else {
            for k in 2..=6 {
                prop_assert!(brute(&t, &d, n as usize, 1, k).is_none());
            }
            return Ok(());
        };
        let best = (2..=6)
            .filter_map(|k| brute(&t, &d, n as usize, 1, k))
            .fold((f64::INFINITY, f64::INFINITY), |a, b| if b.0 < a.0 || (b.0 == a.0 && b.1 < a.1) { b } else { a });
        prop_assert_eq!(lp.max_cost(), best.0);
        prop_assert!((lp.total_cost() - best.1).abs() < 1e-9);
        prop_assert!((2..=6).contains(&lp.length()));
    }
}

/// n = 10, m = 2, component {6, 8}: 6 -> no leap -> 8 -> leap to 4 -> 6. Only multiples of
/// 4 frames loop.
fn one_cycle() -> (TransitionTable, Vec<f64>) {
    let mut rows = vec![row(&[0]); 10];
    rows[6] = row(&[6]);
    rows[8] = row(&[4]);
    let t = TransitionTable {
        rows,
        in_component: (0..10).map(|i| i == 6 || i == 8).collect(),
        reachable_frames: 0,
    };
    let d: Vec<f64> = (0..100)
        .map(|k| ((k / 10) as f64 - (k % 10) as f64).abs())
        .collect();
    (t, d)
}

#[test]
fn impossible_lengths_name_the_nearest() {
    let (t, d) = one_cycle();
    let c = playback::window_weights(2);
    let lp = find_loop_in(&t, &d, 10, 2, &c, 8, 0).unwrap();
    assert_eq!(lp.decisions(), &[(6, 6), (8, 4), (6, 6), (8, 4)]);
    // D'_{8,4} = 1·D_{8,4} + 0.5·D_{7,3} = 4 + 2.
    assert_eq!(lp.leaps().len(), 2);
    assert_eq!(lp.leaps()[0].frame, 2);
    assert_eq!((lp.max_cost(), lp.total_cost()), (6.0, 12.0));
    // 2 frames per decision, 1 of every 4 frames a crossfade.
    assert_eq!(lp.real_frames(), 0.75);
    check_trace(&t, &lp, 10, 2);
    for (l, tol) in [(6, 0), (7, 0), (10, 1)] {
        let e = find_loop_in(&t, &d, 10, 2, &c, l, tol).unwrap_err();
        let msg = e.to_string();
        let (b, a) = if l < 8 { (4, 8) } else { (8, 12) };
        assert!(
            matches!(e, LoopError::NoLoop { below: Some(x), above: Some(y), .. } if x == b && y == a),
            "{msg}"
        );
        assert!(
            msg.contains(&format!("nearest achievable lengths are {b} and {a}")),
            "{msg}"
        );
        assert!(msg.contains("multiples of m = 2"), "{msg}");
    }
    assert!(find_loop_in(&t, &d, 10, 2, &c, 6, 2).is_ok());
    let e = find_loop_in(&t, &d, 10, 2, &c, 2, 0).unwrap_err();
    assert!(
        e.to_string().contains("nearest achievable length is 4"),
        "{e}"
    );
    assert!(matches!(
        find_loop_in(&t, &d, 10, 2, &c, 0, 0),
        Err(LoopError::Request { .. })
    ));
    assert!(matches!(
        find_loop_in(&t, &d, 10, 2, &[1.0], 8, 0),
        Err(LoopError::WindowWeights {
            got: 1,
            interval: 2
        })
    ));
    assert!(matches!(
        find_loop_in(&t, &d[1..], 10, 2, &c, 8, 0),
        Err(LoopError::Distances { .. })
    ));
    let mut nan = d.clone();
    nan[8 * 10 + 4] = f64::NAN;
    assert!(matches!(
        find_loop_in(&t, &nan, 10, 2, &c, 8, 0),
        Err(LoopError::Cost { from: 8, to: 4, .. })
    ));
    assert!(matches!(
        find_loop_in(&t, &d, 10, 3, &[1.0; 3], 8, 0),
        Err(LoopError::Table(_))
    ));
}

#[test]
fn the_worst_leap_comes_first() {
    // n = 12, m = 1 (D' = D). Cycle A: 2 -> 3 -> 4 -leap 1-> node 2, 3 decisions, cost D_41 = 4.
    // Cycle B: 6 -> 7 -leap 5-> node 6, 2 decisions, cost D_75 = 3; and 6 -leap 5-> node 6, one
    // decision, cost D_65 = 3. For 6 frames: A twice is (max 4, sum 8), B three times (3, 9):
    // the smaller worst leap wins although its total is larger.
    let n = 12usize;
    let mut rows: Vec<TransitionRow> = (0..n as u32).map(|i| row(&[i.min(10)])).collect();
    rows[11] = row(&[2]);
    rows[4] = row(&[1, 4]);
    rows[6] = row(&[5, 6]);
    rows[7] = row(&[5, 7]);
    let mut d = vec![10.0; n * n];
    for i in 0..n {
        d[i * n + i] = 0.0;
    }
    let mut set = |i: usize, j: usize, x: f64| {
        d[i * n + j] = x;
        d[j * n + i] = x;
    };
    set(4, 1, 4.0);
    set(6, 5, 3.0);
    set(7, 5, 3.0);
    let t = TransitionTable {
        rows,
        in_component: (0..n).map(|i| i >= 1).collect(),
        reachable_frames: 0,
    };
    let lp = find_loop_in(&t, &d, n as u32, 1, &[1.0], 6, 0).unwrap();
    assert_eq!((lp.max_cost(), lp.total_cost(), lp.length()), (3.0, 9.0, 6));
    assert_eq!(brute(&t, &d, n, 1, 6).unwrap(), (3.0, 9.0));
    check_trace(&t, &lp, n as u32, 1);
}
