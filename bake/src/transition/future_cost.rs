//! The future cost F (Schödl §3.3), solved exactly by policy iteration on the decision graph.

use cloudloop_format::playback::{legal_choices, next_node};
use rayon::prelude::*;

use super::window::option_cost;
use super::{check_alpha, check_geometry, TransitionError};

/// Policy-iteration rounds of [`future_cost`] before giving up (it usually needs fewer than 20).
pub const MAX_POLICY_ITERATIONS: usize = 1000;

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

/// Future cost (Schödl §3.3, the Q-learning "min" variant, `p = 1`) on the decision graph:
/// `F(i, j) = c(i, j) + alpha * min_k F(j+m, k)`, with `c(i, i) = 0` and `c(i, j) = D'_ij`.
///
/// Writing `V(v) = min_k F(v, k)`, this is the Bellman equation of a deterministic discounted
/// decision process; it is solved *exactly* by policy iteration: each policy has one successor per
/// node (a functional graph), whose values follow in O(n) from its cycles; improvement costs
/// O(n · options). Switches need a relative gain above 1e-12, so the loop terminates; it is
/// bounded by [`MAX_POLICY_ITERATIONS`]. `wc` is [`super::window_cost`] (`n*n`); needs `n >= 2m+2`.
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

    let q =
        |v: usize, j: usize, val: &[f64]| option_cost(wc, n, v, j) + alpha * val[next_node(j, m)];
    // Greedy start: the cheapest immediate option.
    let mut policy: Vec<usize> = (0..n)
        .map(|v| {
            let mut best = (f64::INFINITY, usize::MAX);
            for j in legal_choices(v, n, m) {
                let c = option_cost(wc, n, v, j);
                if c < best.0 || best.1 == usize::MAX {
                    best = (c, j);
                }
            }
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
                for j in legal_choices(v, n, m) {
                    let qj = q(v, j, &value);
                    if qj < best.0 {
                        best = (qj, j);
                    }
                }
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
            for j in legal_choices(v, n, m) {
                let qj = q(v, j, &value);
                if qj < b.0 {
                    b = (qj, j);
                }
            }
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
    let succ = |v: usize| next_node(policy[v], m);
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
