//! Random leap transitions: the Video Textures model (Schödl et al. 2000, §3.1–3.4) adapted to
//! the crossfade of eq. 2.
//!
//! What a table means (legal choices, the frames a choice shows, the decision graph `i -> j + m`,
//! the component) is the playback contract, [`cloudloop_format::playback`]; this module builds a
//! table that satisfies it.
//!
//! # Pipeline of [`build_transitions`]
//!
//! 1. Window cost `D'` ([`window_cost`], Schödl §3.2 adapted to eq. 2; `window.rs`).
//! 2. `sigma = sigma_factor * mean` of the nonzero `D'` over all legal leaps ([`mean_leap_cost`]).
//! 3. Future cost `F` ([`future_cost`], Schödl §3.3, min variant, `p = 1`) over **all** legal
//!    choices, solved exactly by policy iteration (`future_cost.rs`).
//! 4. `P_ij ∝ exp(-F_ij / sigma)`; keep the no-leap and the leaps that
//!    are local maxima of `P` along `j` (= local minima of `F`, Schödl §3.4), renormalise; drop
//!    options below `prune_threshold` (always keeping the best), renormalise (`prune.rs`).
//! 5. No dead ends: keep the largest strongly connected component of the decision graph
//!    ([`playback::strongly_connected_components`]), drop targets leaving it (`component.rs`).
//!    Rows outside it are rewritten so that every choice gets strictly closer to the component:
//!    a walk from *any* decision node enters it after a bounded number of decisions and stays
//!    there forever (the player itself starts inside it).
//!
//! Everything is deterministic (no random numbers); ties break toward the lower frame index.

mod component;
mod future_cost;
mod prune;
mod window;

use cloudloop_format::playback::{self, legal_choices, next_node};
use cloudloop_format::{TransitionParams, TransitionTable};

pub use cloudloop_format::playback::window_weights;
pub use future_cost::{future_cost, FutureCost, MAX_POLICY_ITERATIONS};
use window::option_cost;
pub use window::{mean_leap_cost, window_cost};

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
    let mean_cost = mean_leap_cost(&wc, n, m);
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
    let fval = |i: usize, j: usize| option_cost(&wc, n, i, j) + alpha * fc.value[next_node(j, m)];
    let weigh = |i: usize, js: Vec<usize>| prune::weigh(i, js, &fval, sigma, opts.prune_threshold);
    let pruned = prune::local_minima(n, m, &fval, &weigh);
    let (in_component, rows) = component::lead_into_component(&pruned, n, m, &weigh);
    let mut table = TransitionTable {
        rows,
        in_component,
        reachable_frames: 0,
    };
    let reachable = playback::reachable_frames(&table, m);
    table.reachable_frames = reachable as u32;
    let component_nodes = table.in_component.iter().filter(|&&c| c).count();

    let mut warnings = Vec::new();
    if let Some(w) = hardly_loopable(&wc, n, m) {
        warnings.push(w);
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
        table,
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

/// The *hardly loopable* warning of [`build_transitions`], if it applies.
fn hardly_loopable(wc: &[f64], n: usize, m: usize) -> Option<String> {
    let adjacent: Vec<f64> = (m - 1..n - 1).map(|i| wc[i * n + i + 1]).collect();
    let mean_adjacent = adjacent.iter().sum::<f64>() / adjacent.len() as f64;
    let loopable = (m..n)
        .filter(|&i| {
            legal_choices(i, n, m)
                .take_while(|&j| next_node(j, m) < i)
                .any(|j| wc[i * n + j] <= 2.0 * mean_adjacent)
        })
        .count();
    (loopable * 10 < n).then(|| {
        format!(
            "sequence is hardly loopable: only {loopable} of {n} frames have a backward leap \
             (j + m < i) with window cost D' <= 2 x the mean adjacent window cost \
             ({mean_adjacent:.4e})"
        )
    })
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
mod tests;
