//! The window cost D' of a leap (Schödl §3.2 adapted to the crossfade of eq. 2) and the sigma
//! derived from it.

use rayon::prelude::*;

use super::TransitionError;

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

/// Mean of the nonzero window costs `D'_ij` over all leaps of the legal choices
/// ([`cloudloop_format::playback::legal_choices`]): `sigma = sigma_factor * mean`. 0 when no leap
/// has a nonzero cost. Needs `n >= 2m+2`.
pub fn mean_leap_cost(wc: &[f64], n: usize, m: usize) -> f64 {
    let (sum, count) = (m..n)
        .into_par_iter()
        .map(|i| {
            let mut s = 0.0;
            let mut c = 0usize;
            for j in cloudloop_format::playback::legal_choices(i, n, m).filter(|&j| j != i) {
                let x = wc[i * n + j];
                if x > 0.0 {
                    s += x;
                    c += 1;
                }
            }
            (s, c)
        })
        .reduce(|| (0.0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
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
