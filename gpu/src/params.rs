//! The uniform block of the marcher (`Params` in `march.wgsl`), built from the CPU renderer's
//! own [`RenderSettings`] and [`Camera`], so both renderers light and frame a volume the same
//! way.

use bytemuck::{Pod, Zeroable};
use cloudloop_player::BlendMode;
use cloudloop_preview::{Camera, Octaves, RenderSettings, ToneMap, BRICK, MAX_OCTAVES};
use glam::{DVec3, Vec3};

use crate::device::GpuError;

/// Most volume channels the uniforms have a scale for (`scales`, two vec4).
pub const MAX_CHANNELS: usize = 8;

/// `Params` of `march.wgsl`, std140-compatible (every vector 16 bytes, 288 bytes in all).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct Params {
    pub eye: [f32; 4],
    pub forward: [f32; 4],
    pub right: [f32; 4],
    pub up: [f32; 4],
    pub inv_vs: [f32; 4],
    pub dims: [f32; 4],
    pub sun: [f32; 4],
    pub sun_color: [f32; 4],
    /// `L_sky / 2`, zero with the sky term off.
    pub half_sky: [f32; 4],
    pub sky_top: [f32; 4],
    pub sky_horizon: [f32; 4],
    pub bdims: [u32; 4],
    /// Texture value → physical value of channel `c` of [`crate::CHANNELS`] at
    /// `scales[c / 4][c % 4]` (`q_max · scale` for unorm textures; the value of an absent
    /// channel's constant texture).
    pub scales: [[f32; 4]; MAX_CHANNELS / 4],
    pub size: [u32; 2],
    pub extinction: f32,
    pub albedo: f32,
    pub step: f32,
    pub exposure: f32,
    pub w: f32,
    pub exact_blend: u32,
    pub g_forward: f32,
    pub g_back: f32,
    pub forward_weight: f32,
    /// Wrenninge's octaves `k` (1: single scattering) and `a`, `b`, `c`.
    pub octaves: u32,
    pub ms_a: f32,
    pub ms_b: f32,
    pub ms_c: f32,
    /// 0: ACES fitted, 1: clamp.
    pub tone_map: u32,
}

fn v4(v: Vec3) -> [f32; 4] {
    [v.x, v.y, v.z, 0.0]
}

fn c4(c: [f32; 3]) -> [f32; 4] {
    [c[0], c[1], c[2], 0.0]
}

/// Bricks per axis of a grid: `ceil((n + 1) / BRICK)`, as `cloudloop_preview::BrickMap`.
pub fn brick_dims(dims: [usize; 3]) -> [usize; 3] {
    dims.map(|n| (n + 1).div_ceil(BRICK))
}

impl Params {
    /// The uniform block for a `dims` grid of `voxel_size` seen by `camera` under `settings`
    /// (image size, step, optics: the fields of [`RenderSettings`]); the camera's rays are the
    /// CPU renderer's ([`Camera::ray_basis`], with its checks). The frame weight and texture
    /// scales are set per frame by the renderer.
    pub fn new(
        dims: [usize; 3],
        voxel_size: [f64; 3],
        camera: &Camera,
        settings: &RenderSettings,
        blend: BlendMode,
    ) -> Result<Params, GpuError> {
        let bad = |m: String| Err(GpuError::Limits(m));
        cloudloop_preview::check_image_size(settings.width, settings.height)
            .map_err(|e| GpuError::Limits(e.to_string()))?;
        if !(settings.step.is_finite() && settings.step >= 0.01) {
            return bad(format!("step {} must be a number >= 0.01", settings.step));
        }
        let vs = DVec3::from_array(voxel_size).as_vec3();
        if !(vs.is_finite() && vs.min_element() > 0.0) {
            return bad(format!("voxel size {voxel_size:?} must be finite and > 0"));
        }
        let basis = camera
            .ray_basis(dims, voxel_size, settings.width, settings.height)
            .map_err(|m| GpuError::Limits(format!("invalid camera: {m}")))?;
        let sun = Vec3::from_array(settings.sun_direction).normalize_or_zero();
        if sun == Vec3::ZERO || !sun.is_finite() {
            return bad(format!(
                "sun direction {:?} must be finite and nonzero",
                settings.sun_direction
            ));
        }
        // Single scattering is one octave with a = b = c = 1 (as SampleShading::new).
        let ms = settings.multiple_scattering.unwrap_or(Octaves {
            octaves: 1,
            extinction: 1.0,
            contribution: 1.0,
            eccentricity: 1.0,
        });
        if ms.octaves < 1 || ms.octaves as usize > MAX_OCTAVES {
            return bad(format!("{} octaves: use 1 to {MAX_OCTAVES}", ms.octaves));
        }
        if !(ms.extinction.is_finite() && ms.extinction > 0.0 && ms.extinction <= 1.0) {
            return bad(format!(
                "octave extinction a {} must be in (0, 1]",
                ms.extinction
            ));
        }
        if !(settings.exposure.is_finite() && settings.exposure >= 0.0) {
            return bad(format!("exposure {} must be >= 0", settings.exposure));
        }
        let half_sky = if settings.sky_light {
            Vec3::from_array(settings.sky_radiance) * 0.5
        } else {
            Vec3::ZERO
        };
        let bd = brick_dims(dims);
        Ok(Params {
            eye: v4(basis.eye),
            forward: v4(basis.forward),
            right: v4(basis.right),
            up: v4(basis.up),
            inv_vs: v4(basis.inv_vs),
            dims: [dims[0] as f32, dims[1] as f32, dims[2] as f32, 0.0],
            sun: v4(sun),
            sun_color: c4(settings.sun_color),
            half_sky: v4(half_sky),
            sky_top: c4(settings.sky_top),
            sky_horizon: c4(settings.sky_horizon),
            bdims: [bd[0] as u32, bd[1] as u32, bd[2] as u32, 0],
            scales: [[1.0; 4]; MAX_CHANNELS / 4],
            size: [settings.width as u32, settings.height as u32],
            extinction: settings.extinction,
            albedo: settings.albedo,
            step: settings.step,
            exposure: settings.exposure,
            w: 1.0,
            exact_blend: u32::from(blend == BlendMode::Exact),
            g_forward: settings.phase.g_forward,
            g_back: settings.phase.g_back,
            forward_weight: settings.phase.forward_weight,
            octaves: ms.octaves,
            ms_a: ms.extinction,
            ms_b: ms.contribution,
            ms_c: ms.eccentricity,
            tone_map: match settings.tone_map {
                ToneMap::AcesFitted => 0,
                ToneMap::Clamp => 1,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_matches_the_wgsl_struct() {
        // 11 vec4 + vec4<u32> + 2 vec4 + vec2<u32> + 14 scalars = 288 bytes, a multiple of 16.
        assert_eq!(std::mem::size_of::<Params>(), 288);
        assert_eq!(std::mem::offset_of!(Params, scales), 192);
        assert_eq!(std::mem::offset_of!(Params, size), 224);
        assert_eq!(std::mem::offset_of!(Params, extinction), 232);
        assert_eq!(std::mem::offset_of!(Params, tone_map), 284);
    }

    #[test]
    fn brick_dims_cover_the_support() {
        assert_eq!(brick_dims([7, 8, 15]), [1, 2, 2]);
        assert_eq!(brick_dims([53, 53, 80]), [7, 7, 11]);
    }

    #[test]
    fn degenerate_cameras_are_refused() {
        let s = RenderSettings::default();
        let mut c = Camera::framing([8, 8, 8], [1.0; 3]);
        assert!(Params::new([8; 3], [1.0; 3], &c, &s, BlendMode::Linear).is_ok());
        c.up = [0.0, 0.0, 0.0];
        assert!(Params::new([8; 3], [1.0; 3], &c, &s, BlendMode::Linear).is_err());
        let mut c = Camera::framing([8, 8, 8], [1.0; 3]);
        c.fov_y_deg = 0.0;
        assert!(Params::new([8; 3], [1.0; 3], &c, &s, BlendMode::Linear).is_err());
        // The CPU renderer's checks, the distance limit included.
        let mut c = Camera::framing([8, 8, 8], [1.0; 3]);
        c.eye = [1e30, 0.0, 0.0];
        let e = Params::new([8; 3], [1.0; 3], &c, &s, BlendMode::Linear)
            .unwrap_err()
            .to_string();
        assert!(e.contains("invalid camera") && e.contains("too far"), "{e}");
    }

    #[test]
    fn the_rays_are_the_cpu_renderers() {
        let s = RenderSettings {
            width: 96,
            height: 64,
            ..RenderSettings::default()
        };
        let (dims, vs) = ([20, 30, 40], [0.5, 0.5, 0.25]);
        let c = Camera::framing(dims, vs);
        let b = c.ray_basis(dims, vs, s.width, s.height).unwrap();
        let p = Params::new(dims, vs, &c, &s, BlendMode::Linear).unwrap();
        for (got, want) in [
            (p.eye, b.eye),
            (p.forward, b.forward),
            (p.right, b.right),
            (p.up, b.up),
            (p.inv_vs, b.inv_vs),
        ] {
            assert_eq!(got[..3], want.to_array());
        }
    }

    #[test]
    fn lighting_switches_reach_the_uniforms() {
        let c = Camera::framing([8, 8, 8], [1.0; 3]);
        let on = RenderSettings::default();
        let p = Params::new([8; 3], [1.0; 3], &c, &on, BlendMode::Linear).unwrap();
        assert_eq!(p.octaves, 3);
        assert_eq!(p.tone_map, 0);
        assert_eq!(p.half_sky[..3], on.sky_radiance.map(|v| v * 0.5));
        let off = RenderSettings {
            sky_light: false,
            multiple_scattering: None,
            tone_map: ToneMap::Clamp,
            ..on
        };
        let p = Params::new([8; 3], [1.0; 3], &c, &off, BlendMode::Linear).unwrap();
        assert_eq!((p.octaves, p.ms_a, p.tone_map), (1, 1.0, 1));
        assert_eq!(p.half_sky, [0.0; 4]);
        let bad = RenderSettings {
            multiple_scattering: Some(Octaves {
                octaves: 9,
                ..Octaves::default()
            }),
            ..on
        };
        assert!(Params::new([8; 3], [1.0; 3], &c, &bad, BlendMode::Linear).is_err());
    }
}
