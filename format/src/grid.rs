//! Grid geometry, once for the whole project: the index ↔ world transform, trilinear sampling
//! and ray–box clipping. Pure math on plain arrays, no dependencies.
//!
//! Conventions (binding for the bake's attenuation, the preview renderer and exporters):
//! * A dense grid of dims `[nx, ny, nz]` is stored x fastest, `idx = x + nx·(y + ny·z)`.
//! * **Index space**: voxel `(x, y, z)` has its centre at the integer point `(x, y, z)`.
//! * **Trilinear sampling** interpolates between voxel centres. [`sample_trilinear`] counts
//!   samples outside the index range as 0, so the sampled field vanishes outside the open
//!   [`support`] box `(-1, n)` per axis; [`sample_trilinear_clamped`] clamps the position to the
//!   grid instead (the edge voxels extend outwards), for fields such as the sun attenuation that
//!   are not zero outside.
//! * **World space** is an affine image of index space, [`Affine`] (row-major 4×4, f64):
//!   `world = M · (x, y, z, 1)`. Packages of format 1.0 keep only an index origin and a voxel
//!   size, [`Affine::from_origin_voxel_size`]; a full matrix (e.g. a VDB transform with its
//!   translation) is [`Affine::from_rows`].

use std::fmt;

/// An affine index → world transform, row-major: `world_r = Σ_c m[r][c]·p_c + m[r][3]`; the last
/// row is `[0, 0, 0, 1]`. Construction checks that the matrix is finite, affine and invertible,
/// so [`Affine::world_to_index`] always exists.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Affine {
    m: [[f64; 4]; 4],
    inv: [[f64; 4]; 4],
}

/// Why a matrix is not a usable index → world transform.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum AffineError {
    /// An entry is NaN or infinite.
    NotFinite,
    /// The last row is not `[0, 0, 0, 1]`.
    NotAffine,
    /// The linear part is singular (a zero-volume voxel).
    Singular,
}

impl fmt::Display for AffineError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            AffineError::NotFinite => "the index-to-world matrix has a non-finite entry",
            AffineError::NotAffine => "the index-to-world matrix's last row is not [0, 0, 0, 1]",
            AffineError::Singular => "the index-to-world matrix is singular",
        })
    }
}

impl std::error::Error for AffineError {}

impl Affine {
    /// The identity: world = index.
    pub const IDENTITY: Affine = Affine {
        m: IDENTITY_ROWS,
        inv: IDENTITY_ROWS,
    };

    /// A row-major 4×4 matrix (as stored in package metadata), checked.
    pub fn from_rows(m: [[f64; 4]; 4]) -> Result<Affine, AffineError> {
        if m.iter().flatten().any(|v| !v.is_finite()) {
            return Err(AffineError::NotFinite);
        }
        if m[3] != [0.0, 0.0, 0.0, 1.0] {
            return Err(AffineError::NotAffine);
        }
        let a = |r: usize, c: usize| m[r][c];
        // Inverse of the 3×3 linear part by cofactors, then the translation.
        let cof = [
            [
                a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1),
                a(0, 2) * a(2, 1) - a(0, 1) * a(2, 2),
                a(0, 1) * a(1, 2) - a(0, 2) * a(1, 1),
            ],
            [
                a(1, 2) * a(2, 0) - a(1, 0) * a(2, 2),
                a(0, 0) * a(2, 2) - a(0, 2) * a(2, 0),
                a(0, 2) * a(1, 0) - a(0, 0) * a(1, 2),
            ],
            [
                a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0),
                a(0, 1) * a(2, 0) - a(0, 0) * a(2, 1),
                a(0, 0) * a(1, 1) - a(0, 1) * a(1, 0),
            ],
        ];
        let det = a(0, 0) * cof[0][0] + a(0, 1) * cof[1][0] + a(0, 2) * cof[2][0];
        let scale = m[..3]
            .iter()
            .flat_map(|r| r[..3].iter())
            .fold(0.0f64, |s, v| s.max(v.abs()));
        if !(det.is_finite() && det.abs() > 1e-12 * scale.powi(3)) || scale == 0.0 {
            return Err(AffineError::Singular);
        }
        let mut inv = IDENTITY_ROWS;
        for r in 0..3 {
            for c in 0..3 {
                inv[r][c] = cof[r][c] / det;
            }
            inv[r][3] = -(0..3).map(|c| inv[r][c] * m[c][3]).sum::<f64>();
        }
        Ok(Affine { m, inv })
    }

    /// The transform of a grid whose voxel `(0, 0, 0)` is source index `index_origin` and whose
    /// voxels measure `voxel_size` in world units: `world = (index + index_origin) · voxel_size`
    /// per axis (the format 1.0 metadata). Panics on a non-finite or non-positive voxel size or a
    /// non-finite origin (callers validate user input first).
    pub fn from_origin_voxel_size(index_origin: [f64; 3], voxel_size: [f64; 3]) -> Affine {
        assert!(
            voxel_size.iter().all(|v| v.is_finite() && *v > 0.0),
            "from_origin_voxel_size: voxel size {voxel_size:?} must be finite and > 0"
        );
        let mut m = IDENTITY_ROWS;
        for a in 0..3 {
            m[a][a] = voxel_size[a];
            m[a][3] = index_origin[a] * voxel_size[a];
        }
        Affine::from_rows(m).unwrap_or_else(|e| {
            panic!("from_origin_voxel_size({index_origin:?}, {voxel_size:?}): {e}")
        })
    }

    /// The row-major matrix.
    pub fn rows(&self) -> [[f64; 4]; 4] {
        self.m
    }

    /// The inverse transform (world → index).
    pub fn inverse(&self) -> Affine {
        Affine {
            m: self.inv,
            inv: self.m,
        }
    }

    /// World position of the index-space point `p`.
    pub fn index_to_world(&self, p: [f64; 3]) -> [f64; 3] {
        apply(&self.m, p, 1.0)
    }

    /// Index-space position of the world point `p`.
    pub fn world_to_index(&self, p: [f64; 3]) -> [f64; 3] {
        apply(&self.inv, p, 1.0)
    }

    /// A direction (no translation) from index to world space.
    pub fn vector_to_world(&self, v: [f64; 3]) -> [f64; 3] {
        apply(&self.m, v, 0.0)
    }

    /// A direction (no translation) from world to index space.
    pub fn vector_to_index(&self, v: [f64; 3]) -> [f64; 3] {
        apply(&self.inv, v, 0.0)
    }
}

const IDENTITY_ROWS: [[f64; 4]; 4] = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

fn apply(m: &[[f64; 4]; 4], p: [f64; 3], w: f64) -> [f64; 3] {
    std::array::from_fn(|r| m[r][0] * p[0] + m[r][1] * p[1] + m[r][2] * p[2] + m[r][3] * w)
}

/// The support box of a trilinear field sampled with zeros outside: `[-1, n]` per axis in index
/// space (the field is non-zero only inside the open box). Returns `(lo, hi)`.
pub fn support(dims: [usize; 3]) -> ([f32; 3], [f32; 3]) {
    ([-1.0; 3], dims.map(|n| n as f32))
}

/// Trilinear sample of the grid `f` (dims `[nx, ny, nz]`, x fastest) at the index-space point
/// `p`, samples outside the index range counting as 0: the result is 0 outside the open
/// [`support`] box `(-1, n)` per axis and for non-finite `p`. `f` must hold `nx·ny·nz` values
/// (indexing panics on a shorter slice).
#[inline]
pub fn sample_trilinear(f: &[f32], dims: [usize; 3], p: [f32; 3]) -> f32 {
    trilinear(f, dims, p, true)
}

/// Trilinear sample of `f` at `p` with `p` clamped to the grid `[0, n-1]` per axis first: the
/// edge voxels extend outwards (for fields that are not zero outside, such as the sun
/// attenuation). Same layout rules as [`sample_trilinear`].
#[inline]
pub fn sample_trilinear_clamped(f: &[f32], dims: [usize; 3], p: [f32; 3]) -> f32 {
    trilinear(f, dims, p, false)
}

#[inline]
fn trilinear(f: &[f32], dims: [usize; 3], p: [f32; 3], zero_outside: bool) -> f32 {
    let [nx, ny, nz] = dims;
    let n = [nx as f32, ny as f32, nz as f32];
    let mut q = p;
    if !zero_outside {
        for k in 0..3 {
            q[k] = q[k].clamp(0.0, n[k] - 1.0);
        }
    } else if (0..3).any(|k| !(q[k] > -1.0 && q[k] < n[k])) {
        return 0.0;
    }
    // Here q > -1 on every axis, so truncating q + 1 is floor(q) + 1 (and avoids a libm
    // `floorf` call on targets without SSE4.1).
    let (x0, y0, z0) = (
        (q[0] + 1.0) as i64 - 1,
        (q[1] + 1.0) as i64 - 1,
        (q[2] + 1.0) as i64 - 1,
    );
    let t = [q[0] - x0 as f32, q[1] - y0 as f32, q[2] - z0 as f32];
    let slab = nx * ny;
    if x0 >= 0 && y0 >= 0 && z0 >= 0 && (x0 as usize) + 1 < nx && (y0 as usize) + 1 < ny && {
        (z0 as usize) + 1 < nz
    } {
        let i = x0 as usize + nx * y0 as usize + slab * z0 as usize;
        let lerp = |a: f32, b: f32, t: f32| a + t * (b - a);
        let a00 = lerp(f[i], f[i + 1], t[0]);
        let a10 = lerp(f[i + nx], f[i + nx + 1], t[0]);
        let a01 = lerp(f[i + slab], f[i + slab + 1], t[0]);
        let a11 = lerp(f[i + slab + nx], f[i + slab + nx + 1], t[0]);
        let b0 = lerp(a00, a10, t[1]);
        let b1 = lerp(a01, a11, t[1]);
        return lerp(b0, b1, t[2]);
    }
    // Slow path at the faces: corners outside the grid are 0 (zero outside) or were clamped
    // onto the grid above (then a corner is outside only on a size-1 axis).
    let mut acc = 0.0;
    for corner in 0..8u32 {
        let c = [
            x0 + (corner & 1) as i64,
            y0 + (corner >> 1 & 1) as i64,
            z0 + (corner >> 2 & 1) as i64,
        ];
        let mut w = 1.0;
        let mut idx = [0usize; 3];
        let mut inside = true;
        for k in 0..3 {
            let bit = corner >> k & 1 == 1;
            w *= if bit { t[k] } else { 1.0 - t[k] };
            let dim = dims[k] as i64;
            let ck = if zero_outside {
                c[k]
            } else {
                c[k].clamp(0, dim - 1)
            };
            if ck < 0 || ck >= dim {
                inside = false;
            }
            idx[k] = ck.max(0) as usize;
        }
        if inside && w != 0.0 {
            acc += w * f[idx[0] + nx * idx[1] + slab * idx[2]];
        }
    }
    acc
}

macro_rules! ray_box_impl {
    ($(#[$doc:meta])* $name:ident, $t:ty) => {
        $(#[$doc])*
        #[inline]
        pub fn $name(o: [$t; 3], d: [$t; 3], lo: [$t; 3], hi: [$t; 3]) -> Option<($t, $t)> {
            let mut t0: $t = 0.0;
            let mut t1 = <$t>::INFINITY;
            for k in 0..3 {
                if d[k].abs() < 1e-12 {
                    if o[k] < lo[k] || o[k] > hi[k] {
                        return None;
                    }
                    continue;
                }
                let inv = 1.0 / d[k];
                let a = (lo[k] - o[k]) * inv;
                let b = (hi[k] - o[k]) * inv;
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
                if t0 > t1 {
                    return None;
                }
            }
            Some((t0, t1))
        }
    };
}

ray_box_impl!(
    /// Clips the ray `o + t·d`, `t ≥ 0`, to the axis-aligned box `[lo, hi]` (slab method):
    /// `Some((t0, t1))` with `0 ≤ t0 ≤ t1` when the ray meets the box, `None` otherwise. A
    /// direction component below 1e-12 in magnitude counts as parallel to that slab. For an
    /// origin inside the box, `t1` is the exit distance.
    ray_box,
    f32
);

ray_box_impl!(
    /// [`ray_box`] in `f64`.
    ray_box_f64,
    f64
);

#[cfg(test)]
mod tests {
    use super::*;

    /// Independent reference: the sum over the 8 corners with floor, zeros outside.
    fn reference(f: &[f32], dims: [usize; 3], p: [f64; 3]) -> f64 {
        let fl = p.map(f64::floor);
        let mut acc = 0.0;
        for c in 0..8 {
            let mut w = 1.0;
            let mut idx = [0i64; 3];
            for a in 0..3 {
                let bit = (c >> a) & 1;
                let t = p[a] - fl[a];
                w *= if bit == 1 { t } else { 1.0 - t };
                idx[a] = fl[a] as i64 + bit as i64;
            }
            if (0..3).all(|a| idx[a] >= 0 && idx[a] < dims[a] as i64) {
                let i = idx[0] as usize + dims[0] * (idx[1] as usize + dims[1] * idx[2] as usize);
                acc += w * f64::from(f[i]);
            }
        }
        acc
    }

    fn field(dims: [usize; 3]) -> Vec<f32> {
        (0..dims.iter().product::<usize>())
            .map(|i| ((i * 37 % 101) as f32) * 0.01)
            .collect()
    }

    #[test]
    fn trilinear_hits_voxel_centres_and_matches_the_corner_sum() {
        let dims = [5, 4, 3];
        let f = field(dims);
        for z in 0..3 {
            for y in 0..4 {
                for x in 0..5 {
                    let v = sample_trilinear(&f, dims, [x as f32, y as f32, z as f32]);
                    assert_eq!(v, f[x + 5 * (y + 4 * z)]);
                }
            }
        }
        let mut k = 0u32;
        for i in 0..400 {
            k = k.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let r = |s: u32, n: usize| ((k >> s) % 1000) as f32 / 1000.0 * (n as f32 + 2.0) - 1.5;
            let p = [r(0, 5), r(8, 4), r(16, 3)];
            let want = if (0..3).all(|a| p[a] > -1.0 && p[a] < dims[a] as f32) {
                reference(&f, dims, p.map(f64::from))
            } else {
                0.0
            };
            let got = sample_trilinear(&f, dims, p);
            assert!(
                (f64::from(got) - want).abs() < 1e-5,
                "{i}: {p:?} {got} {want}"
            );
        }
        assert_eq!(sample_trilinear(&f, dims, [f32::NAN, 0.0, 0.0]), 0.0);
        assert_eq!(sample_trilinear(&f, dims, [-1.0, 0.0, 0.0]), 0.0);
        assert_eq!(sample_trilinear(&f, dims, [5.0, 0.0, 0.0]), 0.0);
        // Half a voxel outside the first centre: half the edge value.
        assert!((sample_trilinear(&f, dims, [-0.5, 0.0, 0.0]) - 0.5 * f[0]).abs() < 1e-7);
    }

    #[test]
    fn clamped_extends_the_edge_voxels() {
        let dims = [3, 2, 2];
        let f = field(dims);
        assert_eq!(sample_trilinear_clamped(&f, dims, [-7.0, -1.0, -3.0]), f[0]);
        let last = f.len() - 1;
        assert_eq!(sample_trilinear_clamped(&f, dims, [9.0, 9.0, 9.0]), f[last]);
        let inside = [1.3, 0.4, 0.7];
        assert_eq!(
            sample_trilinear_clamped(&f, dims, inside),
            sample_trilinear(&f, dims, inside)
        );
        // A size-1 axis: constant along it.
        let flat = [1.0f32, 2.0];
        assert_eq!(
            sample_trilinear_clamped(&flat, [2, 1, 1], [0.5, 3.0, -2.0]),
            1.5
        );
    }

    #[test]
    fn ray_box_clips_and_misses() {
        let (lo, hi) = ([-1.0f32; 3], [4.0f32; 3]);
        assert_eq!(
            ray_box([-5.0, 0.0, 0.0], [1.0, 0.0, 0.0], lo, hi),
            Some((4.0, 9.0))
        );
        // Inside: t0 = 0, t1 = exit distance.
        assert_eq!(
            ray_box([0.0, 0.0, 0.0], [0.0, 0.0, -1.0], lo, hi),
            Some((0.0, 1.0))
        );
        assert_eq!(ray_box([-5.0, 9.0, 0.0], [1.0, 0.0, 0.0], lo, hi), None);
        assert_eq!(ray_box([-5.0, 0.0, 0.0], [-1.0, 0.0, 0.0], lo, hi), None);
        let (t0, t1) = ray_box_f64([0.5; 3], [1.0, 1.0, 1.0], [-1.0; 3], [2.0; 3]).unwrap();
        assert_eq!((t0, t1), (0.0, 1.5));
        let (lo, hi) = support([3, 4, 5]);
        assert_eq!((lo, hi), ([-1.0; 3], [3.0, 4.0, 5.0]));
    }

    #[test]
    fn affine_round_trips_and_rejects_bad_matrices() {
        let a = Affine::from_origin_voxel_size([-3.0, 2.0, 10.0], [0.5, 0.25, 2.0]);
        assert_eq!(a.index_to_world([0.0; 3]), [-1.5, 0.5, 20.0]);
        assert_eq!(a.index_to_world([1.0, 1.0, 1.0]), [-1.0, 0.75, 22.0]);
        assert_eq!(a.world_to_index([-1.5, 0.5, 20.0]), [0.0; 3]);
        assert_eq!(a.vector_to_world([1.0, 1.0, 1.0]), [0.5, 0.25, 2.0]);
        let m = [
            [0.0, -2.0, 0.0, 5.0],
            [1.0, 0.0, 0.0, -1.0],
            [0.0, 0.0, 3.0, 0.5],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let r = Affine::from_rows(m).unwrap();
        assert_eq!(r.rows(), m);
        for p in [[0.0, 0.0, 0.0], [1.5, -2.0, 7.25], [-3.0, 4.0, 0.125]] {
            let back = r.world_to_index(r.index_to_world(p));
            for k in 0..3 {
                assert!((back[k] - p[k]).abs() < 1e-12, "{p:?} -> {back:?}");
            }
            let v = r.vector_to_index(r.vector_to_world(p));
            assert!((0..3).all(|k| (v[k] - p[k]).abs() < 1e-12));
        }
        assert_eq!(r.inverse().inverse(), r);
        assert_eq!(
            Affine::IDENTITY.index_to_world([1.0, 2.0, 3.0]),
            [1.0, 2.0, 3.0]
        );
        let mut bad = m;
        bad[3] = [0.0, 0.0, 1.0, 1.0];
        assert_eq!(Affine::from_rows(bad), Err(AffineError::NotAffine));
        let mut bad = m;
        bad[0][0] = f64::NAN;
        assert_eq!(Affine::from_rows(bad), Err(AffineError::NotFinite));
        let mut bad = m;
        bad[2] = [0.0, 0.0, 0.0, 1.0];
        assert_eq!(Affine::from_rows(bad), Err(AffineError::Singular));
    }
}
