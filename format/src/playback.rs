//! The playback contract: what a transition table means. Pure functions of the table and of the
//! frame count `n` and leap interval `m`, shared by the bake (which builds the table), the
//! player's schedule (which walks it) and inspect (which summarises it). This is the one
//! description of the semantics; everything else points here.
//!
//! # Decision points
//!
//! Playback is a walk over *decision points* (decision nodes). The decision node `i` (row `i` of
//! the [`TransitionTable`]) is reached at an output frame `l` that would naturally show source
//! frame `i`; it chooses a target `j` among `table.rows[i].targets` with the row's
//! probabilities:
//!
//! * `j == i`, **no leap**: output continues `V_i, V_{i+1}, ...`; legal only while `i + m <= n-1`.
//! * `j != i`, **leap**: legal iff `i >= m` and `m <= j <= n-1-m` ([`is_legal_choice`],
//!   [`legal_choices`]). Output frames `l-k`, `k = 1..m-1`, crossfade
//!   `w·V_{i-k} + (1-w)·V_{j-k}` with `w = k/m` (eq. 2, [`leap_weight`]); frame `l-m` shows
//!   `V_{i-m}` alone; frame `l` shows `V_j`, then `V_{j+1}`, ...
//!
//! Either way the next decision node is `j + m` ([`next_node`]), reached at output frame `l + m`:
//! between two decisions exactly `m` frames are output, and the crossfade of the next leap
//! overlaps frames `j+1 .. j+m-1`. A player therefore draws each decision `m` frames ahead, when
//! it outputs the frame showing the previous landing. [`shown_frames`] lists the source frames a
//! choice puts on screen.
//!
//! # The decision graph and the component
//!
//! The *decision graph* ([`decision_graph`]) has an edge `i -> j + m` for every kept target `j`
//! of row `i`. `table.in_component` marks the decision nodes endless playback uses: a player
//! starts at (or snaps to) a node of the component and never leaves it, so every in-component
//! row must be non-empty, hold only legal choices, and lead to in-component nodes only
//! ([`check_table`], which [`crate::Package::open`] runs: an opened package is playable). The
//! bake keeps the largest strongly connected component ([`strongly_connected_components`]) and
//! rewrites the rows outside it so that they lead into it; rows outside the component are never
//! played, and this contract asks nothing of them beyond being well-formed.
//!
//! # Long-run behaviour
//!
//! Inside the component the decisions form a Markov chain (node `v` moves to `j + m` with the
//! probability of target `j`). Its [`stationary_distribution`] gives the long-run share of the
//! decisions taken at each node, and [`mean_frames_between_leaps`] the expected number of output
//! frames between two real leaps, `m / λ` with `λ` the long-run leap probability per decision.
//! [`reachable_frames`] counts the source frames endless playback shows.

use std::ops::Range;

use crate::meta::TransitionTable;

/// Why a transition table cannot be played. Every message names the row (and target).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum TableError {
    /// The leap interval m is 0.
    #[error("leap interval m is 0")]
    ZeroInterval,
    /// Rows or component flags do not match the frame count.
    #[error("{rows} rows and {flags} component flags for {frames} frames")]
    TableSize {
        rows: usize,
        flags: usize,
        frames: usize,
    },
    /// Targets and probabilities of a row differ in length.
    #[error("row {row}: {targets} targets but {probs} probabilities")]
    RowLength {
        row: usize,
        targets: usize,
        probs: usize,
    },
    /// A malformed row (target out of range, unsorted, bad probability).
    #[error("row {row}: {reason}")]
    BadRow { row: usize, reason: String },
    /// No decision node is in the component.
    #[error("no decision node is in the kept component: endless playback is impossible")]
    NoComponent,
    /// An in-component row without a choice.
    #[error("row {row} is in the component but has no targets")]
    EmptyRow { row: usize },
    /// An in-component row holds a choice the contract does not allow.
    #[error("row {row}, target {target}: {reason} (frames {frames}, interval {interval})")]
    BadTarget {
        row: usize,
        target: usize,
        reason: &'static str,
        frames: usize,
        interval: usize,
    },
    /// More reachable frames than frames.
    #[error("{reachable} reachable frames of {frames}")]
    Reachable { reachable: usize, frames: usize },
}

/// Is `j` a legal choice at decision node `i`, for `n` frames and interval `m`?
///
/// No leap (`j == i`) iff `i + m <= n-1`; a leap (`j != i`) iff `i >= m` and `m <= j <= n-1-m`.
/// Either way the next decision node, `j + m`, is a frame index.
pub fn is_legal_choice(i: usize, j: usize, n: usize, m: usize) -> bool {
    if i >= n || j >= n || m == 0 {
        return false;
    }
    if j == i {
        i + m < n
    } else {
        i >= m && j >= m && j + m < n
    }
}

/// The legal choices of decision node `i`, ascending ([`is_legal_choice`] as a range).
///
/// For `i < m` only the no leap (if `i + m <= n-1`); for `i >= m`, every `j` in `m..=n-1-m`,
/// which contains `i` (the no leap) exactly when the no leap is legal.
pub fn legal_choices(i: usize, n: usize, m: usize) -> Range<usize> {
    if m == 0 || i >= n {
        return 0..0;
    }
    if i < m {
        return if i + m < n { i..i + 1 } else { 0..0 };
    }
    m..n.saturating_sub(m).max(m)
}

/// The weight `w = k/m` of the natural continuation `V_{i-k}` in output frame `l - k`,
/// `k = 1..m-1`, of the crossfade before a leap (eq. 2: `w·V_{i-k} + (1-w)·V_{j-k}`).
#[inline]
pub fn leap_weight(k: u32, m: u32) -> f32 {
    k as f32 / m as f32
}

/// Window weights `c_k = (m-k)/m`, `k = 0..m-1`, of the window cost ([`leap_window_cost`]):
/// `c_k = 1 - w_k` ([`leap_weight`]) is the weight of the incoming frame `V_{j-k}` in output frame
/// `l-k` of the crossfade of eq. 2. The bake records them in the metadata
/// (`transition.window_weights`).
pub fn window_weights(m: usize) -> Vec<f64> {
    (0..m).map(|k| (m - k) as f64 / m as f64).collect()
}

/// Window cost of the leap `i -> j` (Schödl §3.2 adapted to the crossfade of eq. 2):
/// `D'_ij = Σ_{k=0}^{m-1} c_k D_{i-k, j-k}`, with `c` = [`window_weights`] (`m = c.len()`).
///
/// Output frame `l-k` of the crossfade shows `w_k V_{i-k} + (1-w_k) V_{j-k}` where the
/// unmodified stream would show `V_{i-k}`, so each frame pair is weighted by the share
/// `1-w_k = c_k` of the incoming run. `d` is the `n×n` row-major distance matrix (eq. 1).
/// Defined for `i, j >= m-1` (every leap of a legal choice); `NaN` otherwise or when an index is
/// past the matrix. [`window_cost_row`] computes a whole row the same way, faster.
pub fn leap_window_cost(d: &[f64], n: usize, c: &[f64], i: usize, j: usize) -> f64 {
    let m = c.len();
    if m == 0 || i + 1 < m || j + 1 < m || i >= n || j >= n || d.len() < n * n {
        return f64::NAN;
    }
    c.iter()
        .enumerate()
        .map(|(k, &ck)| ck * d[(i - k) * n + (j - k)])
        .sum()
}

/// Row `i` of the window cost matrix: `out[j] = `[`leap_window_cost`]`(d, n, c, i, j)` for every
/// `j`, computed as `m` contiguous runs of rows of `d` (cache-friendly; the bake runs it on every
/// row in parallel). `out` holds `n` values; entries where the cost is undefined are `NaN`.
/// Agrees with [`leap_window_cost`] up to the summation order (`c_k` ascending in `k` both ways).
pub fn window_cost_row(d: &[f64], n: usize, c: &[f64], i: usize, out: &mut [f64]) {
    let m = c.len();
    out.fill(f64::NAN);
    if m == 0 || i + 1 < m || i >= n || out.len() < n || d.len() < n * n {
        return;
    }
    let row = &mut out[m - 1..n];
    row.fill(0.0);
    for (k, &ck) in c.iter().enumerate() {
        // D_{i-k, j-k} for j = m-1..n-1: a contiguous run of row i-k.
        let src = &d[(i - k) * n + (m - 1 - k)..(i - k) * n + (n - k)];
        for (o, &s) in row.iter_mut().zip(src) {
            *o += ck * s;
        }
    }
}

/// The decision node that follows choice `j`: `j + m`.
#[inline]
pub fn next_node(j: usize, m: usize) -> usize {
    j + m
}

/// The source frames displayed with nonzero weight between decision `(i, j)` and the next
/// decision: no leap shows `i..i+m-1`; a leap shows `j..j+m-1` plus the crossfade sources
/// `i-m+1..i-1` and `j-m+1..j-1` (weights `k/m` and `1-k/m` of eq. 2, both nonzero). Ascending,
/// without duplicates. Meant for legal choices; others are clipped at frame 0 rather than
/// panicking (and `m == 0` gives nothing).
pub fn shown_frames(i: usize, j: usize, m: usize) -> Vec<usize> {
    if m == 0 {
        return Vec::new();
    }
    let mut f: Vec<usize> = if i == j {
        (i..i.saturating_add(m)).collect()
    } else {
        (j.saturating_sub(m - 1)..j.saturating_add(m))
            .chain(i.saturating_sub(m - 1)..i)
            .collect()
    };
    f.sort_unstable();
    f.dedup();
    f
}

/// The decision graph of `table`: for every row `i`, the nodes `j + m` of its targets, in target
/// order. Edges past the last row are dropped (a validated table has none in the component).
pub fn decision_graph(table: &TransitionTable, m: usize) -> Vec<Vec<usize>> {
    let n = table.rows.len();
    table
        .rows
        .iter()
        .map(|r| {
            r.targets
                .iter()
                .map(|&j| next_node(j as usize, m))
                .filter(|&w| w < n)
                .collect()
        })
        .collect()
}

/// Strongly connected components of a directed graph given as adjacency lists (iterative Tarjan,
/// no recursion). Returns the component id of every node; ids are dense, `0..count`, in the order
/// Tarjan completes them (reverse topological order of the condensation). Edges to nodes
/// `>= adj.len()` are ignored.
pub fn strongly_connected_components(adj: &[Vec<usize>]) -> Vec<usize> {
    let n = adj.len();
    const UNSET: usize = usize::MAX;
    let mut index = vec![UNSET; n];
    let mut low = vec![0usize; n];
    let mut on_stack = vec![false; n];
    let mut comp = vec![UNSET; n];
    let mut stack: Vec<usize> = Vec::new();
    // DFS frames: (node, next edge position).
    let mut call: Vec<(usize, usize)> = Vec::new();
    let mut next_index = 0;
    let mut next_comp = 0;
    for root in 0..n {
        if index[root] != UNSET {
            continue;
        }
        call.push((root, 0));
        index[root] = next_index;
        low[root] = next_index;
        next_index += 1;
        stack.push(root);
        on_stack[root] = true;
        while let Some(&mut (v, ref mut e)) = call.last_mut() {
            if let Some(&w) = adj[v].get(*e) {
                *e += 1;
                if w >= n {
                    continue;
                }
                if index[w] == UNSET {
                    index[w] = next_index;
                    low[w] = next_index;
                    next_index += 1;
                    stack.push(w);
                    on_stack[w] = true;
                    call.push((w, 0));
                } else if on_stack[w] {
                    low[v] = low[v].min(index[w]);
                }
            } else {
                call.pop();
                if let Some(&(parent, _)) = call.last() {
                    low[parent] = low[parent].min(low[v]);
                }
                if low[v] == index[v] {
                    while let Some(w) = stack.pop() {
                        on_stack[w] = false;
                        comp[w] = next_comp;
                        if w == v {
                            break;
                        }
                    }
                    next_comp += 1;
                }
            }
        }
    }
    comp
}

/// Number of distinct source frames endless playback inside the component shows: the union of
/// [`shown_frames`] over every in-component row and target.
pub fn reachable_frames(table: &TransitionTable, m: usize) -> usize {
    let n = table.rows.len();
    let mut shown = vec![false; n];
    for (v, r) in table.rows.iter().enumerate() {
        if !table.in_component.get(v).copied().unwrap_or(false) {
            continue;
        }
        for &j in &r.targets {
            for f in shown_frames(v, j as usize, m) {
                if f < n {
                    shown[f] = true;
                }
            }
        }
    }
    shown.iter().filter(|&&s| s).count()
}

/// Check that `table` is playable for `n` frames and interval `m` (see the module docs): every
/// row well-formed (targets `< n`, strictly ascending, one finite probability `>= 0` per target,
/// summing to 1 unless the row is empty); at least one in-component node; every in-component row
/// non-empty, with legal choices only, each leading to an in-component node; the recorded
/// reachable frame count at most `n`.
pub fn check_table(table: &TransitionTable, n: usize, m: usize) -> Result<(), TableError> {
    if m == 0 {
        return Err(TableError::ZeroInterval);
    }
    if table.rows.len() != n || table.in_component.len() != n {
        return Err(TableError::TableSize {
            rows: table.rows.len(),
            flags: table.in_component.len(),
            frames: n,
        });
    }
    let comp = &table.in_component;
    for (i, r) in table.rows.iter().enumerate() {
        let bad = |reason: String| Err(TableError::BadRow { row: i, reason });
        if r.targets.len() != r.probs.len() {
            return Err(TableError::RowLength {
                row: i,
                targets: r.targets.len(),
                probs: r.probs.len(),
            });
        }
        if let Some(&j) = r.targets.iter().find(|&&j| j as usize >= n) {
            return bad(format!("target {j} outside 0..{n}"));
        }
        if r.targets.windows(2).any(|w| w[0] >= w[1]) {
            return bad("targets not strictly ascending".into());
        }
        if r.probs.iter().any(|p| !(p.is_finite() && *p >= 0.0)) {
            return bad("probability not finite and ≥ 0".into());
        }
        if !r.probs.is_empty() {
            let sum: f64 = r.probs.iter().map(|&p| p as f64).sum();
            if (sum - 1.0).abs() > 1e-3 {
                return bad(format!("probabilities sum to {sum}"));
            }
        }
        if !comp[i] {
            continue;
        }
        if r.targets.is_empty() {
            return Err(TableError::EmptyRow { row: i });
        }
        for &j in &r.targets {
            let j = j as usize;
            let reason = if is_legal_choice(i, j, n, m) {
                (!comp[next_node(j, m)])
                    .then_some("the next decision node j + m is outside the component")
            } else if j == i {
                Some("no leap needs i + m <= n - 1")
            } else if i < m {
                Some("a leap needs i >= m")
            } else {
                Some("a leap target needs m <= j <= n - 1 - m")
            };
            if let Some(reason) = reason {
                return Err(TableError::BadTarget {
                    row: i,
                    target: j,
                    reason,
                    frames: n,
                    interval: m,
                });
            }
        }
    }
    if !comp.contains(&true) {
        return Err(TableError::NoComponent);
    }
    if table.reachable_frames as usize > n {
        return Err(TableError::Reachable {
            reachable: table.reachable_frames as usize,
            frames: n,
        });
    }
    Ok(())
}

/// Stationary distribution of the decision chain (node `v` moves to `j + m` with the probability
/// of target `j`), restricted to `table.in_component`; 0 elsewhere.
///
/// Power iteration on the lazy chain `(I + P) / 2` (same stationary distribution, aperiodic), at
/// most 100 000 steps or until the L1 change is below 1e-13. Edges leaving the component or the
/// table are ignored and rows are renormalised, so an unchecked table gives a result, not a
/// panic. Empty if the component is empty.
pub fn stationary_distribution(table: &TransitionTable, m: usize) -> Vec<f64> {
    let n = table.rows.len();
    let inside = |v: usize| table.in_component.get(v).copied().unwrap_or(false);
    let edges: Vec<Vec<(usize, f64)>> = (0..n)
        .map(|v| {
            if !inside(v) {
                return Vec::new();
            }
            let r = &table.rows[v];
            let mut e: Vec<(usize, f64)> = r
                .targets
                .iter()
                .zip(&r.probs)
                .filter_map(|(&j, &p)| {
                    let w = (j as usize).checked_add(m)?;
                    (w < n && inside(w) && p > 0.0).then_some((w, p as f64))
                })
                .collect();
            let s: f64 = e.iter().map(|x| x.1).sum();
            e.iter_mut().for_each(|x| x.1 /= s);
            e
        })
        .collect();
    let k = (0..n)
        .filter(|&v| inside(v) && !edges[v].is_empty())
        .count();
    if k == 0 {
        return Vec::new();
    }
    let mut pi: Vec<f64> = (0..n)
        .map(|v| {
            if inside(v) && !edges[v].is_empty() {
                1.0 / k as f64
            } else {
                0.0
            }
        })
        .collect();
    let mut next = vec![0.0; n];
    for _ in 0..100_000 {
        next.iter_mut().zip(&pi).for_each(|(x, &p)| *x = 0.5 * p);
        for (v, e) in edges.iter().enumerate() {
            for &(w, p) in e {
                next[w] += 0.5 * pi[v] * p;
            }
        }
        let s: f64 = next.iter().sum();
        next.iter_mut().for_each(|x| *x /= s);
        let change: f64 = next.iter().zip(&pi).map(|(a, b)| (a - b).abs()).sum();
        std::mem::swap(&mut pi, &mut next);
        if change < 1e-13 {
            break;
        }
    }
    pi
}

/// Mean number of output frames between two real leaps during endless playback: `m / λ`, with
/// `λ = Σ_v π_v Σ_{j != v} P_vj` the long-run leap probability per decision
/// ([`stationary_distribution`]). `None` if the component is empty or never leaps.
pub fn mean_frames_between_leaps(table: &TransitionTable, m: usize) -> Option<f64> {
    let pi = stationary_distribution(table, m);
    if pi.is_empty() {
        return None;
    }
    let lambda: f64 = pi
        .iter()
        .enumerate()
        .filter(|&(_, &p)| p > 0.0)
        .map(|(v, &p)| {
            let r = &table.rows[v];
            let total: f64 = r.probs.iter().map(|&p| p as f64).sum();
            let leap: f64 = r
                .targets
                .iter()
                .zip(&r.probs)
                .filter(|(&j, _)| j as usize != v)
                .map(|(_, &p)| p as f64)
                .sum();
            if total > 0.0 {
                p * leap / total
            } else {
                0.0
            }
        })
        .sum();
    (lambda > 0.0).then(|| m as f64 / lambda)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::meta::TransitionRow;
    use proptest::prelude::*;

    fn row(t: &[u32], q: &[f32]) -> TransitionRow {
        TransitionRow {
            targets: t.to_vec(),
            probs: q.to_vec(),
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

    #[test]
    fn choice_rule() {
        let (n, m) = (12, 3);
        // No-leap iff i + m <= n-1.
        assert!(is_legal_choice(8, 8, n, m));
        assert!(!is_legal_choice(9, 9, n, m));
        // Leaps need i >= m and m <= j <= n-1-m.
        assert!(!is_legal_choice(2, 5, n, m));
        assert!(is_legal_choice(3, 5, n, m));
        assert!(!is_legal_choice(5, 2, n, m));
        assert!(is_legal_choice(11, 8, n, m));
        assert!(!is_legal_choice(11, 9, n, m));
        assert_eq!(shown_frames(5, 5, 3), vec![5, 6, 7]);
        // Leap 9 -> 4: crossfade sources 7, 8 and 2, 3, then 4, 5, 6.
        assert_eq!(shown_frames(9, 4, 3), vec![2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(shown_frames(9, 4, 1), vec![4]);
    }

    proptest! {
        #[test]
        fn legal_choices_is_the_rule(n in 0usize..30, m in 0usize..8, i in 0usize..32) {
            let want: Vec<usize> = (0..n).filter(|&j| is_legal_choice(i, j, n, m)).collect();
            let got: Vec<usize> = legal_choices(i, n, m).collect();
            prop_assert_eq!(got, want);
        }

        #[test]
        fn scc_matches_mutual_reachability(n in 1usize..25, edges in prop::collection::vec((0usize..25, 0usize..25), 0..60)) {
            let mut adj = vec![Vec::new(); n];
            for (a, b) in edges {
                if a < n && b < n {
                    adj[a].push(b);
                }
            }
            let comp = strongly_connected_components(&adj);
            let r: Vec<Vec<bool>> = (0..n).map(|v| reach(&adj, v)).collect();
            for u in 0..n {
                for v in 0..n {
                    prop_assert_eq!(comp[u] == comp[v], r[u][v] && r[v][u], "{} {}", u, v);
                }
            }
            let count = comp.iter().copied().max().map_or(0, |c| c + 1);
            prop_assert!((0..count).all(|c| comp.contains(&c)), "ids not dense");
            // Reverse topological order: an edge never goes to a later-completed component.
            for (u, es) in adj.iter().enumerate() {
                prop_assert!(es.iter().all(|&w| comp[w] <= comp[u]));
            }
        }
    }

    #[test]
    fn window_cost_row_matches_the_definition() {
        let n = 9;
        let d: Vec<f64> = (0..n * n)
            .map(|k| ((k / n) as f64 - (k % n) as f64).powi(2) + (k % 5) as f64)
            .collect();
        assert_eq!(window_weights(4), vec![1.0, 0.75, 0.5, 0.25]);
        for m in 1..4 {
            let c = window_weights(m);
            let mut row = vec![0.0; n];
            for i in 0..n {
                window_cost_row(&d, n, &c, i, &mut row);
                for (j, &x) in row.iter().enumerate() {
                    let want = leap_window_cost(&d, n, &c, i, j);
                    assert!(
                        want.is_nan() == x.is_nan() && (want.is_nan() || (want - x).abs() < 1e-12),
                        "{m} {i} {j}"
                    );
                    if i + 1 >= m && j + 1 >= m {
                        let direct: f64 = (0..m)
                            .map(|k| (m - k) as f64 / m as f64 * d[(i - k) * n + j - k])
                            .sum();
                        assert!((direct - x).abs() < 1e-12);
                    } else {
                        assert!(x.is_nan());
                    }
                }
            }
        }
        assert!(leap_window_cost(&d, n, &[], 3, 3).is_nan());
        assert!(leap_window_cost(&d, n, &[1.0], 9, 3).is_nan());
    }

    /// m = 1: node 2 -> (no leap) 3; node 3 -> leap to 1 (node 2) w.p. p, no leap (node 4)
    /// w.p. 1-p; node 4 -> (no leap) 5; node 5 -> leap to 2 (node 3).
    fn analytic_table(p: f32) -> TransitionTable {
        TransitionTable {
            rows: vec![
                row(&[0], &[1.0]),
                row(&[1], &[1.0]),
                row(&[2], &[1.0]),
                row(&[1, 3], &[p, 1.0 - p]),
                row(&[4], &[1.0]),
                row(&[2], &[1.0]),
            ],
            in_component: vec![false, false, true, true, true, true],
            reachable_frames: 4,
        }
    }

    #[test]
    fn mean_frames_between_leaps_analytic() {
        // pi_3 = 1/(3-p), leap rate = pi_3 p + pi_5 = pi_3  =>  m / rate = 3 - p.
        let p = 0.25f32;
        let table = analytic_table(p);
        let pi = stationary_distribution(&table, 1);
        let p = p as f64;
        let want = [
            0.0,
            0.0,
            p / (3.0 - p),
            1.0 / (3.0 - p),
            (1.0 - p) / (3.0 - p),
            (1.0 - p) / (3.0 - p),
        ];
        for (a, b) in pi.iter().zip(want) {
            assert!((a - b).abs() < 1e-9, "{pi:?}");
        }
        let f = mean_frames_between_leaps(&table, 1).unwrap();
        assert!((f - (3.0 - p)).abs() < 1e-9, "{f}");
        assert!(mean_frames_between_leaps(&TransitionTable::default(), 1).is_none());
        // Frames 1..=4 are shown (frame 5 never: node 5 leaps, and m = 1 has no crossfade).
        assert_eq!(reachable_frames(&table, 1), 4);
        assert_eq!(
            decision_graph(&table, 1),
            vec![vec![1], vec![2], vec![3], vec![2, 4], vec![5], vec![3]]
        );
    }

    #[test]
    fn check_table_names_the_row_and_target() {
        let ok = analytic_table(0.25);
        check_table(&ok, 6, 1).unwrap();
        assert_eq!(check_table(&ok, 6, 0), Err(TableError::ZeroInterval));
        assert!(matches!(
            check_table(&ok, 7, 1),
            Err(TableError::TableSize { frames: 7, .. })
        ));
        // Rows outside the component are not played: anything well-formed goes.
        let mut t = ok.clone();
        t.rows[1] = row(&[5], &[1.0]);
        check_table(&t, 6, 1).unwrap();
        // A leap out of the component, a no leap too close to the end, a leap from i < m.
        let mut t = ok.clone();
        t.rows[4] = row(&[0], &[1.0]);
        let e = check_table(&t, 6, 1).unwrap_err();
        assert!(
            matches!(
                e,
                TableError::BadTarget {
                    row: 4,
                    target: 0,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("row 4, target 0"), "{e}");
        let mut t = ok.clone();
        t.rows[5] = row(&[5], &[1.0]);
        let e = check_table(&t, 6, 1).unwrap_err();
        assert!(e.to_string().contains("i + m <= n - 1"), "{e}");
        // Read with m = 2, row 3's leap to 1 lands before frame m.
        let e = check_table(&ok, 6, 2).unwrap_err();
        assert!(
            matches!(
                e,
                TableError::BadTarget {
                    row: 3,
                    target: 1,
                    ..
                }
            ),
            "{e}"
        );
        // The component must lead into itself.
        let mut t = ok.clone();
        t.in_component[4] = false;
        let e = check_table(&t, 6, 1).unwrap_err();
        assert!(e.to_string().contains("outside the component"), "{e}");
        let mut t = ok.clone();
        t.in_component = vec![false; 6];
        assert_eq!(check_table(&t, 6, 1), Err(TableError::NoComponent));
        let mut t = ok.clone();
        t.rows[3] = row(&[], &[]);
        assert_eq!(check_table(&t, 6, 1), Err(TableError::EmptyRow { row: 3 }));
        let mut t = ok.clone();
        t.rows[3] = row(&[1, 3], &[0.5, 0.6]);
        assert!(check_table(&t, 6, 1)
            .unwrap_err()
            .to_string()
            .contains("row 3: probabilities sum to"));
        let mut t = ok;
        t.reachable_frames = 7;
        assert!(check_table(&t, 6, 1).is_err());
    }
}
