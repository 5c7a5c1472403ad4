//! The window cost D' of a leap (Schödl §3.2 adapted to the crossfade of eq. 2) and the sigma
//! derived from it.

use cloudloop_format::playback;
use rayon::prelude::*;

use super::TransitionError;

/// The window cost matrix `D'` (Schödl §3.2 adapted to the crossfade of eq. 2): every row
/// through [`playback::window_cost_row`], the one home of the formula
/// (`D'_ij = Σ_{k=0}^{m-1} c_k D_{i-k, j-k}`, `c` = [`playback::window_weights`]), rows in
/// parallel. Defined for `i >= m-1` and `j >= m-1`; the other entries are NaN. `d` is `n*n`
/// row-major (eq. 1); the result is too. `D'_ii = 0` when `D` has a zero diagonal. O(n² m).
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
    let c = playback::window_weights(m);
    let mut out = vec![f64::NAN; expected];
    if n == 0 {
        return Ok(out);
    }
    out.par_chunks_mut(n)
        .enumerate()
        .for_each(|(i, row)| playback::window_cost_row(d, n, &c, i, row));
    Ok(out)
}

/// Mean of the nonzero window costs `D'_ij` over all leaps of the legal choices
/// ([`playback::legal_choices`]): `sigma = sigma_factor * mean`. 0 when no leap
/// has a nonzero cost. Needs `n >= 2m+2`.
pub fn mean_leap_cost(wc: &[f64], n: usize, m: usize) -> f64 {
    // Per-row sums in parallel, then one serial sum in row order: rayon's `reduce` combines
    // along a tree shaped by work stealing, so a parallel float reduction would round
    // differently from run to run and the package bytes would not be reproducible.
    let rows: Vec<(f64, usize)> = (m..n)
        .into_par_iter()
        .map(|i| {
            let mut s = 0.0;
            let mut c = 0usize;
            for j in playback::legal_choices(i, n, m).filter(|&j| j != i) {
                let x = wc[i * n + j];
                if x > 0.0 {
                    s += x;
                    c += 1;
                }
            }
            (s, c)
        })
        .collect();
    let (sum, count) = rows.iter().fold((0.0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    if count > 0 {
        sum / count as f64
    } else {
        0.0
    }
}

/// Immediate cost of option `j` of row `i`: 0 for no leap, `D'_ij` for a leap.
#[inline]
pub(crate) fn option_cost(wc: &[f64], n: usize, i: usize, j: usize) -> f64 {
    if i == j {
        0.0
    } else {
        wc[i * n + j]
    }
}
