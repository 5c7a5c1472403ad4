//! Empty-space skipping: the per-brick maximum of the density.

use glam::Vec3;
use rayon::prelude::*;

use crate::settings::Volume;
use crate::RenderError;

/// Edge length of an empty-space-skipping brick, in voxels.
pub const BRICK: usize = 8;

/// Per-brick maximum of the density for empty-space skipping.
///
/// Brick `b` (per axis) covers the continuous index range `[-1 + 8b, -1 + 8(b+1)]`, and its
/// value is the maximum over voxels `8b - 1 ..= 8b + 7` (clamped to the grid): every voxel
/// that a trilinear sample inside the brick touches, so a brick whose maximum is `<= 0`
/// contains only zero (clamped) samples. `ceil((n + 1) / 8)` bricks per axis cover the whole
/// support `[-1, n]`.
#[derive(Debug, Clone, Default)]
pub struct BrickMap {
    dims: [usize; 3],
    bdims: [usize; 3],
    pub(crate) max: Vec<f32>,
}

impl BrickMap {
    /// An empty map; [`BrickMap::build`] fills it.
    pub fn new() -> Self {
        Self::default()
    }

    /// Bricks per axis of the last build.
    pub fn brick_dims(&self) -> [usize; 3] {
        self.bdims
    }

    /// The per-brick maxima of the last build, x fastest.
    pub fn maxima(&self) -> &[f32] {
        &self.max
    }

    /// Rebuilds the map for a volume, reusing the storage.
    pub fn build(&mut self, density: &[f32], dims: [usize; 3]) -> Result<(), RenderError> {
        Volume {
            density,
            dims,
            voxel_size: [1.0; 3],
            skylight: None,
        }
        .validate()?;
        let bdims = dims.map(|n| (n + 1).div_ceil(BRICK));
        self.dims = dims;
        self.bdims = bdims;
        self.max.clear();
        self.max.resize(bdims[0] * bdims[1] * bdims[2], 0.0);
        let [nx, ny, nz] = dims;
        let range = |b: usize, n: usize| {
            let lo = (b * BRICK).saturating_sub(1);
            let hi = (b * BRICK + BRICK - 1).min(n - 1);
            lo..=hi
        };
        self.max
            .par_chunks_mut(bdims[0] * bdims[1])
            .enumerate()
            .for_each(|(bz, layer)| {
                for by in 0..bdims[1] {
                    for bx in 0..bdims[0] {
                        let mut m = 0.0f32;
                        for z in range(bz, nz) {
                            for y in range(by, ny) {
                                let row = nx * (y + ny * z);
                                for x in range(bx, nx) {
                                    m = m.max(density[row + x]);
                                }
                            }
                        }
                        layer[bx + bdims[0] * by] = m;
                    }
                }
            });
        Ok(())
    }

    #[inline]
    pub(crate) fn brick_of(&self, p: Vec3) -> [usize; 3] {
        let mut b = [0usize; 3];
        for k in 0..3 {
            // Truncation is floor for the positive values that matter; negatives map to 0.
            let f = (p[k] + 1.0) / BRICK as f32;
            b[k] = if f > 0.0 {
                (f as usize).min(self.bdims[k] - 1)
            } else {
                0
            };
        }
        b
    }

    #[inline]
    pub(crate) fn value(&self, b: [usize; 3]) -> f32 {
        self.max[b[0] + self.bdims[0] * (b[1] + self.bdims[1] * b[2])]
    }
}
