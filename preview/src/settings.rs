//! What to render: image size and optical parameters ([`RenderSettings`]), how the sun's
//! attenuation is obtained ([`Lighting`]) and the density volume ([`Volume`]).

use glam::Vec3;

use crate::RenderError;

/// Image size, step and the optical parameters of the cloud and the sky.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderSettings {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Camera-ray step in voxel lengths (index space).
    pub step: f32,
    /// Direction toward the sun, index space (normalised internally).
    pub sun_direction: [f32; 3],
    /// Sun radiance (linear RGB).
    pub sun_color: [f32; 3],
    /// Sky colour straight up (linear RGB).
    pub sky_top: [f32; 3],
    /// Sky colour at and below the horizon (linear RGB).
    pub sky_horizon: [f32; 3],
    /// Unshadowed isotropic ambient radiance scattered by the cloud (linear RGB).
    pub ambient: [f32; 3],
    /// Extinction `K` per unit density per voxel length (same as the bake).
    pub extinction: f32,
    /// Single-scattering albedo (scattering / extinction), in `[0, 1]`.
    pub albedo: f32,
    /// Henyey–Greenstein asymmetry in `(-1, 1)`.
    pub hg_g: f32,
    /// Multiplier applied before the 8-bit sRGB encoding (linear output is not scaled).
    pub exposure: f32,
}

impl Default for RenderSettings {
    fn default() -> Self {
        Self {
            width: 256,
            height: 256,
            step: 0.5,
            sun_direction: normalize3([0.55, -0.25, 0.8]),
            sun_color: [16.0, 15.4, 14.2],
            sky_top: [0.12, 0.26, 0.62],
            sky_horizon: [0.50, 0.62, 0.80],
            ambient: [0.30, 0.36, 0.48],
            extinction: 0.6,
            albedo: 0.95,
            hg_g: 0.35,
            exposure: 1.0,
        }
    }
}

/// The largest image side [`RenderSettings`] accepts, in pixels (a 16384 × 16384 RGB8 image is
/// 805 MB).
pub const MAX_IMAGE_SIDE: usize = 16384;

/// Check an image size against `1..=`[`MAX_IMAGE_SIDE`] per side, before anything is
/// allocated for it.
pub fn check_image_size(width: usize, height: usize) -> Result<(), RenderError> {
    if width == 0 || height == 0 || width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
        return Err(RenderError::InvalidSettings(format!(
            "image size {width}x{height} must be between 1 and {MAX_IMAGE_SIDE} per side"
        )));
    }
    Ok(())
}

pub(crate) fn normalize3(v: [f32; 3]) -> [f32; 3] {
    Vec3::from_array(v).normalize_or_zero().to_array()
}

impl RenderSettings {
    /// The background: `sky_horizon + (sky_top - sky_horizon) * sqrt(max(d_z, 0))` for a
    /// world-space unit view direction `d`.
    pub fn sky(&self, dir_world: [f32; 3]) -> [f32; 3] {
        let h = dir_world[2].max(0.0).sqrt();
        let (a, b) = (self.sky_horizon, self.sky_top);
        [
            a[0] + (b[0] - a[0]) * h,
            a[1] + (b[1] - a[1]) * h,
            a[2] + (b[2] - a[2]) * h,
        ]
    }

    pub(crate) fn validate(&self) -> Result<(), RenderError> {
        let bad = |m: String| Err(RenderError::InvalidSettings(m));
        check_image_size(self.width, self.height)?;
        if !(self.step.is_finite() && self.step >= 0.01) {
            return bad(format!("step {} must be a number >= 0.01", self.step));
        }
        let s = Vec3::from_array(self.sun_direction);
        if !s.is_finite() || s.length() < 1e-6 {
            return bad(format!(
                "sun direction {:?} must be finite and nonzero",
                self.sun_direction
            ));
        }
        for (name, c) in [
            ("sun_color", self.sun_color),
            ("sky_top", self.sky_top),
            ("sky_horizon", self.sky_horizon),
            ("ambient", self.ambient),
        ] {
            if c.iter().any(|v| !v.is_finite() || *v < 0.0) {
                return bad(format!("{name} {c:?} must be finite and >= 0"));
            }
        }
        if !(self.extinction.is_finite() && self.extinction >= 0.0) {
            return bad(format!("extinction {} must be >= 0", self.extinction));
        }
        if !(self.albedo.is_finite() && (0.0..=1.0).contains(&self.albedo)) {
            return bad(format!("albedo {} must be in [0, 1]", self.albedo));
        }
        if !(self.hg_g.is_finite() && self.hg_g.abs() < 1.0) {
            return bad(format!("hg_g {} must be in (-1, 1)", self.hg_g));
        }
        if !(self.exposure.is_finite() && self.exposure >= 0.0) {
            return bad(format!("exposure {} must be >= 0", self.exposure));
        }
        Ok(())
    }
}

/// How the sun's attenuation `L(p)` at a sample is obtained.
#[derive(Debug, Clone, Copy)]
pub enum Lighting<'a> {
    /// `L` per voxel (same layout as the density), trilinear between voxel centres, clamped
    /// to the edge voxels outside the grid.
    Precomputed(&'a [f32]),
    /// March toward the sun at every sample with this step (voxel lengths):
    /// `L = exp(-K Σ ρ Δ)`. The baseline without precomputation.
    Raymarch {
        /// Light-march step in voxel lengths.
        step: f32,
    },
}

/// A density volume as the renderer sees it.
#[derive(Debug, Clone, Copy)]
pub struct Volume<'a> {
    /// `nx * ny * nz` densities, x fastest.
    pub density: &'a [f32],
    /// `[nx, ny, nz]`.
    pub dims: [usize; 3],
    /// World size of a voxel (only the camera uses it).
    pub voxel_size: [f64; 3],
}

impl Volume<'_> {
    pub(crate) fn validate(&self) -> Result<usize, RenderError> {
        let cells = self.dims[0]
            .checked_mul(self.dims[1])
            .and_then(|v| v.checked_mul(self.dims[2]))
            .ok_or_else(|| {
                RenderError::InvalidSettings(format!("dims {:?} overflow", self.dims))
            })?;
        if self.dims.iter().any(|&d| d == 0 || d > (1 << 20)) {
            return Err(RenderError::InvalidSettings(format!(
                "dims {:?} must be between 1 and 2^20 per axis",
                self.dims
            )));
        }
        if self.density.len() != cells {
            return Err(RenderError::BufferSize {
                what: "density",
                expected: cells,
                got: self.density.len(),
            });
        }
        if self.voxel_size.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(RenderError::InvalidSettings(format!(
                "voxel size {:?} must be finite and > 0",
                self.voxel_size
            )));
        }
        Ok(cells)
    }
}
