//! From future costs to row probabilities: `P_ij ∝ exp(-F_ij / sigma)`, local minima of F
//! (Schödl §3.4) and the probability threshold.

use cloudloop_format::playback::legal_choices;
use rayon::prelude::*;

/// `P_ij ∝ exp(-F_ij / sigma)` over the options with future costs `f` of one row (Schödl §3.1
/// with the future cost of §3.3). The minimum is subtracted first, so the best option always has
/// a positive weight.
pub(crate) fn softmin(f: &[f64], sigma: f64) -> Vec<f64> {
    let fmin = f.iter().copied().fold(f64::INFINITY, f64::min);
    let mut p: Vec<f64> = f.iter().map(|&x| (-(x - fmin) / sigma).exp()).collect();
    normalise(&mut p);
    p
}

pub(crate) fn normalise(p: &mut [f64]) {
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
pub(crate) fn threshold_prune(opts: &mut Vec<(usize, f64)>, threshold: f64) {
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

/// Weigh the choices `js` of row `i`: `P ∝ exp(-F_ij / sigma)` ([`softmin`] of `fval(i, j)`),
/// then [`threshold_prune`].
pub(crate) fn weigh(
    i: usize,
    js: Vec<usize>,
    fval: &(impl Fn(usize, usize) -> f64 + Sync),
    sigma: f64,
    threshold: f64,
) -> Vec<(usize, f64)> {
    let f: Vec<f64> = js.iter().map(|&j| fval(i, j)).collect();
    let mut row: Vec<(usize, f64)> = js.into_iter().zip(softmin(&f, sigma)).collect();
    threshold_prune(&mut row, threshold);
    row
}

/// Every row's kept choices (Schödl §3.4): among the legal choices, the no leap and the leaps
/// at local minima of `F = fval(i, j)` along `j` (= local maxima of `P`), weighed by `weigh`.
pub(crate) fn local_minima(
    n: usize,
    m: usize,
    fval: &(impl Fn(usize, usize) -> f64 + Sync),
    weigh: &(impl Fn(usize, Vec<usize>) -> Vec<(usize, f64)> + Sync),
) -> Vec<Vec<(usize, f64)>> {
    (0..n)
        .into_par_iter()
        .map(|i| {
            let legal = legal_choices(i, n, m);
            let (lo, hi) = (legal.start, legal.end.saturating_sub(1));
            let js: Vec<usize> = legal
                .filter(|&j| {
                    let f = fval(i, j);
                    let left_ok = j == lo || f <= fval(i, j - 1);
                    let right_ok = j == hi || f <= fval(i, j + 1);
                    j == i || (left_ok && right_ok)
                })
                .collect();
            weigh(i, js)
        })
        .collect()
}
