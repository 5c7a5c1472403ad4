//! What to render: image size, optical parameters and display ([`RenderSettings`], with
//! [`TwoLobePhase`], [`Octaves`], [`ToneMap`]), how the sun's attenuation is obtained
//! ([`Lighting`]) and the density volume with its optional sky visibility ([`Volume`]).

use glam::Vec3;

use crate::RenderError;

/// Image size, step and the optical parameters of the cloud, the lights and the display.
///
/// Radiometry is linear RGB throughout: `sun_color` is the sun's irradiance on a surface facing
/// it, `sky_radiance` the radiance of a uniform sky lighting the cloud; both in the same
/// arbitrary linear unit, so a white diffuser in full sun has radiance `sun_color / π`. The
/// image before [`RenderSettings::tone_map`] is in that unit ([`crate::RenderScratch::render_linear`]).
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
    /// Sun irradiance (linear RGB).
    pub sun_color: [f32; 3],
    /// Background colour straight up (linear RGB; what rays that leave the volume see).
    pub sky_top: [f32; 3],
    /// Background colour at and below the horizon (linear RGB).
    pub sky_horizon: [f32; 3],
    /// Radiance of the uniform sky that lights the cloud (linear RGB): the sky term
    /// `σ_s · S(p) · sky_radiance / 2` ([`crate::shading`]); `[0; 3]` or `sky_light: false`
    /// turns it off.
    pub sky_radiance: [f32; 3],
    /// Whether the sky term is rendered.
    pub sky_light: bool,
    /// Extinction `K` per unit density per voxel length (same as the bake).
    pub extinction: f32,
    /// Single-scattering albedo (scattering / extinction), in `[0, 1]`.
    pub albedo: f32,
    /// The phase function: two Henyey–Greenstein lobes.
    pub phase: TwoLobePhase,
    /// Multiple scattering by Wrenninge's octaves, or `None` for single scattering only.
    pub multiple_scattering: Option<Octaves>,
    /// Multiplier applied to the linear image before the tone map (linear output is not scaled).
    pub exposure: f32,
    /// How `exposure × linear` becomes a display value in `[0, 1]` before sRGB encoding.
    pub tone_map: ToneMap,
}

/// A blend of two Henyey–Greenstein lobes, `w · HG(θ, g_forward) + (1 − w) · HG(θ, g_back)`: a
/// strong forward peak (the silver lining toward the sun) and a weak backward one (a lit side
/// seen with the sun behind the camera is not flat).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoLobePhase {
    /// Asymmetry of the forward lobe, in `(-1, 1)`.
    pub g_forward: f32,
    /// Asymmetry of the backward lobe, in `(-1, 1)`.
    pub g_back: f32,
    /// Weight `w` of the forward lobe, in `[0, 1]`.
    pub forward_weight: f32,
}

impl TwoLobePhase {
    /// One isotropic lobe (`g = 0`).
    pub const ISOTROPIC: TwoLobePhase = TwoLobePhase {
        g_forward: 0.0,
        g_back: 0.0,
        forward_weight: 1.0,
    };
}

/// The parameters of the multiple-scattering octaves (Wrenninge, *Oz: The Great and
/// Volumetric*, 2013), see [`crate::shading::SampleShading::sun_octaves`]: octave `i` scatters
/// with contribution `b^i`, sees the sun through the optical depth scaled by `a^i` and has the
/// phase eccentricity scaled by `c^i`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Octaves {
    /// Number of octaves `k` (1 is single scattering), at most [`crate::shading::MAX_OCTAVES`].
    pub octaves: u32,
    /// Extinction factor `a` in `(0, 1]`.
    pub extinction: f32,
    /// Contribution factor `b` in `[0, 1]`.
    pub contribution: f32,
    /// Eccentricity factor `c` in `[0, 1]`.
    pub eccentricity: f32,
}

impl Default for Octaves {
    /// Wrenninge's suggestion: `a = b = c = 1/2`, `k = 3`.
    fn default() -> Self {
        Octaves {
            octaves: 3,
            extinction: 0.5,
            contribution: 0.5,
            eccentricity: 0.5,
        }
    }
}

/// The display transform applied to `exposure × linear` before 8-bit sRGB encoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ToneMap {
    /// Krzysztof Narkowicz's fit of the ACES filmic reference rendering transform (2015),
    /// [`crate::image::aces_fitted`]: a soft shoulder instead of clipping, a toe in the shadows.
    #[default]
    AcesFitted,
    /// Clamp to `[0, 1]` (no curve).
    Clamp,
}

impl Default for RenderSettings {
    /// Physical defaults: a white-yellow sun of irradiance 6 and a blue sky of radiance about
    /// 0.3 (so the sky gives about a sixth of the sun's light on a horizontal surface, a clear
    /// day), cloud albedo 0.99, a two-lobe phase (0.8 forward, −0.3 back, 0.7 : 0.3), three
    /// octaves of multiple scattering, the ACES fitted tone map.
    fn default() -> Self {
        Self {
            width: 256,
            height: 256,
            step: 0.5,
            sun_direction: normalize3([0.55, -0.25, 0.8]),
            sun_color: [14.0, 13.5, 12.6],
            sky_top: [0.07, 0.18, 0.52],
            sky_horizon: [0.26, 0.40, 0.70],
            sky_radiance: [0.20, 0.30, 0.56],
            sky_light: true,
            extinction: 0.6,
            albedo: 0.99,
            phase: TwoLobePhase {
                g_forward: 0.6,
                g_back: -0.3,
                forward_weight: 0.8,
            },
            multiple_scattering: Some(Octaves::default()),
            exposure: 1.0,
            tone_map: ToneMap::AcesFitted,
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
            ("sky_radiance", self.sky_radiance),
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
        let p = self.phase;
        for (name, g) in [("g_forward", p.g_forward), ("g_back", p.g_back)] {
            if !(g.is_finite() && g.abs() < 1.0) {
                return bad(format!("phase {name} {g} must be in (-1, 1)"));
            }
        }
        if !(p.forward_weight.is_finite() && (0.0..=1.0).contains(&p.forward_weight)) {
            return bad(format!(
                "phase forward weight {} must be in [0, 1]",
                p.forward_weight
            ));
        }
        if let Some(o) = self.multiple_scattering {
            if o.octaves < 1 || o.octaves as usize > crate::shading::MAX_OCTAVES {
                return bad(format!(
                    "{} octaves: use 1 to {}",
                    o.octaves,
                    crate::shading::MAX_OCTAVES
                ));
            }
            if !(o.extinction.is_finite() && o.extinction > 0.0 && o.extinction <= 1.0) {
                return bad(format!(
                    "octave extinction a {} must be in (0, 1]",
                    o.extinction
                ));
            }
            for (name, v) in [
                ("contribution b", o.contribution),
                ("eccentricity c", o.eccentricity),
            ] {
                if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                    return bad(format!("octave {name} {v} must be in [0, 1]"));
                }
            }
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
    /// The sky visibility `S(p)` per voxel (same layout as the density; the package's
    /// `skylight` channel), trilinear, clamped to the edge voxels outside the grid. `None`:
    /// the sky term uses `S = 1` (unshadowed sky light, an upper bound; bake with `--skylight`).
    pub skylight: Option<&'a [f32]>,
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
        if let Some(s) = self.skylight {
            if s.len() != cells {
                return Err(RenderError::BufferSize {
                    what: "sky visibility",
                    expected: cells,
                    got: s.len(),
                });
            }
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
