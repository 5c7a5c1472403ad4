//! Random leap transitions: the Video Textures model (Schödl et al. 2000, §3.1–3.4) adapted to
//! the crossfade of eq. 2.
//!
//! # Semantics (shared with the player, see CONTRACT.md)
//!
//! Playback is a walk over *decision points*. A decision point with natural continuation `i` (row
//! `i` of the table) chooses a target `j`:
//!
//! * `j == i`, **no leap**: output continues `i, i+1, …`; allowed only while `i + m <= n-1`.
//! * `j != i`, **leap**: allowed iff `i >= m` and `m <= j <= n-1-m`. The `m-1` output frames before
//!   output frame `l` (the one that would have shown `V_i`) crossfade: frame `l-k` shows
//!   `w_k V_{i-k} + (1-w_k) V_{j-k}` with `w_k = k/m`, `k = 1..m-1`; frame `l` shows `V_j`.
//!
//! Either way the next decision point has natural continuation `j + m`, so the *decision graph*
//! has an edge `i -> j + m` for every kept target `j` of row `i`, and between two decisions
//! exactly `m` frames are output (the crossfade of the next leap overlaps frames `j+1..j+m-1`).
//!
//! # Pipeline of [`build_transitions`]
//!
//! 1. Window cost `D'` ([`window_cost`], Schödl §3.2 adapted to eq. 2).
//! 2. `sigma = sigma_factor * mean` of the nonzero `D'` over all valid leaps.
//! 3. Future cost `F` ([`future_cost`], Schödl §3.3, min variant, `p = 1`) over **all** valid
//!    options, solved exactly by policy iteration.
//! 4. `P_ij ∝ exp(-F_ij / sigma)`; keep the no-leap and the leaps that
//!    are local maxima of `P` along `j` (= local minima of `F`, Schödl §3.4), renormalise; drop
//!    options below `prune_threshold` (always keeping the best), renormalise.
//! 5. No dead ends: keep the largest strongly connected component of the decision graph
//!    ([`strongly_connected_components`]), drop targets leaving it. Rows outside it are rewritten
//!    so that every choice gets strictly closer to the component: from *any* start frame the
//!    player enters the component after a bounded number of decisions and stays there forever.
//!
//! Everything is deterministic (no random numbers); ties break toward the lower frame index.

use cloudloop_format::{TransitionParams, TransitionRow, TransitionTable};
use rayon::prelude::*;
use std::collections::VecDeque;

/// Policy-iteration rounds of [`future_cost`] before giving up (it usually needs fewer than 20).
pub const MAX_POLICY_ITERATIONS: usize = 1000;

/// Options of [`build_transitions`].
#[derive(Debug, Clone, PartialEq)]
pub struct TransitionOptions {
    /// Leap interval `m >= 1`: decisions happen every `m` output frames and a leap crossfades
    /// over `m` frames (eq. 2).
    pub interval: usize,
    /// `sigma = sigma_factor * mean` of the nonzero window costs `D'` of all valid leaps.
    pub sigma_factor: f64,
    /// After local-maximum pruning, options whose probability is below this are dropped and the
    /// row is renormalised (the most probable option is always kept). In `[0, 1]`.
    pub prune_threshold: f64,
    /// Future-cost discount (Schödl's alpha), in `[0, 1)`. 0 disables the future cost.
    pub alpha: f64,
}

impl Default for TransitionOptions {
    /// `interval = 5`, `sigma_factor = 0.1`, `prune_threshold = 0.01`, `alpha = 0.99`.
    ///
    /// * `interval = 5`: a four-frame crossfade, and still a decision every 5 frames; the samples
    ///   have 60 frames with a 20-frame period, i.e. 12 decisions per sequence.
    /// * `sigma_factor = 0.1`: Schödl suggests "a small multiple of the average nonzero D'". The
    ///   no-leap costs 0, so a leap of cost `D'` has relative weight `exp(-D'/sigma)`: with 0.1 a
    ///   leap at a tenth of the average window cost is taken about a third as often as the
    ///   continuation, one at half the average (weight `exp(-5)`) falls under the 1 % threshold.
    ///   Measured on `samples/mantaflow-steady` (60 frames, D = sum of squared density
    ///   differences, m = 5): every component row keeps 1–3 leaps, all by whole emitter periods
    ///   (±20 frames), ≈ 24 output frames between leaps; with 0.05 a third of the rows keep no
    ///   leap (≈ 34 frames between leaps), with 0.2 ≈ 14.
    /// * `prune_threshold = 0.01`: removes options a player would practically never take.
    /// * `alpha = 0.99`: per-decision discount of the future cost, long-sighted enough that rows
    ///   several decisions before the end already prefer leaps leading back.
    fn default() -> Self {
        Self {
            interval: 5,
            sigma_factor: 0.1,
            prune_threshold: 0.01,
            alpha: 0.99,
        }
    }
}

/// Result of [`build_transitions`].
#[derive(Debug, Clone, PartialEq)]
pub struct TransitionModel {
    /// Per-row targets and probabilities, the component and its reachable frame count.
    pub table: TransitionTable,
    /// The parameters used, including the absolute sigma.
    pub params: TransitionParams,
    /// `D'` ([`window_cost`]), `n*n` row-major, NaN where undefined (`i < m-1` or `j < m-1`).
    pub window_cost: Vec<f64>,
    /// Human-readable warnings (see [`build_transitions`] for the criteria).
    pub warnings: Vec<String>,
}

/// Why a transition model could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TransitionError {
    /// `m == 0`.
    #[error("transition model: the leap interval m must be at least 1 (got 0)")]
    ZeroInterval,
    /// Fewer than `2m + 2` frames.
    #[error(
        "transition model: too few frames: n = {n} frames with leap interval m = {m}; \
         at least 2m+2 = {min} frames are needed (use more frames or a smaller interval)"
    )]
    TooFewFrames { n: usize, m: usize, min: usize },
    /// The distance matrix is not `n*n`.
    #[error(
        "transition model: distance matrix has {got} entries, expected n*n = {expected} for n = {n}"
    )]
    WrongLength {
        n: usize,
        expected: usize,
        got: usize,
    },
    /// A NaN, infinite or negative distance.
    #[error(
        "transition model: distance D[{i}][{j}] = {value} is not a finite non-negative number"
    )]
    InvalidDistance { i: usize, j: usize, value: f64 },
    /// `sigma_factor * mean nonzero D'` is not a positive finite number (e.g. all frames equal).
    #[error(
        "transition model: sigma = {sigma} (sigma_factor {sigma_factor} x mean nonzero window \
         cost {mean_cost}) is not positive and finite; are all frames identical?"
    )]
    NonPositiveSigma {
        sigma: f64,
        sigma_factor: f64,
        mean_cost: f64,
    },
    /// An option outside its range.
    #[error("transition model: option {name} = {value} is invalid: {expected}")]
    InvalidOption {
        name: &'static str,
        value: f64,
        expected: &'static str,
    },
}

/// Is `j` an allowed option of row `i` for `n` frames and interval `m` (the contract's rule)?
///
/// No leap (`j == i`) iff `i + m <= n-1`; a leap (`j != i`) iff `i >= m` and `m <= j <= n-1-m`.
/// Either way the next decision row, `j + m`, is a frame index.
pub fn is_valid_option(i: usize, j: usize, n: usize, m: usize) -> bool {
    if i >= n || j >= n || m == 0 {
        return false;
    }
    if j == i {
        i + m < n
    } else {
        i >= m && j >= m && j + m < n
    }
}

/// Window weights `c_k = (m-k)/m`, `k = 0..m-1`, of [`window_cost`]: `c_k = 1 - w_k` is the weight
/// of the incoming frame `V_{j-k}` in output frame `l-k` of the crossfade of eq. 2.
pub fn window_weights(m: usize) -> Vec<f64> {
    (0..m).map(|k| (m - k) as f64 / m as f64).collect()
}

/// Window cost of a leap (Schödl §3.2 adapted to the crossfade of eq. 2):
/// `D'_ij = Σ_{k=0}^{m-1} c_k D_{i-k, j-k}`, `c_k = (m-k)/m`.
///
/// Output frame `l-k` of the crossfade shows `w_k V_{i-k} + (1-w_k) V_{j-k}` (`w_k = k/m`) where
/// the unmodified stream would show `V_{i-k}`, so each frame pair is weighted by the share
/// `1-w_k = c_k` of the incoming run. Defined for `i >= m-1` and `j >= m-1`; the other entries are
/// NaN. `d` is `n*n` row-major (eq. 1); the result is too. `D'_ii = 0` when `D` has a zero
/// diagonal. O(n² m), rows in parallel.
pub fn window_cost(d: &[f64], n: usize, m: usize) -> Result<Vec<f64>, TransitionError> {
    if m == 0 {
        return Err(TransitionError::ZeroInterval);
    }
    let expected = n.checked_mul(n).ok_or(TransitionError::WrongLength {
        n,
        expected: usize::MAX,
        got: d.len(),
    })?;
    if d.len() != expected {
        return Err(TransitionError::WrongLength {
            n,
            expected,
            got: d.len(),
        });
    }
    let c = window_weights(m);
    let mut out = vec![f64::NAN; expected];
    if n == 0 {
        return Ok(out);
    }
    out.par_chunks_mut(n).enumerate().for_each(|(i, row)| {
        if i + 1 < m {
            return;
        }
        let row = &mut row[m - 1..];
        row.fill(0.0);
        for (k, &ck) in c.iter().enumerate() {
            // D_{i-k, j-k} for j = m-1..n-1: a contiguous run of row i-k.
            let src = &d[(i - k) * n + (m - 1 - k)..(i - k) * n + (n - k)];
            for (o, &s) in row.iter_mut().zip(src) {
                *o += ck * s;
            }
        }
    });
    Ok(out)
}

/// Solution of the future-cost recursion ([`future_cost`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FutureCost {
    /// `V(v) = min_j F(v, j)`, the discounted cost of playing forever from decision node `v`.
    pub value: Vec<f64>,
    /// The minimising option of every node (ties: lowest `j`).
    pub best: Vec<usize>,
    /// Policy-iteration rounds used.
    pub iterations: usize,
    /// False if [`MAX_POLICY_ITERATIONS`] rounds did not reach a stable policy.
    pub converged: bool,
}

/// Immediate cost of option `j` of row `i`: 0 for no leap, `D'_ij` for a leap.
#[inline]
fn option_cost(wc: &[f64], n: usize, i: usize, j: usize) -> f64 {
    if i == j {
        0.0
    } else {
        wc[i * n + j]
    }
}

/// Calls `f(j)` for every valid option of row `i`, ascending.
#[inline]
fn for_each_option(i: usize, n: usize, m: usize, mut f: impl FnMut(usize)) {
    let (lo, hi) = (m, n - 1 - m);
    if i < lo {
        // Only the continuation (always allowed: i + m < 2m <= n-2).
        f(i);
        return;
    }
    // j == i (inside the range only when i <= hi = n-1-m) is the no-leap; rows i > hi have none.
    for j in lo..=hi {
        f(j);
    }
}

/// Future cost (Schödl §3.3, the Q-learning "min" variant, `p = 1`) on the decision graph:
/// `F(i, j) = c(i, j) + alpha * min_k F(j+m, k)`, with `c(i, i) = 0` and `c(i, j) = D'_ij`.
///
/// Writing `V(v) = min_k F(v, k)`, this is the Bellman equation of a deterministic discounted
/// decision process; it is solved *exactly* by policy iteration: each policy has one successor per
/// node (a functional graph), whose values follow in O(n) from its cycles; improvement costs
/// O(n · options). Switches need a relative gain above 1e-12, so the loop terminates; it is
/// bounded by [`MAX_POLICY_ITERATIONS`]. `wc` is [`window_cost`] (`n*n`); needs `n >= 2m+2`.
pub fn future_cost(
    wc: &[f64],
    n: usize,
    m: usize,
    alpha: f64,
) -> Result<FutureCost, TransitionError> {
    check_geometry(n, m)?;
    if wc.len() != n * n {
        return Err(TransitionError::WrongLength {
            n,
            expected: n * n,
            got: wc.len(),
        });
    }
    check_alpha(alpha)?;

    let q = |v: usize, j: usize, val: &[f64]| option_cost(wc, n, v, j) + alpha * val[j + m];
    // Greedy start: the cheapest immediate option.
    let mut policy: Vec<usize> = (0..n)
        .map(|v| {
            let mut best = (f64::INFINITY, usize::MAX);
            for_each_option(v, n, m, |j| {
                let c = option_cost(wc, n, v, j);
                if c < best.0 || best.1 == usize::MAX {
                    best = (c, j);
                }
            });
            best.1
        })
        .collect();
    let mut value = vec![0.0; n];
    let mut iterations = 0;
    let mut converged = false;
    while iterations < MAX_POLICY_ITERATIONS {
        iterations += 1;
        evaluate_policy(
            &policy,
            n,
            m,
            alpha,
            |v, j| option_cost(wc, n, v, j),
            &mut value,
        );
        let improved: Vec<Option<usize>> = (0..n)
            .into_par_iter()
            .map(|v| {
                let cur = q(v, policy[v], &value);
                let mut best = (cur, policy[v]);
                for_each_option(v, n, m, |j| {
                    let qj = q(v, j, &value);
                    if qj < best.0 {
                        best = (qj, j);
                    }
                });
                let tol = 1e-12 * cur.abs().max(1e-300);
                (best.1 != policy[v] && best.0 < cur - tol).then_some(best.1)
            })
            .collect();
        let mut changed = false;
        for (p, imp) in policy.iter_mut().zip(improved) {
            if let Some(j) = imp {
                *p = j;
                changed = true;
            }
        }
        if !changed {
            converged = true;
            break;
        }
    }
    // Report the lowest-index minimiser (ties) for determinism independent of the path taken.
    let best = (0..n)
        .map(|v| {
            let mut b = (f64::INFINITY, usize::MAX);
            for_each_option(v, n, m, |j| {
                let qj = q(v, j, &value);
                if qj < b.0 {
                    b = (qj, j);
                }
            });
            b.1
        })
        .collect();
    Ok(FutureCost {
        value,
        best,
        iterations,
        converged,
    })
}

/// Exact values of a fixed policy: `V(v) = cost(v, π(v)) + alpha V(π(v) + m)`. Every node has one
/// successor, so each walk ends in a cycle `c_0 -> … -> c_{L-1} -> c_0` with
/// `V(c_0) = Σ_t alpha^t cost_t / (1 - alpha^L)`; the rest follows backwards. O(n).
fn evaluate_policy(
    policy: &[usize],
    n: usize,
    m: usize,
    alpha: f64,
    cost: impl Fn(usize, usize) -> f64,
    value: &mut [f64],
) {
    const NEW: u8 = 0;
    const ON_PATH: u8 = 1;
    const DONE: u8 = 2;
    let succ = |v: usize| policy[v] + m;
    let mut state = vec![NEW; n];
    let mut pos = vec![0usize; n];
    let mut path: Vec<usize> = Vec::new();
    for start in 0..n {
        if state[start] != NEW {
            continue;
        }
        path.clear();
        let mut v = start;
        while state[v] == NEW {
            state[v] = ON_PATH;
            pos[v] = path.len();
            path.push(v);
            v = succ(v);
        }
        if state[v] == ON_PATH {
            let cyc = &path[pos[v]..];
            let len = cyc.len();
            let mut sum = 0.0;
            let mut disc = 1.0;
            for &u in cyc {
                sum += disc * cost(u, policy[u]);
                disc *= alpha;
            }
            value[cyc[0]] = sum / (1.0 - disc);
            state[cyc[0]] = DONE;
            for t in (1..len).rev() {
                let u = cyc[t];
                value[u] = cost(u, policy[u]) + alpha * value[succ(u)];
                state[u] = DONE;
            }
            let keep = pos[v];
            path.truncate(keep);
        }
        for &u in path.iter().rev() {
            value[u] = cost(u, policy[u]) + alpha * value[succ(u)];
            state[u] = DONE;
        }
    }
}

/// `P_ij ∝ exp(-F_ij / sigma)` over the options with future costs `f` of one row (Schödl §3.1
/// with the future cost of §3.3). The minimum is subtracted first, so the best option always has
/// a positive weight.
fn softmin(f: &[f64], sigma: f64) -> Vec<f64> {
    let fmin = f.iter().copied().fold(f64::INFINITY, f64::min);
    let mut p: Vec<f64> = f.iter().map(|&x| (-(x - fmin) / sigma).exp()).collect();
    normalise(&mut p);
    p
}

fn normalise(p: &mut [f64]) {
    let s: f64 = p.iter().sum();
    if s > 0.0 {
        p.iter_mut().for_each(|x| *x /= s);
    }
}

/// Probabilities below this are always dropped, so that every stored `f32` probability is a
/// positive normal number (renormalisation only ever raises probabilities).
const MIN_PROB: f64 = 1e-30;

/// Drops options with probability below `threshold` (at least [`MIN_PROB`]), keeping the most
/// probable one (ties: lowest index), renormalises.
fn threshold_prune(opts: &mut Vec<(usize, f64)>, threshold: f64) {
    let threshold = threshold.max(MIN_PROB);
    let best = opts
        .iter()
        .enumerate()
        .fold((usize::MAX, f64::NEG_INFINITY), |b, (k, &(_, p))| {
            if p > b.1 {
                (k, p)
            } else {
                b
            }
        })
        .0;
    let mut k = 0;
    opts.retain(|&(_, p)| {
        let keep = k == best || p >= threshold;
        k += 1;
        keep
    });
    let mut p: Vec<f64> = opts.iter().map(|o| o.1).collect();
    normalise(&mut p);
    for (o, q) in opts.iter_mut().zip(p) {
        o.1 = q;
    }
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

/// The frames displayed with nonzero weight between decision `(i, j)` and the next decision
/// (semantics of eq. 2): no leap shows `i..i+m-1`; a leap shows `j..j+m-1` plus the crossfade
/// sources `i-m+1..i-1` and `j-m+1..j-1` (weights `k/m` and `1-k/m`, both nonzero). Ascending,
/// without duplicates. Meant for valid options ([`is_valid_option`]); others are clipped at
/// frame 0 rather than panicking (and `m == 0` gives nothing).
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

/// Builds the transition table (Schödl §3.1–3.4 adapted to eq. 2) from the distance matrix `d`
/// (eq. 1: `n*n` row-major, non-negative; symmetric with a zero diagonal in practice).
///
/// See the module documentation for the pipeline. Warnings (documented criteria):
///
/// * *hardly loopable*: fewer than 10 % of the frames `i` have a **backward** leap (`j + m < i`,
///   the only kind that lets playback return to earlier content, apart from `m`-frame self loops
///   `j + m == i`) whose window cost is at most twice the mean adjacent window cost
///   `mean_i D'_{i,i+1}` (the cost of skipping one frame, i.e. ordinary frame-to-frame change).
/// * *small component*: endless playback shows fewer than half of the `n` frames.
/// * the future-cost policy iteration hit its round limit.
pub fn build_transitions(
    d: &[f64],
    n: usize,
    opts: &TransitionOptions,
) -> Result<TransitionModel, TransitionError> {
    let m = opts.interval;
    check_geometry(n, m)?;
    if d.len() != n * n {
        return Err(TransitionError::WrongLength {
            n,
            expected: n * n,
            got: d.len(),
        });
    }
    if !(opts.sigma_factor.is_finite() && opts.sigma_factor > 0.0) {
        return Err(TransitionError::InvalidOption {
            name: "sigma_factor",
            value: opts.sigma_factor,
            expected: "a positive finite number",
        });
    }
    if !(0.0..=1.0).contains(&opts.prune_threshold) {
        return Err(TransitionError::InvalidOption {
            name: "prune_threshold",
            value: opts.prune_threshold,
            expected: "a number in [0, 1]",
        });
    }
    check_alpha(opts.alpha)?;
    if let Some((k, &value)) = d
        .iter()
        .enumerate()
        .find(|(_, &x)| !(x.is_finite() && x >= 0.0))
    {
        return Err(TransitionError::InvalidDistance {
            i: k / n,
            j: k % n,
            value,
        });
    }

    let wc = window_cost(d, n, m)?;
    let (lo, hi) = (m, n - 1 - m);

    // sigma from the mean nonzero D' over all valid leaps.
    let (sum, count) = (m..n)
        .into_par_iter()
        .map(|i| {
            let mut s = 0.0;
            let mut c = 0usize;
            for j in (lo..=hi).filter(|&j| j != i) {
                let x = wc[i * n + j];
                if x > 0.0 {
                    s += x;
                    c += 1;
                }
            }
            (s, c)
        })
        .reduce(|| (0.0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    let mean_cost = if count > 0 { sum / count as f64 } else { 0.0 };
    let sigma = opts.sigma_factor * mean_cost;
    if !(sigma.is_finite() && sigma > 0.0) {
        return Err(TransitionError::NonPositiveSigma {
            sigma,
            sigma_factor: opts.sigma_factor,
            mean_cost,
        });
    }

    let fc = future_cost(&wc, n, m, opts.alpha)?;
    let alpha = opts.alpha;
    let fval = |i: usize, j: usize| option_cost(&wc, n, i, j) + alpha * fc.value[j + m];

    // Local maxima of P along j (= local minima of F) plus the no-leap, then the threshold.
    let pruned: Vec<Vec<(usize, f64)>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let mut js: Vec<usize> = Vec::new();
            if i < lo {
                js.push(i);
            } else {
                for j in lo..=hi {
                    let f = fval(i, j);
                    let left_ok = j == lo || f <= fval(i, j - 1);
                    let right_ok = j == hi || f <= fval(i, j + 1);
                    if j == i || (left_ok && right_ok) {
                        js.push(j);
                    }
                }
            }
            let f: Vec<f64> = js.iter().map(|&j| fval(i, j)).collect();
            let mut row: Vec<(usize, f64)> = js.into_iter().zip(softmin(&f, sigma)).collect();
            threshold_prune(&mut row, opts.prune_threshold);
            row
        })
        .collect();

    // Largest SCC of the pruned decision graph.
    let adj: Vec<Vec<usize>> = pruned
        .iter()
        .map(|r| r.iter().map(|&(j, _)| j + m).collect())
        .collect();
    let comp = strongly_connected_components(&adj);
    let ncomp = comp.iter().copied().max().map_or(0, |c| c + 1);
    let mut size = vec![0usize; ncomp];
    let mut min_node = vec![usize::MAX; ncomp];
    let mut cyclic = vec![false; ncomp];
    for v in 0..n {
        let c = comp[v];
        size[c] += 1;
        min_node[c] = min_node[c].min(v);
        if adj[v].contains(&v) {
            cyclic[c] = true;
        }
    }
    for c in 0..ncomp {
        cyclic[c] |= size[c] > 1;
    }
    // Every node has an option, so some component is cyclic. Largest; ties: lowest frame.
    let keep = (0..ncomp)
        .filter(|&c| cyclic[c])
        .min_by_key(|&c| (std::cmp::Reverse(size[c]), min_node[c]))
        .unwrap_or(0);
    let in_component: Vec<bool> = comp.iter().map(|&c| c == keep).collect();

    // Distances (in decisions) to the component along pruned edges.
    let dist_kept = distances_to(&in_component, n, |v, f| {
        for &w in &adj[v] {
            f(w)
        }
    });
    // Fallback for nodes that cannot reach it that way: all valid options.
    let reach_kept: Vec<bool> = dist_kept.iter().map(|&x| x != usize::MAX).collect();
    let dist_full = distances_to(&reach_kept, n, |v, f| {
        for_each_option(v, n, m, |j| f(j + m))
    });

    let rows: Vec<TransitionRow> = (0..n)
        .into_par_iter()
        .map(|v| {
            let mut row: Vec<(usize, f64)> = if in_component[v] {
                pruned[v]
                    .iter()
                    .copied()
                    .filter(|&(j, _)| in_component[j + m])
                    .collect()
            } else if dist_kept[v] != usize::MAX {
                pruned[v]
                    .iter()
                    .copied()
                    .filter(|&(j, _)| dist_kept[j + m] < dist_kept[v])
                    .collect()
            } else if dist_full[v] != usize::MAX {
                let mut js = Vec::new();
                for_each_option(v, n, m, |j| {
                    if dist_full[j + m] < dist_full[v] {
                        js.push(j)
                    }
                });
                let f: Vec<f64> = js.iter().map(|&j| fval(v, j)).collect();
                let mut r: Vec<(usize, f64)> = js.into_iter().zip(softmin(&f, sigma)).collect();
                threshold_prune(&mut r, opts.prune_threshold);
                r
            } else {
                // Cannot happen (every node reaches frames >= 2m, which contain the component),
                // but keep the pruned options rather than leave the row empty.
                pruned[v].clone()
            };
            let mut p: Vec<f64> = row.iter().map(|o| o.1).collect();
            normalise(&mut p);
            for (o, q) in row.iter_mut().zip(p) {
                o.1 = q;
            }
            TransitionRow {
                targets: row.iter().map(|o| o.0 as u32).collect(),
                probs: row.iter().map(|o| o.1 as f32).collect(),
            }
        })
        .collect();

    // Frames shown by endless playback inside the component.
    let mut shown = vec![false; n];
    for v in (0..n).filter(|&v| in_component[v]) {
        for &j in &rows[v].targets {
            for f in shown_frames(v, j as usize, m) {
                shown[f] = true;
            }
        }
    }
    let reachable = shown.iter().filter(|&&s| s).count();
    let component_nodes = in_component.iter().filter(|&&c| c).count();

    let mut warnings = Vec::new();
    let adjacent: Vec<f64> = (m - 1..n - 1).map(|i| wc[i * n + i + 1]).collect();
    let mean_adjacent = adjacent.iter().sum::<f64>() / adjacent.len() as f64;
    let loopable = (m..n)
        .filter(|&i| {
            (lo..=hi)
                .take_while(|&j| j + m < i)
                .any(|j| wc[i * n + j] <= 2.0 * mean_adjacent)
        })
        .count();
    if loopable * 10 < n {
        warnings.push(format!(
            "sequence is hardly loopable: only {loopable} of {n} frames have a backward leap \
             (j + m < i) with window cost D' <= 2 x the mean adjacent window cost \
             ({mean_adjacent:.4e})"
        ));
    }
    if reachable * 2 < n {
        warnings.push(format!(
            "endless playback shows only {reachable} of {n} frames (the kept component has \
             {component_nodes} decision nodes)"
        ));
    }
    if !fc.converged {
        warnings.push(format!(
            "future cost: policy iteration stopped after {} rounds without converging",
            fc.iterations
        ));
    }

    Ok(TransitionModel {
        table: TransitionTable {
            rows,
            in_component,
            reachable_frames: reachable as u32,
        },
        params: TransitionParams {
            sigma_factor: opts.sigma_factor,
            sigma,
            prune_threshold: opts.prune_threshold,
            alpha: opts.alpha,
            window_weights: window_weights(m),
        },
        window_cost: wc,
        warnings,
    })
}

/// Breadth-first distances (in edges) from every node to the `target` set, along the edges given
/// by `succ(v, visit)`; `usize::MAX` where the set is unreachable. O(nodes + edges).
fn distances_to(
    target: &[bool],
    n: usize,
    succ: impl Fn(usize, &mut dyn FnMut(usize)),
) -> Vec<usize> {
    let mut dist: Vec<usize> = target
        .iter()
        .map(|&t| if t { 0 } else { usize::MAX })
        .collect();
    // Reverse edges make it a plain BFS, O(edges).
    let mut rev: Vec<Vec<usize>> = vec![Vec::new(); n];
    for v in 0..n {
        succ(v, &mut |w| {
            if w < n {
                rev[w].push(v)
            }
        });
    }
    let mut queue: VecDeque<usize> = (0..n).filter(|&v| target[v]).collect();
    while let Some(w) = queue.pop_front() {
        for &v in &rev[w] {
            if dist[v] == usize::MAX {
                dist[v] = dist[w] + 1;
                queue.push_back(v);
            }
        }
    }
    dist
}

/// Stationary distribution of the playback Markov chain over decision nodes (node `v` moves to
/// `j + m` with the probability of target `j`), restricted to `table.in_component`; 0 elsewhere.
///
/// Power iteration on the lazy chain `(I + P) / 2` (same stationary distribution, aperiodic), at
/// most 100 000 steps or until the L1 change is below 1e-13. Edges leaving the component or the
/// table are ignored and rows are renormalised, so a malformed table gives a result, not a panic.
/// Empty if the component is empty.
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
/// ([`stationary_distribution`]). `None` if the component is empty or never leaps (a pure cycle
/// of continuations cannot exist, but a malformed table might claim one).
pub fn mean_frames_between_leaps(table: &TransitionTable, m: usize) -> Option<f64> {
    let pi = stationary_distribution(table, m);
    if pi.is_empty() {
        return None;
    }
    let n = table.rows.len();
    let lambda: f64 = (0..n)
        .filter(|&v| pi[v] > 0.0)
        .map(|v| {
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
                pi[v] * leap / total
            } else {
                0.0
            }
        })
        .sum();
    (lambda > 0.0).then(|| m as f64 / lambda)
}

fn check_geometry(n: usize, m: usize) -> Result<(), TransitionError> {
    if m == 0 {
        return Err(TransitionError::ZeroInterval);
    }
    let min = m.saturating_mul(2).saturating_add(2);
    if n < min {
        return Err(TransitionError::TooFewFrames { n, m, min });
    }
    Ok(())
}

fn check_alpha(alpha: f64) -> Result<(), TransitionError> {
    if !(0.0..1.0).contains(&alpha) {
        return Err(TransitionError::InvalidOption {
            name: "alpha",
            value: alpha,
            expected: "a number in [0, 1)",
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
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
                    is_valid_option(i, j as usize, n, m),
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
                        if is_valid_option(i, j, n, m) {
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
                prop_assert!(is_valid_option(i, b, n, m));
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
    fn option_rule_matches_contract() {
        let (n, m) = (12, 3);
        // No-leap iff i + m <= n-1.
        assert!(is_valid_option(8, 8, n, m));
        assert!(!is_valid_option(9, 9, n, m));
        // Leaps need i >= m and m <= j <= n-1-m.
        assert!(!is_valid_option(2, 5, n, m));
        assert!(is_valid_option(3, 5, n, m));
        assert!(!is_valid_option(5, 2, n, m));
        assert!(is_valid_option(11, 8, n, m));
        assert!(!is_valid_option(11, 9, n, m));
        assert_eq!(shown_frames(5, 5, 3), vec![5, 6, 7]);
        // Leap 9 -> 4: crossfade sources 7, 8 and 2, 3, then 4, 5, 6.
        assert_eq!(shown_frames(9, 4, 3), vec![2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(shown_frames(9, 4, 1), vec![4]);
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
            .all(|&j| (n - 1 - j as usize) % period == 0));
        assert!(
            t.reachable_frames as usize >= n - 2,
            "{}",
            t.reachable_frames
        );
        assert!(model.warnings.is_empty(), "{:?}", model.warnings);
        let f = mean_frames_between_leaps(t, m).unwrap();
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
    fn mean_frames_between_leaps_analytic() {
        // m = 1: node 2 -> (no leap) 3; node 3 -> leap to 1 (node 2) w.p. p, no leap (node 4)
        // w.p. 1-p; node 4 -> (no leap) 5; node 5 -> leap to 2 (node 3).
        // pi_3 = 1/(3-p), leap rate = pi_3 p + pi_5 = pi_3  =>  m / rate = 3 - p.
        let p = 0.25f32;
        let row = |t: &[u32], q: &[f32]| TransitionRow {
            targets: t.to_vec(),
            probs: q.to_vec(),
        };
        let table = TransitionTable {
            rows: vec![
                row(&[0], &[1.0]),
                row(&[1], &[1.0]),
                row(&[2], &[1.0]),
                row(&[1, 3], &[p, 1.0 - p]),
                row(&[4], &[1.0]),
                row(&[2], &[1.0]),
            ],
            in_component: vec![false, false, true, true, true, true],
            reachable_frames: 0,
        };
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
}
