//! `--extinction auto` (the default): K chosen from the data, so that a new user's own
//! simulation is visible whatever its density scale (solvers and resolutions differ by orders of
//! magnitude: a fine Mantaflow smoke has a median non-zero density of 4e-5).
//!
//! The rule: the column optical depth toward the sun per unit K, `c = ℓ · Σ ρ` summed over the
//! voxels of a column along the sun's dominant axis a (`ℓ = 1/|s_a|` voxel lengths per slice:
//! the length of the sun ray through one slice; the sideways shear of the ray is ignored, so a
//! column stands for the rays that cross it), is taken over every column that holds density,
//! in every frame; K makes its 95th percentile [`AUTO_DEPTH`] (τ = 4, L = e^-4 ≈ 0.02 for the
//! densest 5 % of the columns), rounded to 3 significant digits so that the printed K, given
//! back as `--extinction K`, bakes the same package. A sequence without density gets
//! [`crate::pipeline::DEFAULT_EXTINCTION`]. Cost: one pass over the frames (no sweep).

use rayon::prelude::*;

use crate::pipeline::DEFAULT_EXTINCTION;

/// The optical depth toward the sun that [`auto_extinction`] gives the 95th percentile of the
/// columns.
pub const AUTO_DEPTH: f64 = 4.0;
/// The percentile of the column depths that [`auto_extinction`] sets to [`AUTO_DEPTH`].
pub const AUTO_PERCENTILE: f64 = 0.95;

/// K for `--extinction auto` (see the module docs) from the frames (`dims` each, x fastest)
/// and the unit vector toward the sun.
pub fn auto_extinction(frames: &[Vec<f32>], dims: [usize; 3], sun: [f32; 3]) -> f32 {
    let mut depths: Vec<f64> = frames
        .par_iter()
        .flat_map_iter(|f| {
            let mut d = Vec::new();
            column_depths(f, dims, sun, &mut d);
            d
        })
        .collect();
    extinction_from_depths(&mut depths)
}

/// Appends to `out` the column optical depth toward the sun per unit K of every column of
/// `frame` (`dims`, x fastest) that holds density (see the module docs). A frame's own box
/// gives the same values as the union box (the columns outside it are empty), so the bounded
/// bake collects them as it reads each frame once.
pub fn column_depths(frame: &[f32], dims: [usize; 3], sun: [f32; 3], out: &mut Vec<f64>) {
    let s = sun.map(f64::from);
    let a = (0..3)
        .rev()
        .max_by(|&i, &j| s[i].abs().total_cmp(&s[j].abs()))
        .unwrap_or(2);
    let ell = 1.0 / s[a].abs().max(1e-12);
    let strides = [1, dims[0], dims[0] * dims[1]];
    let (u, v) = match a {
        2 => (0, 1),
        1 => (0, 2),
        _ => (1, 2),
    };
    for jv in 0..dims[v] {
        for ju in 0..dims[u] {
            let base = ju * strides[u] + jv * strides[v];
            let sum: f64 = (0..dims[a])
                .map(|k| f64::from(frame[base + k * strides[a]]))
                .sum();
            if sum > 0.0 {
                out.push(sum * ell);
            }
        }
    }
}

/// K from every column depth of the sequence (any order; reordered in place): the one that
/// gives the [`AUTO_PERCENTILE`] of them the depth [`AUTO_DEPTH`], rounded to 3 significant
/// digits; [`crate::pipeline::DEFAULT_EXTINCTION`] when there is none.
pub fn extinction_from_depths(depths: &mut [f64]) -> f32 {
    if depths.is_empty() {
        return DEFAULT_EXTINCTION;
    }
    let k = percentile_rank(depths.len() as u64) as usize;
    let (_, p, _) = depths.select_nth_unstable_by(k, f64::total_cmp);
    extinction_from_percentile(*p)
}

/// The 0-based rank in ascending order of the [`AUTO_PERCENTILE`] among `count > 0` column
/// depths.
pub fn percentile_rank(count: u64) -> u64 {
    ((count - 1) as f64 * AUTO_PERCENTILE).round() as u64
}

/// K from the [`AUTO_PERCENTILE`] column depth `p` (the value at [`percentile_rank`]).
pub fn extinction_from_percentile(p: f64) -> f32 {
    round3(AUTO_DEPTH / p)
}

/// Digits of the radix selection of [`select_rank`]: 4 passes of 16 bits over an f64's bits.
const DIGIT_BITS: u32 = 16;

/// The value of 0-based rank `k` in ascending order among `count` positive finite f64 values
/// that `pass` can stream any number of times (it calls its argument once per value, in any
/// order, and returns an error of the source). Exact: the same value as sorting them would
/// give (for positive finite f64 the order of the values is the order of their bit patterns),
/// found by a radix selection on those bits, 16 at a time: four passes, each counting the next
/// 16 bits of the values that share the digits found so far, in a 2^16-entry histogram (512 KiB).
/// What the bounded bake uses to pick `--extinction auto`'s percentile from column depths kept
/// on disk instead of in memory. Written by hand: selection crates (e.g. `order-stat`,
/// `kth`) work on an in-memory slice, which is what this avoids.
pub fn select_rank<E>(
    count: u64,
    k: u64,
    mut pass: impl FnMut(&mut dyn FnMut(f64)) -> Result<(), E>,
) -> Result<f64, E> {
    assert!(k < count, "select_rank: rank {k} of {count} values");
    let mut hist = vec![0u64; 1 << DIGIT_BITS];
    let (mut prefix, mut k) = (0u64, k);
    for digit in 0..64 / DIGIT_BITS {
        let shift = 64 - DIGIT_BITS * (digit + 1);
        hist.fill(0);
        pass(&mut |v: f64| {
            debug_assert!(v.is_finite() && v > 0.0, "select_rank: {v}");
            let bits = v.to_bits();
            // The digits above this one (none in the first pass) must match the prefix.
            if digit == 0 || bits >> (shift + DIGIT_BITS) == prefix {
                hist[((bits >> shift) & 0xFFFF) as usize] += 1;
            }
        })?;
        let mut d = 0;
        while k >= hist[d] {
            k -= hist[d];
            d += 1;
        }
        prefix = (prefix << DIGIT_BITS) | d as u64;
    }
    Ok(f64::from_bits(prefix))
}

/// `x` rounded to 3 significant digits (through its decimal text, so it prints as such).
fn round3(x: f64) -> f32 {
    let v: f64 = format!("{x:.2e}").parse().unwrap_or(x);
    let k = v as f32;
    if k.is_finite() && k > 0.0 {
        k
    } else {
        DEFAULT_EXTINCTION
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streamed_radix_selection_is_exact() {
        // Random positive values with many duplicates and a wide exponent range; every rank of
        // a few sizes agrees with sorting.
        let mut x = 0x9e3779b97f4a7c15u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for len in [1usize, 2, 3, 17, 1000] {
            let v: Vec<f64> = (0..len)
                .map(|_| {
                    let r = next();
                    // A few distinct values repeated, and wide-ranging ones.
                    if r % 3 == 0 {
                        [1.0, 2.5e-7, 3.0e5][(r >> 8) as usize % 3]
                    } else {
                        f64::from_bits((r >> 2) % 0x7fe0_0000_0000_0000 + 1)
                    }
                })
                .collect();
            let mut sorted = v.clone();
            sorted.sort_by(f64::total_cmp);
            for k in 0..len as u64 {
                let got = select_rank(len as u64, k, |f| {
                    v.iter().for_each(|&d| f(d));
                    Ok::<(), ()>(())
                })
                .unwrap();
                assert_eq!(
                    got.to_bits(),
                    sorted[k as usize].to_bits(),
                    "len {len} k {k}"
                );
            }
            let mut m = v.clone();
            let k = percentile_rank(len as u64);
            let p = select_rank(len as u64, k, |f| {
                v.iter().for_each(|&d| f(d));
                Ok::<(), ()>(())
            })
            .unwrap();
            assert_eq!(
                extinction_from_percentile(p),
                extinction_from_depths(&mut m)
            );
        }
        // The source's error is passed on.
        assert_eq!(select_rank(3, 0, |_| Err::<(), _>("gone")), Err("gone"));
    }

    #[test]
    fn the_95th_percentile_column_gets_depth_4() {
        // 10 x 10 columns along z (sun straight up), column (x, y) of density (x + 10y + 1)·1e-5
        // in 5 voxels: depths 5e-5 · (1..=100); the 95th percentile (index 94) is 95 · 5e-5.
        let dims = [10, 10, 8];
        let mut f = vec![0f32; 800];
        for y in 0..10 {
            for x in 0..10 {
                for z in 2..7 {
                    f[x + 10 * (y + 10 * z)] = (x + 10 * y + 1) as f32 * 1e-5;
                }
            }
        }
        let k = auto_extinction(&[f.clone()], dims, [0.0, 0.0, 1.0]);
        let want = 4.0 / (95.0 * 5e-5);
        assert!((k as f64 / want - 1.0).abs() < 5e-3, "{k} vs {want}");
        // Scale invariant: 1000 times the density, a thousandth of K.
        let big: Vec<f32> = f.iter().map(|v| v * 1000.0).collect();
        let kb = auto_extinction(&[big], dims, [0.0, 0.0, 1.0]);
        assert!((kb as f64 * 1000.0 / want - 1.0).abs() < 5e-3, "{kb}");
        // An oblique sun lengthens every column by 1/|s_z|.
        let s = [0.6f32, 0.0, 0.8];
        let ko = auto_extinction(&[f], dims, s);
        assert!((ko as f64 / (want * 0.8) - 1.0).abs() < 5e-3, "{ko}");
        // No density: the default.
        assert_eq!(
            auto_extinction(&[vec![0.0; 800]], dims, s),
            DEFAULT_EXTINCTION
        );
        assert_eq!(round3(1234.5678), 1230.0);
    }
}
