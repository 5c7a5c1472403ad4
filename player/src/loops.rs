//! Seamless loops of a requested length (Schödl et al. 2000, "video loops"): a closed walk
//! through the package's decision graph, played forever as a [`Schedule`].
//!
//! The walk obeys the playback contract ([`cloudloop_format::playback`]): every step is a kept
//! choice of the transition table (an edge `i -> j + m` of the decision graph), so every leap is
//! crossfaded per eq. 2 exactly as in the endless stream, across the wrap point too. A walk of K
//! decisions is `K·m` output frames: only multiples of `m` are possible.
//!
//! # Cost and order
//!
//! A "no leap" costs 0; a leap `i -> j` costs its window cost `D'_ij`
//! ([`playback::leap_window_cost`], from the stored D and the recorded window weights; the
//! table's future cost F is not stored and not wanted here: a loop has no future). Loops are
//! ordered by `(max, sum)` of their leap costs, lexicographically: first the least visible worst
//! seam, then the least total; ties go to the length nearest the requested one, then the
//! shorter, then the walk through the lowest node.
//!
//! # Algorithm (with N component nodes, E kept choices, W = ⌈N/64⌉, K_max = ⌊(L+T)/m⌋)
//!
//! A plain min-sum DP cannot order `(max, sum)` pairs, and one DP per start node costs
//! `O(N·K·E)` (≈ 5·10⁹ steps for n = L = 2000, m = 5). Instead:
//!
//! 1. **Existence, all starts at once** (`Graph::closed_lengths`): `R_t[v]` is the bitset of
//!    start nodes with a walk of `t` edges to `v`; `R_0[v] = {v}`, `R_{t+1}[w] = ⋃ R_t[u]` over
//!    the edges `u -> w` allowed by a cost threshold τ. A closed walk of length t exists iff some
//!    `v ∈ R_t[v]`. `O(K_max·E·W)` word operations per threshold, every length of the range at
//!    once.
//! 2. **Bottleneck**: binary search over the sorted distinct leap costs for the smallest τ* that
//!    admits a closed walk of a length in range: `O(log E)` passes of step 1.
//! 3. **Min-sum at τ*** (`Graph::min_sum_from`): every closed walk contains an edge that does
//!    not go forward (a no leap advances by m, so returning needs a leap back), and its smallest
//!    node `s` is entered by such an edge. So only the heads `s` of backward edges at τ* that
//!    step 1 marks as closing are starts, and the DP from `s` stays on nodes `>= s` (each
//!    cycle is found exactly once, from its smallest node). Min-plus DP over `t = 1..K_max`:
//!    `O(S·K_max·E)` for `S` such starts, in parallel; at τ* the graph is sparse (the no leaps
//!    plus the few leaps at or below the bottleneck), and `S` is small. The winner is re-run
//!    once with predecessors (`K·N` entries) to read the walk back.
//!
//! Total `O(log E · K_max·E·N/64 + S·K_max·E)`. When no length in range is possible, step 1
//! runs once more on all edges up to `K_max + N` (every cycle is at most N long, so some
//! multiple of one lies in any window of N lengths) to name the nearest achievable lengths.

use cloudloop_format::playback::{self, TableError};
use cloudloop_format::{Package, TransitionTable};
use rayon::prelude::*;
use serde::Serialize;

use crate::error::PlayerError;
use crate::schedule::{FrameSpec, Schedule};

/// Largest `K_max · N` (predecessor entries, 4 bytes each) a loop search accepts: 1 GiB.
pub const MAX_SEARCH_CELLS: u64 = 1 << 28;

/// Most component nodes a loop search accepts: its two `N × N` start bitsets (N²/8 bytes each)
/// then take 256 MiB.
pub const MAX_NODES: u64 = 1 << 15;

/// One leap of a loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoopLeap {
    /// Output frame of the decision: the frame that shows the landing `V_to`.
    pub frame: u64,
    /// Decision node i (the source frame the output would naturally show).
    pub from: u32,
    /// Target j.
    pub to: u32,
    /// Window cost `D'_ij`.
    pub cost: f64,
}

/// What `cloudloop-play loop --json` prints (see [`Loop::report`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LoopReport {
    pub requested: u64,
    pub length: u64,
    pub leaps: Vec<LoopLeap>,
    pub max_cost: f64,
    pub total_cost: f64,
    /// Share of the loop's output frames that are an unblended source frame.
    pub real_frames: f64,
}

/// Why no loop was found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LoopError {
    /// The table breaks the playback contract.
    #[error("transition table: {0}")]
    Table(#[from] TableError),
    /// The recorded window weights do not match the interval.
    #[error("{got} window weights recorded for interval m = {interval}")]
    WindowWeights { got: usize, interval: u32 },
    /// The distance matrix does not hold n×n values.
    #[error("distance matrix of {got} values for {frames} frames")]
    Distances { got: usize, frames: u32 },
    /// A kept leap has no finite window cost.
    #[error("leap {from} -> {to}: window cost {cost} is not a finite number >= 0")]
    Cost { from: u32, to: u32, cost: f64 },
    /// The requested length is 0 or the search would be too large.
    #[error("length {length} ± {tolerance}: {reason}")]
    Request {
        length: u64,
        tolerance: u64,
        reason: String,
    },
    /// No closed walk has a length in range.
    #[error("{}", no_loop_message(*.length, *.tolerance, *.interval, *.below, *.above))]
    NoLoop {
        length: u64,
        tolerance: u64,
        interval: u32,
        /// Nearest achievable length below the range, in output frames.
        below: Option<u64>,
        /// Nearest achievable length above the range, in output frames.
        above: Option<u64>,
    },
}

fn no_loop_message(
    length: u64,
    tolerance: u64,
    m: u32,
    below: Option<u64>,
    above: Option<u64>,
) -> String {
    let what = if tolerance == 0 {
        format!("no seamless loop of exactly {length} frames")
    } else {
        format!(
            "no seamless loop of {}..={} frames",
            length.saturating_sub(tolerance),
            length.saturating_add(tolerance)
        )
    };
    let nearest = match (below, above) {
        (Some(b), Some(a)) => format!("the nearest achievable lengths are {b} and {a}"),
        (Some(b), None) | (None, Some(b)) => format!("the nearest achievable length is {b}"),
        (None, None) => "no loop is achievable at any length".to_string(),
    };
    format!("{what} (loops are whole numbers of decisions, multiples of m = {m}); {nearest}")
}

/// A seamless loop: K decisions, `K·m` output frames, played by [`Loop::schedule`].
#[derive(Debug, Clone, PartialEq)]
pub struct Loop {
    n: u32,
    m: u32,
    requested: u64,
    /// `(node, choice)` of decision t, at output frame `t·m`.
    decisions: Vec<(u32, u32)>,
    leaps: Vec<LoopLeap>,
    max_cost: f64,
    total_cost: f64,
}

impl Loop {
    /// Length in output frames (`K·m`).
    pub fn length(&self) -> u64 {
        self.decisions.len() as u64 * self.m as u64
    }
    /// The length that was asked for.
    pub fn requested(&self) -> u64 {
        self.requested
    }
    /// The decisions `(node i, choice j)`, decision t at output frame `t·m`.
    pub fn decisions(&self) -> &[(u32, u32)] {
        &self.decisions
    }
    /// The real leaps (choice != node), in order.
    pub fn leaps(&self) -> &[LoopLeap] {
        &self.leaps
    }
    /// The worst leap's window cost.
    pub fn max_cost(&self) -> f64 {
        self.max_cost
    }
    /// The sum of the leaps' window costs.
    pub fn total_cost(&self) -> f64 {
        self.total_cost
    }
    /// The endless schedule that repeats the loop: period [`Loop::length`].
    pub fn schedule(&self) -> Schedule {
        Schedule::looped(self.n, self.m, &self.decisions)
            .expect("a found loop is a closed walk of legal choices")
    }
    /// The loop's output frames, one period.
    pub fn specs(&self) -> Vec<FrameSpec> {
        self.schedule().take(self.length() as usize).collect()
    }
    /// Share of the output frames that are an unblended source frame.
    pub fn real_frames(&self) -> f64 {
        let specs = self.specs();
        let real = specs.iter().filter(|s| !s.is_crossfade()).count();
        real as f64 / specs.len().max(1) as f64
    }
    /// The `--json` report.
    pub fn report(&self) -> LoopReport {
        LoopReport {
            requested: self.requested,
            length: self.length(),
            leaps: self.leaps.clone(),
            max_cost: self.max_cost,
            total_cost: self.total_cost,
            real_frames: self.real_frames(),
        }
    }
}

/// Find the best loop of `length ± tolerance` output frames in `pkg` (see the module docs);
/// errors name the package.
pub fn find_loop(pkg: &Package, length: u64, tolerance: u64) -> Result<Loop, PlayerError> {
    let meta = pkg.meta();
    find_loop_in(
        pkg.transitions(),
        &pkg.distances(),
        meta.frames,
        meta.interval,
        &meta.transition.window_weights,
        length,
        tolerance,
    )
    .map_err(|source| PlayerError::Loop {
        path: pkg.path().to_path_buf(),
        source,
    })
}

/// [`find_loop`] on plain data: the table of `n` frames, interval `m`, the `n×n` distance
/// matrix `d` (eq. 1) and the window weights `c` (`m` of them).
pub fn find_loop_in(
    table: &TransitionTable,
    d: &[f64],
    n: u32,
    m: u32,
    c: &[f64],
    length: u64,
    tolerance: u64,
) -> Result<Loop, LoopError> {
    playback::check_table(table, n as usize, m as usize)?;
    if c.len() != m as usize {
        return Err(LoopError::WindowWeights {
            got: c.len(),
            interval: m,
        });
    }
    if d.len() as u64 != n as u64 * n as u64 {
        return Err(LoopError::Distances {
            got: d.len(),
            frames: n,
        });
    }
    let request = |reason: String| LoopError::Request {
        length,
        tolerance,
        reason,
    };
    let mu = m as u64;
    let kmin = length.saturating_sub(tolerance).max(1).div_ceil(mu);
    let kmax = length.saturating_add(tolerance) / mu;
    if length == 0 {
        return Err(request("a loop needs at least one frame".into()));
    }
    let g = Graph::new(table, d, n as usize, m as usize, c)?;
    let nodes = g.nodes.len() as u64;
    if nodes > MAX_NODES {
        return Err(request(format!(
            "{nodes} component nodes: the search's start bitsets (N²/4 bytes) allow at most \
             {MAX_NODES}"
        )));
    }
    let search = kmax.max(kmin).saturating_add(nodes);
    if search.saturating_mul(nodes) > MAX_SEARCH_CELLS {
        return Err(request(format!(
            "too long to search: {search} decisions x {nodes} nodes is over {MAX_SEARCH_CELLS}"
        )));
    }
    let no_loop = |g: &Graph| {
        let ok = g.closed_lengths(f64::INFINITY, search as usize, None);
        // kmin <= kmax + 1 always: below the range is 1..kmin, above it kmax+1.. .
        let below = (1..kmin.min(ok.len() as u64))
            .rev()
            .find(|&k| ok[k as usize]);
        let above = (kmax + 1..ok.len() as u64).find(|&k| ok[k as usize]);
        LoopError::NoLoop {
            length,
            tolerance,
            interval: m,
            below: below.map(|k| k * mu),
            above: above.map(|k| k * mu),
        }
    };
    if kmin > kmax {
        return Err(no_loop(&g));
    }
    let (kmin, kmax) = (kmin as usize, kmax as usize);
    let in_range = |ok: &[bool]| ok[kmin..=kmax].contains(&true);
    // 2. Bottleneck: the smallest leap cost threshold admitting a loop of a length in range.
    let mut costs: Vec<f64> = g
        .edges
        .iter()
        .map(|e| e.cost)
        .filter(|&x| x > 0.0)
        .collect();
    costs.push(0.0);
    costs.sort_by(f64::total_cmp);
    costs.dedup();
    let top = costs.len() - 1;
    if !in_range(&g.closed_lengths(costs[top], kmax, None)) {
        return Err(no_loop(&g));
    }
    let (mut lo, mut hi) = (0usize, top);
    while lo < hi {
        let mid = (lo + hi) / 2;
        if in_range(&g.closed_lengths(costs[mid], kmax, None)) {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    let tau = costs[lo];
    // 3. Min-sum at tau from the starts that close and are entered by a backward edge.
    let mut closes = vec![false; g.nodes.len()];
    g.closed_lengths(tau, kmax, Some((kmin, &mut closes)));
    let mut starts: Vec<usize> = g
        .edges
        .iter()
        .filter(|e| e.cost <= tau && e.head <= e.tail && closes[e.head as usize])
        .map(|e| e.head as usize)
        .collect();
    starts.sort_unstable();
    starts.dedup();
    let key = |k: usize| (k as u64 * mu).abs_diff(length);
    let best = starts
        .par_iter()
        .map_init(
            || Scratch::new(g.nodes.len()),
            |scratch, &s| {
                let sums = g.min_sum_from(s, tau, kmax, scratch, None);
                (kmin..=kmax)
                    .filter(|&k| sums[k].is_finite())
                    .map(|k| (sums[k], key(k), k, s))
                    .min_by(|a, b| order(*a, *b))
            },
        )
        .flatten()
        .min_by(|a, b| order(*a, *b));
    let Some((_, _, k, s)) = best else {
        // Step 1 proved a closed walk at tau, and every closed walk has such a start.
        return Err(no_loop(&g));
    };
    let mut path = Vec::with_capacity(k);
    g.min_sum_from(s, tau, k, &mut Scratch::new(g.nodes.len()), Some(&mut path));
    Ok(g.to_loop(&path, n, m, length))
}

/// `(total, distance to the requested length, K, start)`, ascending.
fn order(a: (f64, u64, usize, usize), b: (f64, u64, usize, usize)) -> std::cmp::Ordering {
    a.0.total_cmp(&b.0)
        .then(a.1.cmp(&b.1))
        .then(a.2.cmp(&b.2))
        .then(a.3.cmp(&b.3))
}

/// One kept choice as a decision-graph edge between compressed component nodes.
#[derive(Debug, Clone, Copy)]
struct Edge {
    tail: u32,
    head: u32,
    /// The choice j (source frame index).
    choice: u32,
    cost: f64,
}

/// The in-component decision graph, edges grouped by head (pull order), each group sorted by
/// cost.
struct Graph {
    /// Source frame index of each compressed node, ascending.
    nodes: Vec<u32>,
    /// Edges sorted by (head, cost); `by_head[w]..by_head[w + 1]` enter node w.
    edges: Vec<Edge>,
    by_head: Vec<usize>,
}

/// Reused buffers of one min-sum DP.
struct Scratch {
    cur: Vec<f64>,
    next: Vec<f64>,
    sums: Vec<f64>,
    pred: Vec<u32>,
}

impl Scratch {
    fn new(nodes: usize) -> Scratch {
        Scratch {
            cur: vec![f64::INFINITY; nodes],
            next: vec![f64::INFINITY; nodes],
            sums: Vec::new(),
            pred: Vec::new(),
        }
    }
}

impl Graph {
    fn new(
        table: &TransitionTable,
        d: &[f64],
        n: usize,
        m: usize,
        c: &[f64],
    ) -> Result<Graph, LoopError> {
        let mut index = vec![u32::MAX; n];
        let mut nodes = Vec::new();
        for (v, _) in table.in_component.iter().enumerate().filter(|x| *x.1) {
            index[v] = nodes.len() as u32;
            nodes.push(v as u32);
        }
        let mut edges = Vec::new();
        for (t, &v) in nodes.iter().enumerate() {
            for &j in &table.rows[v as usize].targets {
                let cost = if j == v {
                    0.0
                } else {
                    playback::leap_window_cost(d, n, c, v as usize, j as usize)
                };
                if !(cost.is_finite() && cost >= 0.0) {
                    return Err(LoopError::Cost {
                        from: v,
                        to: j,
                        cost,
                    });
                }
                // check_table: j + m is an in-component node.
                edges.push(Edge {
                    tail: t as u32,
                    head: index[playback::next_node(j as usize, m)],
                    choice: j,
                    cost,
                });
            }
        }
        edges.sort_by(|a, b| a.head.cmp(&b.head).then(a.cost.total_cmp(&b.cost)));
        let mut by_head = vec![0usize; nodes.len() + 1];
        for e in &edges {
            by_head[e.head as usize + 1] += 1;
        }
        for w in 0..nodes.len() {
            by_head[w + 1] += by_head[w];
        }
        Ok(Graph {
            nodes,
            edges,
            by_head,
        })
    }

    /// The edges entering `w` whose cost is at most `tau` (a prefix of the cost-sorted group).
    fn into(&self, w: usize, tau: f64) -> &[Edge] {
        let group = &self.edges[self.by_head[w]..self.by_head[w + 1]];
        &group[..group.partition_point(|e| e.cost <= tau)]
    }

    /// Step 1 of the module docs: `ok[t]` for `t = 0..=kmax` says whether a closed walk of `t`
    /// edges of cost `<= tau` exists (`ok[0]` is false). With `closes = (kmin, flags)`, also
    /// marks every node with a closed walk of a length in `kmin..=kmax` through it.
    fn closed_lengths(
        &self,
        tau: f64,
        kmax: usize,
        mut closes: Option<(usize, &mut Vec<bool>)>,
    ) -> Vec<bool> {
        let nn = self.nodes.len();
        let w = nn.div_ceil(64);
        let mut cur = vec![0u64; nn * w];
        let mut next = vec![0u64; nn * w];
        for v in 0..nn {
            cur[v * w + v / 64] |= 1 << (v % 64);
        }
        let mut ok = vec![false; kmax + 1];
        for (t, slot) in ok.iter_mut().enumerate().skip(1) {
            next.par_chunks_mut(w).enumerate().for_each(|(h, row)| {
                row.fill(0);
                for e in self.into(h, tau) {
                    let src = &cur[e.tail as usize * w..][..w];
                    for (o, &s) in row.iter_mut().zip(src) {
                        *o |= s;
                    }
                }
            });
            std::mem::swap(&mut cur, &mut next);
            let mut any = false;
            for v in 0..nn {
                if cur[v * w + v / 64] >> (v % 64) & 1 == 1 {
                    any = true;
                    match &mut closes {
                        Some((kmin, flags)) if t >= *kmin => flags[v] = true,
                        _ => {}
                    }
                }
            }
            *slot = any;
        }
        ok
    }

    /// Step 3: min-sum DP from start `s` over nodes `>= s` and edges of cost `<= tau`, for
    /// `t = 0..=kmax` edges: returns `sums[t]`, the cheapest closed walk of `t` edges through
    /// `s` (infinite if none). With `path`, also the edge indices of the cheapest closed walk of
    /// exactly `kmax` edges, in walk order.
    fn min_sum_from<'s>(
        &self,
        s: usize,
        tau: f64,
        kmax: usize,
        sc: &'s mut Scratch,
        path: Option<&mut Vec<usize>>,
    ) -> &'s [f64] {
        let nn = self.nodes.len();
        sc.cur.fill(f64::INFINITY);
        sc.cur[s] = 0.0;
        sc.sums.clear();
        sc.sums.resize(kmax + 1, f64::INFINITY);
        if path.is_some() {
            sc.pred.clear();
            sc.pred.resize((kmax + 1) * nn, u32::MAX);
        }
        for t in 1..=kmax {
            for h in s..nn {
                let mut best = f64::INFINITY;
                let mut arg = u32::MAX;
                let base = self.by_head[h];
                for (x, e) in self.into(h, tau).iter().enumerate() {
                    let tail = e.tail as usize;
                    if tail >= s {
                        let v = sc.cur[tail] + e.cost;
                        if v < best {
                            best = v;
                            arg = (base + x) as u32;
                        }
                    }
                }
                sc.next[h] = best;
                if path.is_some() {
                    sc.pred[t * nn + h] = arg;
                }
            }
            std::mem::swap(&mut sc.cur, &mut sc.next);
            sc.sums[t] = sc.cur[s];
        }
        if let Some(path) = path {
            path.clear();
            let mut h = s;
            for t in (1..=kmax).rev() {
                let e = sc.pred[t * nn + h] as usize;
                if e >= self.edges.len() {
                    break;
                }
                path.push(e);
                h = self.edges[e].tail as usize;
            }
            path.reverse();
        }
        &sc.sums
    }

    /// The loop of the closed walk `path` (edge indices).
    fn to_loop(&self, path: &[usize], n: u32, m: u32, requested: u64) -> Loop {
        let mut decisions = Vec::with_capacity(path.len());
        let mut leaps = Vec::new();
        for (t, &e) in path.iter().enumerate() {
            let e = self.edges[e];
            let node = self.nodes[e.tail as usize];
            decisions.push((node, e.choice));
            if e.choice != node {
                leaps.push(LoopLeap {
                    frame: t as u64 * m as u64,
                    from: node,
                    to: e.choice,
                    cost: e.cost,
                });
            }
        }
        let max_cost = leaps.iter().map(|l| l.cost).fold(0.0, f64::max);
        let total_cost = leaps.iter().map(|l| l.cost).sum();
        Loop {
            n,
            m,
            requested,
            decisions,
            leaps,
            max_cost,
            total_cost,
        }
    }
}

#[cfg(test)]
mod tests;
