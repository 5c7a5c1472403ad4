//! Tests of the transition model.

use super::*;
use proptest::prelude::*;

/// Symmetric, zero-diagonal matrix from the strict upper triangle.
fn symmetric(n: usize, upper: &[f64]) -> Vec<f64> {
    let mut d = vec![0.0; n * n];
    let mut it = upper.iter();
    for i in 0..n {
        for j in i + 1..n {
            let x = *it.next().unwrap();
            d[i * n + j] = x;
            d[j * n + i] = x;
        }
    }
    d
}

/// Deterministic pseudo-random numbers in [0, 1) (splitmix64), for fixed test data.
fn noise(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    move || {
        s = s.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = s;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Squared Euclidean distances between feature vectors (an eq. 1 stand-in).
fn sq_dist(x: &[Vec<f64>]) -> Vec<f64> {
    let n = x.len();
    let mut d = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            d[i * n + j] = x[i].iter().zip(&x[j]).map(|(a, b)| (a - b) * (a - b)).sum();
        }
    }
    d
}

fn opts(m: usize) -> TransitionOptions {
    TransitionOptions {
        interval: m,
        ..TransitionOptions::default()
    }
}

fn reach(adj: &[Vec<usize>], from: usize) -> Vec<bool> {
    let mut seen = vec![false; adj.len()];
    let mut stack = vec![from];
    seen[from] = true;
    while let Some(v) = stack.pop() {
        for &w in &adj[v] {
            if !seen[w] {
                seen[w] = true;
                stack.push(w);
            }
        }
    }
    seen
}

/// Frames displayed with nonzero weight, built independently of [`shown_frames`]: for every
/// pair of consecutive decisions (v, j) then (v' = j+m, j') inside the component, the output
/// frames from the one showing V_j up to the one before the next decision frame are
/// V_j, then k = m-1..1: (k/m) V_{v'-k} + (1-k/m) V_{j'-k} (or V_{v'-k} without a leap).
fn reference_reachable(table: &TransitionTable, m: usize) -> usize {
    let n = table.rows.len();
    let mut shown = vec![false; n];
    for v in (0..n).filter(|&v| table.in_component[v]) {
        for &j in &table.rows[v].targets {
            let j = j as usize;
            let v2 = j + m;
            shown[j] = true;
            for &j2 in &table.rows[v2].targets {
                let j2 = j2 as usize;
                for k in 1..m {
                    let w = k as f64 / m as f64;
                    if w > 0.0 {
                        shown[v2 - k] = true;
                    }
                    if j2 != v2 && 1.0 - w > 0.0 {
                        shown[j2 - k] = true;
                    }
                }
            }
        }
    }
    shown.iter().filter(|&&s| s).count()
}

/// Invariants every model must satisfy; returns the model's successor lists.
fn check_model(model: &TransitionModel, n: usize, m: usize) -> Result<(), TestCaseError> {
    let t = &model.table;
    // The playback contract accepts it (what a package open checks).
    prop_assert_eq!(playback::check_table(t, n, m), Ok(()));
    prop_assert_eq!(t.rows.len(), n);
    prop_assert_eq!(t.in_component.len(), n);
    prop_assert_eq!(model.window_cost.len(), n * n);
    prop_assert_eq!(&model.params.window_weights, &window_weights(m));
    for (i, r) in t.rows.iter().enumerate() {
        prop_assert!(!r.targets.is_empty(), "row {} empty", i);
        prop_assert_eq!(r.targets.len(), r.probs.len());
        prop_assert!(
            r.targets.windows(2).all(|w| w[0] < w[1]),
            "row {} unsorted",
            i
        );
        for &j in &r.targets {
            prop_assert!(
                playback::is_legal_choice(i, j as usize, n, m),
                "row {} has invalid option {}",
                i,
                j
            );
            if j as usize == i {
                prop_assert!(i + m < n, "no-leap in row {}", i);
            } else {
                prop_assert!(i >= m && j as usize >= m && j as usize + m < n);
            }
        }
        let s: f64 = r.probs.iter().map(|&p| p as f64).sum();
        prop_assert!((s - 1.0).abs() < 1e-5, "row {} sums to {}", i, s);
        prop_assert!(r.probs.iter().all(|&p| p > 0.0 && p.is_finite()));
    }
    let adj: Vec<Vec<usize>> = t
        .rows
        .iter()
        .map(|r| r.targets.iter().map(|&j| j as usize + m).collect())
        .collect();
    let comp: Vec<usize> = (0..n).filter(|&v| t.in_component[v]).collect();
    prop_assert!(!comp.is_empty());
    // No dead ends: component rows stay inside, and it is strongly connected.
    for &v in &comp {
        prop_assert!(
            adj[v].iter().all(|&w| t.in_component[w]),
            "row {} leaves",
            v
        );
        let r = reach(&adj, v);
        prop_assert!(
            comp.iter().all(|&w| r[w]),
            "component not strongly connected"
        );
    }
    // Outside the component the graph is acyclic (Kahn), so every walk gets in.
    let outside: Vec<usize> = (0..n).filter(|&v| !t.in_component[v]).collect();
    let mut indeg = vec![0usize; n];
    for &v in &outside {
        for &w in &adj[v] {
            if !t.in_component[w] {
                indeg[w] += 1;
            }
        }
    }
    let mut queue: Vec<usize> = outside.iter().copied().filter(|&v| indeg[v] == 0).collect();
    let mut removed = 0;
    while let Some(v) = queue.pop() {
        removed += 1;
        for &w in &adj[v] {
            if !t.in_component[w] {
                indeg[w] -= 1;
                if indeg[w] == 0 {
                    queue.push(w);
                }
            }
        }
    }
    prop_assert_eq!(removed, outside.len(), "cycle outside the component");
    prop_assert_eq!(t.reachable_frames as usize, reference_reachable(t, m));
    Ok(())
}

fn sym_matrix() -> impl Strategy<Value = (usize, usize, Vec<f64>)> {
    (1usize..5)
        .prop_flat_map(|m| (Just(m), 2 * m + 2..40))
        .prop_flat_map(|(m, n)| {
            (
                Just(m),
                Just(n),
                prop::collection::vec(0.0f64..1.0, n * (n - 1) / 2),
            )
        })
        .prop_map(|(m, n, up)| (m, n, symmetric(n, &up)))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn random_matrices_give_valid_models((m, n, d) in sym_matrix(), alpha in 0.0f64..0.999,
                                         sf in 0.02f64..1.0, thr in 0.0f64..0.2) {
        let o = TransitionOptions { interval: m, sigma_factor: sf, prune_threshold: thr, alpha };
        let model = build_transitions(&d, n, &o).unwrap();
        check_model(&model, n, m)?;
        // Every row keeps Schödl's ratios: P_a / P_b = exp(-(F_a - F_b) / sigma) with the
        // future cost F = c + alpha V(j+m) (pruning and renormalising preserve ratios).
        let fc = future_cost(&model.window_cost, n, m, alpha).unwrap();
        let sigma = model.params.sigma;
        for (i, r) in model.table.rows.iter().enumerate() {
            let f = |j: u32| {
                let j = j as usize;
                let c = if j == i { 0.0 } else { model.window_cost[i * n + j] };
                c + alpha * fc.value[j + m]
            };
            // Component rows keep only leaps at local minima of F along j (Schödl §3.4).
            if model.table.in_component[i] {
                let (lo, hi) = (m as u32, (n - 1 - m) as u32);
                for &j in r.targets.iter().filter(|&&j| j as usize != i) {
                    prop_assert!(j == lo || f(j) <= f(j - 1), "row {} leap {} not a minimum", i, j);
                    prop_assert!(j == hi || f(j) <= f(j + 1), "row {} leap {} not a minimum", i, j);
                }
            }
            for (a, &ja) in r.targets.iter().enumerate() {
                let (jb, pb) = (r.targets[0], r.probs[0]);
                let got = (r.probs[a] as f64 / pb as f64).ln();
                let want = -(f(ja) - f(jb)) / sigma;
                prop_assert!((got - want).abs() < 1e-4, "row {} {} vs {}: {} {}", i, ja, jb, got, want);
            }
        }
        let again = build_transitions(&d, n, &o).unwrap();
        prop_assert_eq!(&again.table, &model.table, "not deterministic");
        prop_assert_eq!(&again.params, &model.params);
        prop_assert!(again.window_cost.iter().zip(&model.window_cost).all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn random_point_clouds_give_valid_models(m in 1usize..5, extra in 0usize..30, seed in 0u64..1000) {
        let n = 2 * m + 2 + extra;
        let mut r = noise(seed);
        let x: Vec<Vec<f64>> = (0..n).map(|_| (0..3).map(|_| r()).collect()).collect();
        let model = build_transitions(&sq_dist(&x), n, &opts(m)).unwrap();
        check_model(&model, n, m)?;
    }


    #[test]
    fn future_cost_matches_value_iteration((m, n, d) in sym_matrix(), alpha in 0.0f64..0.99) {
        let wc = window_cost(&d, n, m).unwrap();
        let fc = future_cost(&wc, n, m, alpha).unwrap();
        prop_assert!(fc.converged);
        // Reference: plain Jacobi value iteration V <- min_j c(v,j) + alpha V(j+m).
        let mut v = vec![0.0f64; n];
        for _ in 0..6000 {
            let next: Vec<f64> = (0..n).map(|i| {
                let mut best = f64::INFINITY;
                for j in 0..n {
                    if playback::is_legal_choice(i, j, n, m) {
                        let c = if i == j { 0.0 } else { wc[i * n + j] };
                        best = best.min(c + alpha * v[j + m]);
                    }
                }
                best
            }).collect();
            v = next;
        }
        for i in 0..n {
            prop_assert!((fc.value[i] - v[i]).abs() <= 1e-9 * (1.0 + v[i].abs()),
                "node {}: {} vs {}", i, fc.value[i], v[i]);
            let b = fc.best[i];
            prop_assert!(playback::is_legal_choice(i, b, n, m));
            let cb = if i == b { 0.0 } else { wc[i * n + b] };
            prop_assert!((cb + alpha * fc.value[b + m] - fc.value[i]).abs() <= 1e-9 * (1.0 + v[i]));
        }
    }
}

#[test]
fn window_cost_matches_direct_sum_and_analytic_case() {
    let (n, m) = (13, 4);
    let mut r = noise(7);
    let up: Vec<f64> = (0..n * (n - 1) / 2).map(|_| r()).collect();
    let d = symmetric(n, &up);
    let wc = window_cost(&d, n, m).unwrap();
    for i in 0..n {
        for j in 0..n {
            let x = wc[i * n + j];
            if i + 1 < m || j + 1 < m {
                assert!(x.is_nan(), "({i},{j}) should be undefined");
                continue;
            }
            // Incoming weight 1 - w_k of output frame l-k, w_k = k/m.
            let direct: f64 = (0..m)
                .map(|k| (1.0 - k as f64 / m as f64) * d[(i - k) * n + (j - k)])
                .sum();
            assert!((x - direct).abs() < 1e-12, "({i},{j}): {x} vs {direct}");
        }
    }
    // D_ij = |i - j|  =>  D'_ij = |i - j| * sum c_k = |i - j| (m+1)/2.
    let d: Vec<f64> = (0..n * n).map(|k| (k / n).abs_diff(k % n) as f64).collect();
    let wc = window_cost(&d, n, m).unwrap();
    for i in m - 1..n {
        for j in m - 1..n {
            let want = i.abs_diff(j) as f64 * (m + 1) as f64 / 2.0;
            assert!((wc[i * n + j] - want).abs() < 1e-12);
        }
    }
    assert_eq!(window_weights(4), vec![1.0, 0.75, 0.5, 0.25]);
}

#[test]
fn periodic_sequence_leaps_at_period_multiples() {
    let (n, m, period): (usize, usize, usize) = (60, 3, 10);
    let d: Vec<f64> = (0..n * n)
        .map(|k| {
            let (i, j) = (k / n, k % n);
            let a = std::f64::consts::TAU * (i as f64 - j as f64) / period as f64;
            if i == j {
                0.0
            } else if i.abs_diff(j) % period == 0 {
                0.02
            } else {
                1.0 + 0.5 * (1.0 - a.cos())
            }
        })
        .collect();
    let model = build_transitions(&d, n, &opts(m)).unwrap();
    check_model(&model, n, m).unwrap();
    let t = &model.table;
    let mut leaps = 0;
    for (i, r) in t
        .rows
        .iter()
        .enumerate()
        .filter(|(i, _)| t.in_component[*i])
    {
        for &j in &r.targets {
            if j as usize != i {
                leaps += 1;
                assert_eq!(i.abs_diff(j as usize) % period, 0, "leap {i} -> {j}");
            }
        }
    }
    assert!(leaps >= 20, "only {leaps} leaps");
    // Rows near the end must leap, and do so back by whole periods.
    assert!(t.rows[n - 1]
        .targets
        .iter()
        .all(|&j| (n - 1 - j as usize).is_multiple_of(period)));
    assert!(
        t.reachable_frames as usize >= n - 2,
        "{}",
        t.reachable_frames
    );
    assert!(model.warnings.is_empty(), "{:?}", model.warnings);
    let f = playback::mean_frames_between_leaps(t, m).unwrap();
    assert!(f >= m as f64 && f < n as f64, "{f}");
}

#[test]
fn growing_plume_has_no_dead_ends_but_warns() {
    let (n, m): (usize, usize) = (40, 3);
    let d: Vec<f64> = (0..n * n)
        .map(|k| ((k / n).abs_diff(k % n) as f64).powi(2))
        .collect();
    let model = build_transitions(&d, n, &opts(m)).unwrap();
    check_model(&model, n, m).unwrap();
    assert!(
        model.warnings.iter().any(|w| w.contains("hardly loopable")),
        "{:?}",
        model.warnings
    );
    assert!(model
        .warnings
        .iter()
        .any(|w| w.contains("playback shows only")));
    // The periodic counterpart has no such warning (see above); the last rows must leap.
    for i in n - m..n {
        assert!(!model.table.rows[i].targets.contains(&(i as u32)));
    }
}

#[test]
fn last_rows_have_no_continuation_first_rows_only_continue() {
    let (n, m) = (30, 4);
    let mut r = noise(3);
    let x: Vec<Vec<f64>> = (0..n).map(|_| (0..4).map(|_| r()).collect()).collect();
    let model = build_transitions(&sq_dist(&x), n, &opts(m)).unwrap();
    for (i, row) in model.table.rows.iter().enumerate() {
        if i + m > n - 1 {
            assert!(!row.targets.contains(&(i as u32)), "row {i}");
        }
        if i < m {
            assert_eq!(row.targets, vec![i as u32], "row {i}");
        }
    }
}

#[test]
fn periodic_with_noise_model_like_the_steady_sample() {
    // 60 frames, 20-frame period (the orbiting emitter of samples/mantaflow-steady), a slow
    // drift and per-frame noise in a 12-dimensional feature space; defaults.
    let (n, period) = (60, 20.0);
    let mut r = noise(11);
    let x: Vec<Vec<f64>> = (0..n)
        .map(|t| {
            let a = std::f64::consts::TAU * t as f64 / period;
            let mut v = vec![
                a.cos(),
                a.sin(),
                0.4 * (2.0 * a).cos(),
                0.4 * (2.0 * a).sin(),
            ];
            v.push(0.004 * t as f64);
            v.extend((0..7).map(|_| 0.08 * (r() - 0.5)));
            v
        })
        .collect();
    let d = sq_dist(&x);
    let o = TransitionOptions::default();
    let m = o.interval;
    let model = build_transitions(&d, n, &o).unwrap();
    check_model(&model, n, m).unwrap();
    let t = &model.table;
    assert!(model.warnings.is_empty(), "{:?}", model.warnings);
    let rows_with_leaps = (0..n)
        .filter(|&i| t.in_component[i] && t.rows[i].targets.iter().any(|&j| j as usize != i))
        .count();
    assert!(rows_with_leaps >= 10, "{rows_with_leaps}");
    for i in (0..n).filter(|&i| t.in_component[i]) {
        for &j in &t.rows[i].targets {
            let off = i.abs_diff(j as usize) % 20;
            assert!(j as usize == i || off <= 1 || off >= 19, "leap {i} -> {j}");
        }
    }
    assert!(t.reachable_frames >= 50, "{}", t.reachable_frames);
}

#[test]
fn unreachable_second_loop_is_led_into_the_kept_component() {
    // Two unrelated periodic parts: frames 0..34 (period 5) and 35..59 (period 4), far apart.
    // Each part loops on its own (the second one as two SCCs: with m = 2 and period 4 the
    // parity of a decision node never changes); the first, largest one must be kept and the
    // rows of the second part must be rewritten to lead into it (fallback over all options).
    let (n, m, split): (usize, usize, usize) = (60, 2, 35);
    let d: Vec<f64> = (0..n * n)
        .map(|k| {
            let (i, j) = (k / n, k % n);
            let (a, b) = (i < split, j < split);
            let p = if a { 5 } else { 4 };
            if i == j {
                0.0
            } else if a != b {
                50.0
            } else if i.abs_diff(j) % p == 0 {
                0.05
            } else {
                1.0
            }
        })
        .collect();
    let model = build_transitions(&d, n, &opts(m)).unwrap();
    check_model(&model, n, m).unwrap();
    let t = &model.table;
    assert!((0..n).filter(|&v| t.in_component[v]).all(|v| v < split));
    for v in split + 2 * m..n {
        assert!(!t.in_component[v], "{v}");
    }
    // Rows in the second half that must leave it do so, with leaps into the first half.
    assert!(t.rows[n - 1]
        .targets
        .iter()
        .all(|&j| (j as usize) + m < split));
}

#[test]
fn errors() {
    let n = 9;
    let d = vec![1.0; n * n];
    let e = build_transitions(&d, n, &opts(4)).unwrap_err();
    assert_eq!(
        e,
        TransitionError::TooFewFrames {
            n: 9,
            m: 4,
            min: 10
        }
    );
    let msg = e.to_string();
    assert!(
        msg.contains("n = 9") && msg.contains("m = 4") && msg.contains("10"),
        "{msg}"
    );
    assert_eq!(
        build_transitions(&d, n, &opts(0)).unwrap_err(),
        TransitionError::ZeroInterval
    );
    assert!(matches!(
        build_transitions(&d[1..], n, &opts(2)),
        Err(TransitionError::WrongLength {
            n: 9,
            expected: 81,
            got: 80
        })
    ));
    let mut bad = d.clone();
    bad[2 * n + 5] = f64::NAN;
    assert!(matches!(
        build_transitions(&bad, n, &opts(2)),
        Err(TransitionError::InvalidDistance { i: 2, j: 5, .. })
    ));
    bad[2 * n + 5] = -1.0;
    assert!(build_transitions(&bad, n, &opts(2)).is_err());
    let zero = vec![0.0; n * n];
    assert!(matches!(
        build_transitions(&zero, n, &opts(2)),
        Err(TransitionError::NonPositiveSigma { .. })
    ));
    for o in [
        TransitionOptions {
            alpha: 1.0,
            ..opts(2)
        },
        TransitionOptions {
            sigma_factor: 0.0,
            ..opts(2)
        },
        TransitionOptions {
            prune_threshold: 1.5,
            ..opts(2)
        },
    ] {
        assert!(matches!(
            build_transitions(&d, n, &o),
            Err(TransitionError::InvalidOption { .. })
        ));
    }
    assert!(window_cost(&d, n, 0).is_err());
    assert!(future_cost(&d, n, 4, 0.5).is_err());
}
