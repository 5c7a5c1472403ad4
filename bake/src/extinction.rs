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
    let mut depths: Vec<f64> = frames
        .par_iter()
        .flat_map_iter(|f| {
            (0..dims[v]).flat_map(move |jv| {
                (0..dims[u]).filter_map(move |ju| {
                    let base = ju * strides[u] + jv * strides[v];
                    let sum: f64 = (0..dims[a])
                        .map(|k| f64::from(f[base + k * strides[a]]))
                        .sum();
                    (sum > 0.0).then_some(sum * ell)
                })
            })
        })
        .collect();
    if depths.is_empty() {
        return DEFAULT_EXTINCTION;
    }
    let k = ((depths.len() - 1) as f64 * AUTO_PERCENTILE).round() as usize;
    let (_, p, _) = depths.select_nth_unstable_by(k, f64::total_cmp);
    round3(AUTO_DEPTH / *p)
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
