//! Preview renderer: single scattering of sunlight in a density volume, plus image encoders.
//!
//! Everything works on plain slices. The volume is a dense `f32` grid, x fastest
//! (`idx = x + nx * (y + ny * z)`), z up. Inside the renderer all marching happens in
//! **index space**: voxel `(x, y, z)` has its centre at `(x, y, z)`, density is trilinear
//! between centres and 0 outside the grid, so its support is the box `[-1, n]` per axis.
//! Step lengths, the extinction coefficient `K` and the sun direction are in index units, the
//! same convention as the bake's attenuation (`tau(p) = K ∫ rho(p + t s) dt`, `t` in voxel
//! lengths). The [`Camera`] lives in world units, `world = index * voxel_size`, so anisotropic
//! voxels show the box with its true proportions.
//!
//! Along each camera ray, for samples `t_k = t0 + (k + 1/2) Δ` (Δ = [`RenderSettings::step`]):
//!
//! ```text
//! σ = K ρ(p),  a = 1 - exp(-σ Δ)
//! C += T · a · albedo · (sun_color · phase_HG(s · d) · L(p) + ambient)
//! T *= 1 - a                          (stop when T < 1e-3)
//! C += T · sky(d)                     (at the end of the ray)
//! ```
//!
//! `a` is the exact in-segment extinction, so for small `σΔ` the in-scattered term is
//! `sun_color · phase · albedo · K ρ · L · T · Δ`. `L(p)` is the sun's attenuation
//! `exp(-tau(p))`: trilinear from a precomputed per-voxel field ([`Lighting::Precomputed`],
//! clamped to the edge voxels outside the grid), or marched toward the sun at every sample
//! ([`Lighting::Raymarch`], the baseline "without precomputation").
//!
//! Speed: rows in parallel (rayon), empty-space skipping with a per-brick (8³) maximum of
//! the density ([`BrickMap`], rebuilt per frame into reused storage), early ray termination,
//! no allocation per ray.

use glam::Vec3;
use rayon::prelude::*;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

/// Edge length of an empty-space-skipping brick, in voxels.
pub const BRICK: usize = 8;

/// Camera rays stop once the transmittance falls below this.
pub const MIN_TRANSMITTANCE: f32 = 1e-3;

/// Light marches ([`Lighting::Raymarch`]) stop once the optical depth exceeds this
/// (`exp(-9.2) ≈ 1e-4`).
const MAX_LIGHT_DEPTH: f32 = 9.2;

/// Errors of the renderer and of [`psnr`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RenderError {
    /// A buffer has the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    BufferSize {
        /// Which buffer.
        what: &'static str,
        /// The length it must have.
        expected: usize,
        /// The length it has.
        got: usize,
    },
    /// A setting is out of range.
    #[error("invalid render settings: {0}")]
    InvalidSettings(String),
    /// The camera is degenerate.
    #[error("invalid camera: {0}")]
    InvalidCamera(String),
}

/// A pinhole camera in world units (`world = index * voxel_size`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Eye position.
    pub eye: [f32; 3],
    /// Point looked at.
    pub target: [f32; 3],
    /// Up hint (need not be orthogonal to the view direction).
    pub up: [f32; 3],
    /// Vertical field of view in degrees.
    pub fov_y_deg: f32,
}

impl Camera {
    /// A camera that frames the volume's bounding box from a 3/4 view (azimuth 55° off the
    /// -y axis toward +x, 22° above the horizon), z up. The whole box is inside the view cone
    /// of half-angle `fov_y / 2`, so it is fully visible at any aspect ratio `width >= height`.
    pub fn framing(dims: [usize; 3], voxel_size: [f64; 3]) -> Camera {
        let n = Vec3::new(
            dims[0].max(1) as f32,
            dims[1].max(1) as f32,
            dims[2].max(1) as f32,
        );
        let vs = Vec3::new(
            sane_voxel(voxel_size[0]),
            sane_voxel(voxel_size[1]),
            sane_voxel(voxel_size[2]),
        );
        // Voxel centres span [0, n-1]; the visible box is half a voxel larger on each side.
        let centre = (n - Vec3::ONE) * 0.5 * vs;
        let radius = 0.5 * (n * vs).length();
        let fov_y_deg = 35.0f32;
        let dist = radius / (0.5 * fov_y_deg.to_radians()).sin() * 1.02;
        let (az, el) = ((-90.0f32 + 55.0).to_radians(), 22.0f32.to_radians());
        let dir = Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        let eye = centre + dir * dist;
        Camera {
            eye: eye.to_array(),
            target: centre.to_array(),
            up: [0.0, 0.0, 1.0],
            fov_y_deg,
        }
    }
}

fn sane_voxel(v: f64) -> f32 {
    if v.is_finite() && v > 0.0 {
        v as f32
    } else {
        1.0
    }
}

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

fn normalize3(v: [f32; 3]) -> [f32; 3] {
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

    fn validate(&self) -> Result<(), RenderError> {
        let bad = |m: String| Err(RenderError::InvalidSettings(m));
        if self.width == 0 || self.height == 0 || self.width > 16384 || self.height > 16384 {
            return bad(format!(
                "image size {}x{} must be between 1 and 16384 per side",
                self.width, self.height
            ));
        }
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
    fn validate(&self) -> Result<usize, RenderError> {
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
    max: Vec<f32>,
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
    fn brick_of(&self, p: Vec3) -> [usize; 3] {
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
    fn value(&self, b: [usize; 3]) -> f32 {
        self.max[b[0] + self.bdims[0] * (b[1] + self.bdims[1] * b[2])]
    }
}

/// Reusable per-frame state of the renderer (the brick map), so rendering a sequence does not
/// reallocate.
#[derive(Debug, Clone, Default)]
pub struct RenderScratch {
    /// The empty-space-skipping map of the last rendered frame.
    pub bricks: BrickMap,
}

impl RenderScratch {
    /// Empty scratch.
    pub fn new() -> Self {
        Self::default()
    }

    /// Renders linear RGB (`width * height * 3` values, rows top to bottom) into `out`.
    pub fn render_linear(
        &mut self,
        volume: Volume<'_>,
        camera: &Camera,
        lighting: Lighting<'_>,
        settings: &RenderSettings,
        out: &mut [f32],
    ) -> Result<(), RenderError> {
        let kernel = self.prepare(volume, camera, lighting, settings, out.len())?;
        let w = settings.width;
        out.par_chunks_mut(w * 3).enumerate().for_each(|(py, row)| {
            for px in 0..w {
                let c = kernel.pixel(px, py);
                row[3 * px..3 * px + 3].copy_from_slice(&c.to_array());
            }
        });
        Ok(())
    }

    /// Renders 8-bit sRGB (`width * height * 3` bytes, rows top to bottom) into `out`:
    /// `srgb(clamp(exposure * linear, 0, 1))`.
    pub fn render(
        &mut self,
        volume: Volume<'_>,
        camera: &Camera,
        lighting: Lighting<'_>,
        settings: &RenderSettings,
        out: &mut [u8],
    ) -> Result<(), RenderError> {
        let kernel = self.prepare(volume, camera, lighting, settings, out.len())?;
        let w = settings.width;
        let exposure = settings.exposure;
        out.par_chunks_mut(w * 3).enumerate().for_each(|(py, row)| {
            for px in 0..w {
                let c = kernel.pixel(px, py) * exposure;
                for k in 0..3 {
                    row[3 * px + k] = linear_to_srgb8(c[k]);
                }
            }
        });
        Ok(())
    }

    fn prepare<'a>(
        &'a mut self,
        volume: Volume<'a>,
        camera: &Camera,
        lighting: Lighting<'a>,
        settings: &'a RenderSettings,
        out_len: usize,
    ) -> Result<Kernel<'a>, RenderError> {
        let cells = volume.validate()?;
        settings.validate()?;
        let expected = settings.width * settings.height * 3;
        if out_len != expected {
            return Err(RenderError::BufferSize {
                what: "output image",
                expected,
                got: out_len,
            });
        }
        let light = match lighting {
            Lighting::Precomputed(l) => {
                if l.len() != cells {
                    return Err(RenderError::BufferSize {
                        what: "precomputed attenuation",
                        expected: cells,
                        got: l.len(),
                    });
                }
                Light::Precomputed(l)
            }
            Lighting::Raymarch { step } => {
                if !(step.is_finite() && step >= 0.01) {
                    return Err(RenderError::InvalidSettings(format!(
                        "light-march step {step} must be a number >= 0.01"
                    )));
                }
                Light::Raymarch(step)
            }
        };
        let eye = Vec3::from_array(camera.eye);
        let target = Vec3::from_array(camera.target);
        let up = Vec3::from_array(camera.up);
        if !(eye.is_finite() && target.is_finite() && up.is_finite()) {
            return Err(RenderError::InvalidCamera(format!(
                "{camera:?} is not finite"
            )));
        }
        let forward = (target - eye).normalize_or_zero();
        let right = forward.cross(up).normalize_or_zero();
        if forward == Vec3::ZERO || right == Vec3::ZERO {
            return Err(RenderError::InvalidCamera(format!(
                "{camera:?}: eye equals target or up is parallel to the view direction"
            )));
        }
        if !(camera.fov_y_deg > 0.1 && camera.fov_y_deg < 179.0) {
            return Err(RenderError::InvalidCamera(format!(
                "field of view {} must be in (0.1, 179) degrees",
                camera.fov_y_deg
            )));
        }
        self.bricks.build(volume.density, volume.dims)?;
        let vs = Vec3::new(
            volume.voxel_size[0] as f32,
            volume.voxel_size[1] as f32,
            volume.voxel_size[2] as f32,
        );
        let tan_half = (0.5 * camera.fov_y_deg.to_radians()).tan();
        let hi = Vec3::new(
            volume.dims[0] as f32,
            volume.dims[1] as f32,
            volume.dims[2] as f32,
        );
        Ok(Kernel {
            density: volume.density,
            dims: volume.dims,
            bricks: &self.bricks,
            light,
            settings,
            sun: Vec3::from_array(settings.sun_direction).normalize(),
            eye: eye / vs,
            inv_vs: Vec3::ONE / vs,
            forward,
            right: right * tan_half * settings.width as f32 / settings.height as f32,
            up: right.cross(forward) * tan_half,
            lo: Vec3::splat(-1.0),
            hi,
            sun_color: Vec3::from_array(settings.sun_color),
            ambient: Vec3::from_array(settings.ambient),
        })
    }
}

#[derive(Debug, Clone, Copy)]
enum Light<'a> {
    Precomputed(&'a [f32]),
    Raymarch(f32),
}

/// Everything one pixel needs, validated.
#[derive(Debug)]
struct Kernel<'a> {
    density: &'a [f32],
    dims: [usize; 3],
    bricks: &'a BrickMap,
    light: Light<'a>,
    settings: &'a RenderSettings,
    /// Unit vector toward the sun, index space.
    sun: Vec3,
    /// Eye in index space.
    eye: Vec3,
    inv_vs: Vec3,
    /// World-space camera basis; `right` and `up` are scaled to the image-plane half extents.
    forward: Vec3,
    right: Vec3,
    up: Vec3,
    /// Density support box in index space.
    lo: Vec3,
    hi: Vec3,
    sun_color: Vec3,
    ambient: Vec3,
}

/// Henyey–Greenstein phase function `(1 - g²) / (4π (1 + g² - 2 g cos θ)^{3/2})`.
pub fn phase_hg(cos_theta: f32, g: f32) -> f32 {
    let denom = (1.0 + g * g - 2.0 * g * cos_theta).max(1e-12);
    (1.0 - g * g) / (4.0 * std::f32::consts::PI * denom * denom.sqrt())
}

/// Ray / axis-aligned box intersection, clipped to `t >= 0`.
#[inline]
fn ray_box(o: Vec3, d: Vec3, lo: Vec3, hi: Vec3) -> Option<(f32, f32)> {
    let mut t0 = 0.0f32;
    let mut t1 = f32::INFINITY;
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

/// Trilinear sample between voxel centres; `zero_outside` selects 0 outside the grid
/// (density) or clamping to the edge voxels (attenuation).
#[inline]
fn trilinear(f: &[f32], dims: [usize; 3], p: Vec3, zero_outside: bool) -> f32 {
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
        (q.x + 1.0) as i64 - 1,
        (q.y + 1.0) as i64 - 1,
        (q.z + 1.0) as i64 - 1,
    );
    let t = q - Vec3::new(x0 as f32, y0 as f32, z0 as f32);
    let slab = nx * ny;
    if x0 >= 0 && y0 >= 0 && z0 >= 0 && (x0 as usize) + 1 < nx && (y0 as usize) + 1 < ny && {
        (z0 as usize) + 1 < nz
    } {
        let i = x0 as usize + nx * y0 as usize + slab * z0 as usize;
        let lerp = |a: f32, b: f32, t: f32| a + t * (b - a);
        let a00 = lerp(f[i], f[i + 1], t.x);
        let a10 = lerp(f[i + nx], f[i + nx + 1], t.x);
        let a01 = lerp(f[i + slab], f[i + slab + 1], t.x);
        let a11 = lerp(f[i + slab + nx], f[i + slab + nx + 1], t.x);
        let b0 = lerp(a00, a10, t.y);
        let b1 = lerp(a01, a11, t.y);
        return lerp(b0, b1, t.z);
    }
    // Slow path at the faces: corners outside the grid are 0 (density) or were clamped
    // onto the grid above (attenuation; then a corner is outside only on a size-1 axis).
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

impl Kernel<'_> {
    #[inline]
    fn density_at(&self, p: Vec3) -> f32 {
        // max(.., 0) also maps NaN to 0.
        trilinear(self.density, self.dims, p, true).max(0.0)
    }

    /// Visits the samples `t_k = t0 + (k + 1/2) step < t1` of the ray `o + t d` that have
    /// nonzero density, skipping empty bricks; `f(p, rho)` returns `false` to stop.
    #[inline]
    fn march(
        &self,
        o: Vec3,
        d: Vec3,
        t0: f32,
        t1: f32,
        step: f32,
        mut f: impl FnMut(Vec3, f32) -> bool,
    ) {
        let inv_d = Vec3::new(safe_inv(d.x), safe_inv(d.y), safe_inv(d.z));
        let b = BRICK as f32;
        let mut k: u64 = 0;
        loop {
            let t = t0 + (k as f32 + 0.5) * step;
            if t >= t1 {
                break;
            }
            let p = o + d * t;
            let brick = self.bricks.brick_of(p);
            if self.bricks.value(brick) <= 0.0 {
                // Leave the brick: the farthest t still inside its box along the ray.
                let mut exit = f32::INFINITY;
                for a in 0..3 {
                    let lo = -1.0 + b * brick[a] as f32;
                    let bound = if d[a] > 0.0 {
                        lo + b
                    } else if d[a] < 0.0 {
                        lo
                    } else {
                        continue;
                    };
                    exit = exit.min((bound - o[a]) * inv_d[a]);
                }
                if !exit.is_finite() {
                    break;
                }
                let next = ((exit - t0) / step - 0.5).floor() + 1.0;
                k = if next > k as f32 { next as u64 } else { k + 1 };
                continue;
            }
            let rho = self.density_at(p);
            if rho > 0.0 && !f(p, rho) {
                break;
            }
            k += 1;
        }
    }

    /// Sun attenuation at `p`.
    #[inline]
    fn light_at(&self, p: Vec3) -> f32 {
        match self.light {
            Light::Precomputed(l) => trilinear(l, self.dims, p, false),
            Light::Raymarch(step) => {
                let Some((_, t1)) = ray_box(p, self.sun, self.lo, self.hi) else {
                    return 1.0;
                };
                let k = self.settings.extinction;
                let mut tau = 0.0f32;
                self.march(p, self.sun, 0.0, t1, step, |_, rho| {
                    tau += k * rho * step;
                    tau < MAX_LIGHT_DEPTH
                });
                (-tau).exp()
            }
        }
    }

    fn pixel(&self, px: usize, py: usize) -> Vec3 {
        let s = self.settings;
        let x = 2.0 * (px as f32 + 0.5) / s.width as f32 - 1.0;
        let y = 1.0 - 2.0 * (py as f32 + 0.5) / s.height as f32;
        let dir_world = (self.forward + self.right * x + self.up * y).normalize();
        let sky = Vec3::from_array(s.sky(dir_world.to_array()));
        let d = (dir_world * self.inv_vs).normalize();
        let Some((t0, t1)) = ray_box(self.eye, d, self.lo, self.hi) else {
            return sky;
        };
        let phase = phase_hg(d.dot(self.sun), s.hg_g);
        let sun = self.sun_color * phase;
        let (k, albedo, step) = (s.extinction, s.albedo, s.step);
        let mut trans = 1.0f32;
        let mut color = Vec3::ZERO;
        self.march(self.eye, d, t0, t1, step, |p, rho| {
            let a = 1.0 - (-k * rho * step).exp();
            let l = self.light_at(p);
            color += (sun * l + self.ambient) * (trans * a * albedo);
            trans *= 1.0 - a;
            trans >= MIN_TRANSMITTANCE
        });
        color + sky * trans
    }
}

#[inline]
fn safe_inv(v: f32) -> f32 {
    if v == 0.0 {
        f32::INFINITY
    } else {
        1.0 / v
    }
}

/// Linear value to an 8-bit sRGB code (clamped to `[0, 1]` first).
pub fn linear_to_srgb8(v: f32) -> u8 {
    let v = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) };
    let s = if v <= 0.003_130_8 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5) as u8
}

/// Renders 8-bit sRGB into `out_rgb8` (`width * height * 3` bytes, rows top to bottom).
/// Allocates a fresh [`RenderScratch`]; use [`RenderScratch::render`] for sequences.
pub fn render(
    density: &[f32],
    dims: [usize; 3],
    voxel_size: [f64; 3],
    camera: &Camera,
    lighting: Lighting<'_>,
    settings: &RenderSettings,
    out_rgb8: &mut [u8],
) -> Result<(), RenderError> {
    RenderScratch::new().render(
        Volume {
            density,
            dims,
            voxel_size,
        },
        camera,
        lighting,
        settings,
        out_rgb8,
    )
}

/// Renders linear RGB into `out_rgb` (`width * height * 3` values, rows top to bottom).
/// Allocates a fresh [`RenderScratch`]; use [`RenderScratch::render_linear`] for sequences.
pub fn render_linear(
    density: &[f32],
    dims: [usize; 3],
    voxel_size: [f64; 3],
    camera: &Camera,
    lighting: Lighting<'_>,
    settings: &RenderSettings,
    out_rgb: &mut [f32],
) -> Result<(), RenderError> {
    RenderScratch::new().render_linear(
        Volume {
            density,
            dims,
            voxel_size,
        },
        camera,
        lighting,
        settings,
        out_rgb,
    )
}

/// Values a PSNR can be computed over, with their peak value.
pub trait PsnrSample: Copy {
    /// The peak signal value (255 for `u8`, 1 for linear `f32`).
    const PEAK: f64;
    /// The value as `f64`.
    fn to_f64(self) -> f64;
}

impl PsnrSample for u8 {
    const PEAK: f64 = 255.0;
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
}

impl PsnrSample for f32 {
    const PEAK: f64 = 1.0;
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
}

/// Peak signal-to-noise ratio `10 log10(peak² / MSE)` in dB (peak 255 for `u8`, 1 for `f32`;
/// `f32` values are clamped to `[0, 1]` first, as a display would). Infinite for identical
/// inputs; an error for different or zero lengths.
pub fn psnr<T: PsnrSample>(a: &[T], b: &[T]) -> Result<f64, RenderError> {
    if a.len() != b.len() || a.is_empty() {
        return Err(RenderError::BufferSize {
            what: "psnr operand",
            expected: a.len(),
            got: b.len(),
        });
    }
    let clamp = |v: f64| {
        if T::PEAK == 1.0 {
            v.clamp(0.0, 1.0)
        } else {
            v
        }
    };
    let se: f64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| {
            let d = clamp(x.to_f64()) - clamp(y.to_f64());
            d * d
        })
        .sum();
    let mse = se / a.len() as f64;
    Ok(if mse == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (T::PEAK * T::PEAK / mse).log10()
    })
}

fn invalid_input(msg: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, msg)
}

fn check_size(what: &str, width: usize, height: usize) -> io::Result<()> {
    if width == 0 || height == 0 || width > u16::MAX as usize || height > u16::MAX as usize {
        return Err(invalid_input(format!(
            "{what}: image size {width}x{height} must be between 1 and 65535 per side"
        )));
    }
    Ok(())
}

fn check_rgb8(what: &str, width: usize, height: usize, rgb8: &[u8]) -> io::Result<()> {
    check_size(what, width, height)?;
    if rgb8.len() != width * height * 3 {
        return Err(invalid_input(format!(
            "{what}: expected {} RGB bytes for {width}x{height}, got {}",
            width * height * 3,
            rgb8.len()
        )));
    }
    Ok(())
}

/// Writes an 8-bit RGB PNG (`rgb8` rows top to bottom).
pub fn write_png(path: &Path, width: usize, height: usize, rgb8: &[u8]) -> io::Result<()> {
    let what = path.display().to_string();
    check_rgb8(&what, width, height, rgb8)?;
    let file = File::create(path).map_err(|e| io::Error::new(e.kind(), format!("{what}: {e}")))?;
    let mut enc = png::Encoder::new(BufWriter::new(file), width as u32, height as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header()?;
    w.write_image_data(rgb8)?;
    w.finish()?;
    Ok(())
}

fn gif_err(e: gif::EncodingError) -> io::Error {
    match e {
        gif::EncodingError::Io(e) => e,
        other => io::Error::other(other.to_string()),
    }
}

/// An animated GIF, looping forever, written one RGB frame at a time. Each frame gets its own
/// 256-colour palette (NeuQuant, `gif::Frame::from_rgb_speed`).
pub struct GifWriter<W: Write> {
    encoder: gif::Encoder<W>,
    width: u16,
    height: u16,
    delay_cs: u16,
    speed: i32,
    frames: usize,
}

impl<W: Write> std::fmt::Debug for GifWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GifWriter")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("delay_cs", &self.delay_cs)
            .field("speed", &self.speed)
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

/// Default NeuQuant speed of [`GifWriter`] (1 = best, 30 = fastest).
pub const GIF_SPEED: i32 = 20;

impl GifWriter<BufWriter<File>> {
    /// Creates `path`; `delay_cs` is the frame time in hundredths of a second.
    pub fn create(path: &Path, width: usize, height: usize, delay_cs: u16) -> io::Result<Self> {
        let file = File::create(path)
            .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", path.display())))?;
        Self::new(BufWriter::new(file), width, height, delay_cs)
    }
}

impl<W: Write> GifWriter<W> {
    /// Starts a GIF on any writer.
    pub fn new(writer: W, width: usize, height: usize, delay_cs: u16) -> io::Result<Self> {
        check_size("gif", width, height)?;
        let mut encoder =
            gif::Encoder::new(writer, width as u16, height as u16, &[]).map_err(gif_err)?;
        encoder.set_repeat(gif::Repeat::Infinite).map_err(gif_err)?;
        Ok(Self {
            encoder,
            width: width as u16,
            height: height as u16,
            delay_cs,
            speed: GIF_SPEED,
            frames: 0,
        })
    }

    /// Sets the NeuQuant speed (clamped to 1..=30) for the following frames.
    pub fn set_speed(&mut self, speed: i32) {
        self.speed = speed.clamp(1, 30);
    }

    /// Appends one frame (`width * height * 3` bytes, rows top to bottom).
    pub fn add_frame(&mut self, rgb8: &[u8]) -> io::Result<()> {
        check_rgb8("gif frame", self.width as usize, self.height as usize, rgb8)?;
        let mut frame = gif::Frame::from_rgb_speed(self.width, self.height, rgb8, self.speed);
        frame.delay = self.delay_cs;
        self.encoder.write_frame(&frame).map_err(gif_err)?;
        self.frames += 1;
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Writes the trailer, flushes and returns the writer.
    pub fn finish(self) -> io::Result<W> {
        let mut w = self.encoder.into_inner()?;
        w.flush()?;
        Ok(w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A uniform-density ball of radius `r` (smooth over one voxel at the rim) in an `n³` grid.
    fn ball(n: usize, r: f32, rho: f32) -> Vec<f32> {
        let c = (n as f32 - 1.0) * 0.5;
        let mut v = vec![0.0; n * n * n];
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    let d = Vec3::new(x as f32 - c, y as f32 - c, z as f32 - c).length();
                    v[x + n * (y + n * z)] = rho * (r + 0.5 - d).clamp(0.0, 1.0);
                }
            }
        }
        v
    }

    /// Brute-force reference, independent of the renderer: trilinear density (0 outside),
    /// marched toward the sun from each voxel centre with a fine step until the grid's
    /// support box is left; `L = exp(-K tau)`.
    fn attenuation_reference(
        rho: &[f32],
        dims: [usize; 3],
        sun: [f32; 3],
        k: f32,
        step: f32,
    ) -> Vec<f32> {
        let [nx, ny, nz] = dims;
        let at = |p: [f64; 3]| -> f64 {
            let mut acc = 0.0;
            let f = [p[0].floor(), p[1].floor(), p[2].floor()];
            for c in 0..8 {
                let mut w = 1.0;
                let mut idx = [0i64; 3];
                for a in 0..3 {
                    let bit = (c >> a) & 1;
                    let t = p[a] - f[a];
                    w *= if bit == 1 { t } else { 1.0 - t };
                    idx[a] = f[a] as i64 + bit as i64;
                }
                if (0..3).all(|a| idx[a] >= 0 && idx[a] < dims[a] as i64) {
                    let i = idx[0] as usize + nx * (idx[1] as usize + ny * idx[2] as usize);
                    acc += w * f64::from(rho[i]);
                }
            }
            acc
        };
        let s = Vec3::from_array(sun).normalize();
        let s = [f64::from(s.x), f64::from(s.y), f64::from(s.z)];
        let step = f64::from(step);
        let mut out = vec![0.0; nx * ny * nz];
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let mut tau = 0.0;
                    let mut t = 0.5 * step;
                    loop {
                        let p = [
                            x as f64 + t * s[0],
                            y as f64 + t * s[1],
                            z as f64 + t * s[2],
                        ];
                        if (0..3).any(|a| p[a] <= -1.0 || p[a] >= dims[a] as f64) {
                            break;
                        }
                        tau += at(p) * step;
                        t += step;
                    }
                    out[x + nx * (y + ny * z)] = (-f64::from(k) * tau).exp() as f32;
                }
            }
        }
        out
    }

    fn side_camera(n: usize) -> Camera {
        let c = (n as f32 - 1.0) * 0.5;
        Camera {
            eye: [c, c - 3.0 * n as f32, c],
            target: [c, c, c],
            up: [0.0, 0.0, 1.0],
            fov_y_deg: 30.0,
        }
    }

    #[test]
    fn ball_lit_from_plus_x_is_brighter_on_the_plus_x_side() {
        let n = 32;
        let rho = ball(n, 10.0, 1.0);
        let settings = RenderSettings {
            width: 64,
            height: 64,
            sun_direction: [1.0, 0.0, 0.0],
            hg_g: 0.0,
            ambient: [0.0; 3],
            sky_top: [0.0; 3],
            sky_horizon: [0.0; 3],
            extinction: 0.3,
            ..RenderSettings::default()
        };
        let cam = side_camera(n);
        let mut img = vec![0.0f32; 64 * 64 * 3];
        render_linear(
            &rho,
            [n; 3],
            [1.0; 3],
            &cam,
            Lighting::Raymarch { step: 0.5 },
            &settings,
            &mut img,
        )
        .unwrap();
        // Camera on -y looking +y, up z: image right is +x.
        let (mut left, mut right) = (0.0f64, 0.0f64);
        for py in 0..64 {
            for px in 0..64 {
                let v = f64::from(img[3 * (px + 64 * py)]);
                if px < 32 {
                    left += v;
                } else {
                    right += v;
                }
            }
        }
        assert!(right > 3.0 * left, "right {right} left {left}");
        assert!(left > 0.0);
    }

    #[test]
    fn precomputed_matches_raymarch() {
        let n = 32;
        let rho = ball(n, 10.0, 0.8);
        let sun = normalize3([0.7, -0.3, 0.6]);
        let settings = RenderSettings {
            width: 96,
            height: 96,
            sun_direction: sun,
            extinction: 0.3,
            ..RenderSettings::default()
        };
        let l = attenuation_reference(&rho, [n; 3], sun, settings.extinction, 0.05);
        let cam = Camera::framing([n; 3], [1.0; 3]);
        let mut a = vec![0.0f32; 96 * 96 * 3];
        let mut b = vec![0.0f32; 96 * 96 * 3];
        let mut scratch = RenderScratch::new();
        let vol = Volume {
            density: &rho,
            dims: [n; 3],
            voxel_size: [1.0; 3],
        };
        scratch
            .render_linear(vol, &cam, Lighting::Precomputed(&l), &settings, &mut a)
            .unwrap();
        scratch
            .render_linear(
                vol,
                &cam,
                Lighting::Raymarch { step: 0.5 },
                &settings,
                &mut b,
            )
            .unwrap();
        let p = psnr(&a, &b).unwrap();
        println!("precomputed vs raymarch {p} dB");
        assert!(p >= 35.0, "psnr {p} dB");
        // And the lighting matters: fully lit (L = 1) is clearly different.
        let ones = vec![1.0f32; rho.len()];
        scratch
            .render_linear(vol, &cam, Lighting::Precomputed(&ones), &settings, &mut a)
            .unwrap();
        let p1 = psnr(&a, &b).unwrap();
        assert!(p1 < 35.0, "unshadowed psnr {p1} dB");
    }

    #[test]
    fn empty_space_skipping_changes_nothing() {
        // A small blob in a big empty grid: compare against a brick map that marks every
        // brick occupied (no skipping).
        let n = 40;
        let mut rho = vec![0.0f32; n * n * n];
        for z in 5..12 {
            for y in 20..30 {
                for x in 28..36 {
                    rho[x + n * (y + n * z)] = 0.5;
                }
            }
        }
        let settings = RenderSettings {
            width: 48,
            height: 40,
            ..RenderSettings::default()
        };
        let cam = Camera::framing([n; 3], [1.0; 3]);
        let vol = Volume {
            density: &rho,
            dims: [n; 3],
            voxel_size: [1.0; 3],
        };
        let mut fast = vec![0.0f32; 48 * 40 * 3];
        let mut scratch = RenderScratch::new();
        scratch
            .render_linear(
                vol,
                &cam,
                Lighting::Raymarch { step: 0.5 },
                &settings,
                &mut fast,
            )
            .unwrap();
        assert!(scratch.bricks.maxima().contains(&0.0));
        let mut full = scratch.bricks.clone();
        full.max.iter_mut().for_each(|m| *m = 1.0);
        let kernel = Kernel {
            bricks: &full,
            ..scratch
                .prepare(
                    vol,
                    &cam,
                    Lighting::Raymarch { step: 0.5 },
                    &settings,
                    fast.len(),
                )
                .unwrap()
        };
        let mut max_diff = 0.0f32;
        let mut lit = 0;
        for py in 0..40 {
            for px in 0..48 {
                let c = kernel.pixel(px, py);
                let sky = Vec3::from_array(
                    settings.sky(
                        (kernel.forward
                            + kernel.right * (2.0 * (px as f32 + 0.5) / 48.0 - 1.0)
                            + kernel.up * (1.0 - 2.0 * (py as f32 + 0.5) / 40.0))
                            .normalize()
                            .to_array(),
                    ),
                );
                if (c - sky).abs().max_element() > 1e-3 {
                    lit += 1;
                }
                for k in 0..3 {
                    max_diff = max_diff.max((c[k] - fast[3 * (px + 48 * py) + k]).abs());
                }
            }
        }
        assert!(lit > 20, "the blob covers {lit} pixels");
        assert!(max_diff < 1e-5, "max diff {max_diff}");
    }

    #[test]
    fn background_is_the_sky_gradient() {
        let n = 16;
        let rho = ball(n, 5.0, 1.0);
        let settings = RenderSettings {
            width: 40,
            height: 30,
            ..RenderSettings::default()
        };
        // Look far to the side of the volume: nothing hits it.
        let cam = Camera {
            eye: [0.0, -50.0, 8.0],
            target: [-100.0, -50.0, 30.0],
            up: [0.0, 0.0, 1.0],
            fov_y_deg: 40.0,
        };
        let mut img = vec![0.0f32; 40 * 30 * 3];
        render_linear(
            &rho,
            [n; 3],
            [1.0; 3],
            &cam,
            Lighting::Raymarch { step: 0.5 },
            &settings,
            &mut img,
        )
        .unwrap();
        // Independent construction of the view direction of pixel (px, py).
        let f = Vec3::new(-100.0, 0.0, 22.0).normalize();
        let r = f.cross(Vec3::Z).normalize();
        let u = r.cross(f);
        let th = (20.0f32).to_radians().tan();
        for (px, py) in [(0, 0), (39, 0), (20, 15), (5, 29), (39, 29)] {
            let x = (2.0 * (px as f32 + 0.5) / 40.0 - 1.0) * th * 40.0 / 30.0;
            let y = (1.0 - 2.0 * (py as f32 + 0.5) / 30.0) * th;
            let d = (f + r * x + u * y).normalize();
            let h = d.z.max(0.0).sqrt();
            for k in 0..3 {
                let want =
                    settings.sky_horizon[k] + (settings.sky_top[k] - settings.sky_horizon[k]) * h;
                let got = img[3 * (px + 40 * py) + k];
                assert!(
                    (got - want).abs() < 1e-5,
                    "pixel ({px},{py}) {got} vs {want}"
                );
            }
        }
        // Rows higher in the image see more of the blue top colour (gradient, not constant).
        assert!(img[2] > img[3 * 40 * 29 + 2] || img[0] < img[3 * 40 * 29]);
    }

    #[test]
    fn framing_shows_the_whole_box() {
        for (dims, vs) in [
            ([32, 32, 32], [1.0; 3]),
            ([20, 40, 80], [1.0; 3]),
            ([32, 32, 48], [0.125, 0.125, 0.25]),
        ] {
            let cam = Camera::framing(dims, vs);
            let eye = Vec3::from_array(cam.eye);
            let f = (Vec3::from_array(cam.target) - eye).normalize();
            let half = (0.5 * cam.fov_y_deg).to_radians();
            assert!(cam.eye[2] > cam.target[2], "camera above the centre");
            for corner in 0..8 {
                let p = Vec3::new(
                    if corner & 1 == 1 {
                        dims[0] as f32 - 0.5
                    } else {
                        -0.5
                    } * vs[0] as f32,
                    if corner & 2 == 2 {
                        dims[1] as f32 - 0.5
                    } else {
                        -0.5
                    } * vs[1] as f32,
                    if corner & 4 == 4 {
                        dims[2] as f32 - 0.5
                    } else {
                        -0.5
                    } * vs[2] as f32,
                );
                let angle = (p - eye).normalize().dot(f).acos();
                assert!(angle < half, "corner {p} at {angle} rad outside {half}");
            }
        }
    }

    #[test]
    fn bad_buffers_are_errors() {
        let n = 8;
        let rho = vec![0.1f32; n * n * n];
        let settings = RenderSettings {
            width: 8,
            height: 4,
            ..RenderSettings::default()
        };
        let cam = Camera::framing([n; 3], [1.0; 3]);
        let ok = Lighting::Raymarch { step: 0.5 };
        let mut small = vec![0u8; 8 * 4 * 3 - 1];
        assert!(matches!(
            render(&rho, [n; 3], [1.0; 3], &cam, ok, &settings, &mut small),
            Err(RenderError::BufferSize { .. })
        ));
        let mut out = vec![0u8; 8 * 4 * 3];
        assert!(matches!(
            render(&rho[1..], [n; 3], [1.0; 3], &cam, ok, &settings, &mut out),
            Err(RenderError::BufferSize { .. })
        ));
        let short_l = vec![1.0f32; 10];
        assert!(matches!(
            render(
                &rho,
                [n; 3],
                [1.0; 3],
                &cam,
                Lighting::Precomputed(&short_l),
                &settings,
                &mut out
            ),
            Err(RenderError::BufferSize { .. })
        ));
        let degenerate = Camera {
            target: cam.eye,
            ..cam
        };
        assert!(matches!(
            render(&rho, [n; 3], [1.0; 3], &degenerate, ok, &settings, &mut out),
            Err(RenderError::InvalidCamera(_))
        ));
        let zero_step = RenderSettings {
            step: 0.0,
            ..settings.clone()
        };
        assert!(render(&rho, [n; 3], [1.0; 3], &cam, ok, &zero_step, &mut out).is_err());
        assert!(render(&rho, [n; 3], [1.0; 3], &cam, ok, &settings, &mut out).is_ok());
        assert!(psnr(&out[..3], &out[..4]).is_err());
    }

    #[test]
    fn psnr_values() {
        let a = [0u8, 10, 200, 255];
        assert_eq!(psnr(&a, &a).unwrap(), f64::INFINITY);
        let b = [1u8, 10, 200, 255];
        // MSE = 1/4 → 10 log10(255² · 4)
        let want = 10.0 * (255.0f64 * 255.0 * 4.0).log10();
        assert!((psnr(&a, &b).unwrap() - want).abs() < 1e-9);
        let x = [0.5f32, 0.5];
        let y = [0.6f32, 0.4];
        assert!((psnr(&x, &y).unwrap() - 20.0).abs() < 1e-4);
    }

    #[test]
    fn srgb_encoding() {
        assert_eq!(linear_to_srgb8(0.0), 0);
        assert_eq!(linear_to_srgb8(1.0), 255);
        assert_eq!(linear_to_srgb8(2.0), 255);
        assert_eq!(linear_to_srgb8(-1.0), 0);
        assert_eq!(linear_to_srgb8(f32::NAN), 0);
        // 18% grey is about 118 in sRGB.
        assert_eq!(linear_to_srgb8(0.18), 118);
    }

    #[test]
    fn phase_function_normalised() {
        for g in [-0.5f32, 0.0, 0.3, 0.8] {
            // ∫ p dω = 2π ∫_{-1}^{1} p(μ) dμ = 1
            let m = 20000;
            let integral: f64 = (0..m)
                .map(|i| {
                    let mu = -1.0 + 2.0 * (i as f64 + 0.5) / m as f64;
                    f64::from(phase_hg(mu as f32, g)) * 2.0 / m as f64
                })
                .sum::<f64>()
                * 2.0
                * std::f64::consts::PI;
            assert!((integral - 1.0).abs() < 1e-3, "g {g}: {integral}");
        }
    }

    #[test]
    fn png_and_gif_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (37, 21);
        let img: Vec<u8> = (0..w * h * 3).map(|i| (i * 7 % 256) as u8).collect();
        let png_path = dir.path().join("a.png");
        write_png(&png_path, w, h, &img).unwrap();
        let dec = png::Decoder::new(File::open(&png_path).unwrap());
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (w as u32, h as u32));
        assert_eq!(info.color_type, png::ColorType::Rgb);
        assert_eq!(&buf[..info.buffer_size()], &img[..]);
        assert!(write_png(&png_path, w, h, &img[1..]).is_err());

        let gif_path = dir.path().join("a.gif");
        let mut g = GifWriter::create(&gif_path, w, h, 4).unwrap();
        for f in 0..5u8 {
            let frame: Vec<u8> = img.iter().map(|v| v.wrapping_add(f * 40)).collect();
            g.add_frame(&frame).unwrap();
        }
        assert!(g.add_frame(&img[3..]).is_err());
        assert_eq!(g.frames(), 5);
        g.finish().unwrap();
        let mut opts = gif::DecodeOptions::new();
        opts.set_color_output(gif::ColorOutput::RGBA);
        let mut dec = opts.read_info(File::open(&gif_path).unwrap()).unwrap();
        assert_eq!((dec.width(), dec.height()), (w as u16, h as u16));
        let mut count = 0;
        while let Some(frame) = dec.read_next_frame().unwrap() {
            assert_eq!((frame.width, frame.height), (w as u16, h as u16));
            assert_eq!(frame.delay, 4);
            count += 1;
        }
        assert_eq!(count, 5);
    }
}
