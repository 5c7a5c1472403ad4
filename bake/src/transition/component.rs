//! No dead ends: keep the largest strongly connected component of the decision graph and make
//! every row outside it lead into it.

use std::collections::VecDeque;

use cloudloop_format::playback::{legal_choices, next_node, strongly_connected_components};
use cloudloop_format::TransitionRow;
use rayon::prelude::*;

use super::prune::normalise;

/// The largest cyclic strongly connected component of the decision graph `adj` (ties: the one
/// with the lowest frame), as a membership flag per node.
pub(crate) fn largest_cyclic_component(adj: &[Vec<usize>]) -> Vec<bool> {
    let n = adj.len();
    let comp = strongly_connected_components(adj);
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
    comp.iter().map(|&c| c == keep).collect()
}

/// Keep the largest cyclic component of the decision graph of the `pruned` rows and rewrite the
/// rows: component rows drop targets leaving it; a row outside keeps the pruned choices that get
/// strictly closer to it (in decisions), or, when no pruned path leads there, the legal choices
/// that do, weighed afresh by `weigh`. Returns the component flags and the final rows.
pub(crate) fn lead_into_component(
    pruned: &[Vec<(usize, f64)>],
    n: usize,
    m: usize,
    weigh: &(impl Fn(usize, Vec<usize>) -> Vec<(usize, f64)> + Sync),
) -> (Vec<bool>, Vec<TransitionRow>) {
    let adj: Vec<Vec<usize>> = pruned
        .iter()
        .map(|r| r.iter().map(|&(j, _)| next_node(j, m)).collect())
        .collect();
    let in_component = largest_cyclic_component(&adj);
    // Distances (in decisions) to the component along pruned edges.
    let dist_kept = distances_to(&in_component, n, |v, f| {
        for &w in &adj[v] {
            f(w)
        }
    });
    // Fallback for nodes that cannot reach it that way: all legal choices.
    let reach_kept: Vec<bool> = dist_kept.iter().map(|&x| x != usize::MAX).collect();
    let dist_full = distances_to(&reach_kept, n, |v, f| {
        for j in legal_choices(v, n, m) {
            f(next_node(j, m))
        }
    });
    let rows = (0..n)
        .into_par_iter()
        .map(|v| {
            let mut row: Vec<(usize, f64)> = if in_component[v] {
                pruned[v]
                    .iter()
                    .copied()
                    .filter(|&(j, _)| in_component[next_node(j, m)])
                    .collect()
            } else if dist_kept[v] != usize::MAX {
                pruned[v]
                    .iter()
                    .copied()
                    .filter(|&(j, _)| dist_kept[next_node(j, m)] < dist_kept[v])
                    .collect()
            } else if dist_full[v] != usize::MAX {
                let js = legal_choices(v, n, m)
                    .filter(|&j| dist_full[next_node(j, m)] < dist_full[v])
                    .collect();
                weigh(v, js)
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
    (in_component, rows)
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
