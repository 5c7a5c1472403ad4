//! The marches: camera rays through the volume (early termination, brick skipping), shaded per
//! sample by [`crate::shading`], and, for [`Lighting::Raymarch`], a light march toward the sun at
//! every sample. See the crate docs for the equations.

use cloudloop_format::grid;
use glam::Vec3;
use rayon::prelude::*;

use crate::bricks::{BrickMap, BRICK};
use crate::camera::Camera;
use crate::image::display_to_srgb8;
use crate::settings::{Lighting, RenderSettings, Volume};
use crate::shading::SampleShading;
use crate::RenderError;

/// Camera rays stop once the transmittance falls below this.
pub const MIN_TRANSMITTANCE: f32 = 1e-3;

/// Light marches ([`Lighting::Raymarch`]) stop once the optical depth exceeds this
/// (`exp(-9.2) ≈ 1e-4`).
const MAX_LIGHT_DEPTH: f32 = 9.2;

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
    /// `srgb(tone_map(exposure * linear))` ([`crate::image::display_to_srgb8`]).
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
        let (exposure, tone) = (settings.exposure, settings.tone_map);
        out.par_chunks_mut(w * 3).enumerate().for_each(|(py, row)| {
            for px in 0..w {
                let c = kernel.pixel(px, py) * exposure;
                for k in 0..3 {
                    row[3 * px + k] = display_to_srgb8(c[k], tone);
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
        let basis = camera
            .ray_basis(
                volume.dims,
                volume.voxel_size,
                settings.width,
                settings.height,
            )
            .map_err(RenderError::InvalidCamera)?;
        self.bricks.build(volume.density, volume.dims)?;
        let (lo, hi) = grid::support(volume.dims);
        Ok(Kernel {
            density: volume.density,
            skylight: volume.skylight,
            dims: volume.dims,
            bricks: &self.bricks,
            light,
            settings,
            sun: Vec3::from_array(settings.sun_direction).normalize(),
            eye: basis.eye,
            inv_vs: basis.inv_vs,
            forward: basis.forward,
            right: basis.right,
            up: basis.up,
            lo: Vec3::from_array(lo),
            hi: Vec3::from_array(hi),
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
    skylight: Option<&'a [f32]>,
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
}

impl Kernel<'_> {
    #[inline]
    fn density_at(&self, p: Vec3) -> f32 {
        // max(.., 0) also maps NaN to 0.
        grid::sample_trilinear(self.density, self.dims, p.to_array()).max(0.0)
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
            Light::Precomputed(l) => grid::sample_trilinear_clamped(l, self.dims, p.to_array()),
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

    /// Sky visibility at `p` (1 without a skylight channel: unshadowed sky light).
    #[inline]
    fn sky_visibility_at(&self, p: Vec3) -> f32 {
        match self.skylight {
            Some(s) => grid::sample_trilinear_clamped(s, self.dims, p.to_array()),
            None => 1.0,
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
        let shading = SampleShading::new(s, d.dot(self.sun));
        let sky_on = shading.has_sky();
        let (k, albedo, step) = (s.extinction, s.albedo, s.step);
        let mut trans = 1.0f32;
        let mut color = Vec3::ZERO;
        self.march(self.eye, d, t0, t1, step, |p, rho| {
            let a = 1.0 - (-k * rho * step).exp();
            let l = self.light_at(p);
            let sv = if sky_on {
                self.sky_visibility_at(p)
            } else {
                0.0
            };
            color += shading.in_scattered(l, sv) * (trans * a * albedo);
            trans *= 1.0 - a;
            trans >= MIN_TRANSMITTANCE
        });
        color + sky * trans
    }
}

/// [`grid::ray_box`] on `glam` vectors.
#[inline]
fn ray_box(o: Vec3, d: Vec3, lo: Vec3, hi: Vec3) -> Option<(f32, f32)> {
    grid::ray_box(o.to_array(), d.to_array(), lo.to_array(), hi.to_array())
}

#[inline]
fn safe_inv(v: f32) -> f32 {
    if v == 0.0 {
        f32::INFINITY
    } else {
        1.0 / v
    }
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
            skylight: None,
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
            skylight: None,
        },
        camera,
        lighting,
        settings,
        out_rgb,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::psnr;
    use crate::render;
    use crate::settings::normalize3;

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
            phase: crate::TwoLobePhase::ISOTROPIC,
            sky_light: false,
            multiple_scattering: None,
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
            skylight: None,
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
            skylight: None,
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
    fn camera_errors_say_what_is_wrong() {
        let n = 8;
        let rho = vec![0.1f32; n * n * n];
        let settings = RenderSettings {
            width: 4,
            height: 4,
            ..RenderSettings::default()
        };
        let ok = Lighting::Raymarch { step: 0.5 };
        let mut out = vec![0u8; 4 * 4 * 3];
        let cam = Camera::framing([n; 3], [1.0; 3]);
        let mut msg = |c: &Camera| match render(&rho, [n; 3], [1.0; 3], c, ok, &settings, &mut out)
        {
            Err(RenderError::InvalidCamera(m)) => m,
            other => panic!("{other:?}"),
        };
        let same = Camera {
            target: cam.eye,
            ..cam
        };
        assert!(msg(&same).contains("eye equals target"));
        let far = Camera {
            eye: [1e30, 0.0, 0.0],
            ..cam
        };
        let m = msg(&far);
        assert!(m.contains("too far") && !m.contains("equals target"), "{m}");
        let parallel = Camera {
            up: [0.0; 3],
            ..cam
        };
        assert!(msg(&parallel).contains("up is parallel"));
        // A tiny eye-to-target distance (its f32 square underflows) still renders.
        let close = Camera {
            eye: [0.0, 0.0, 0.0],
            target: [1e-30, 1e-30, 1e-30],
            up: [0.0, 0.0, 1.0],
            ..cam
        };
        assert!(render(&rho, [n; 3], [1.0; 3], &close, ok, &settings, &mut out).is_ok());
    }

    #[test]
    fn image_sizes_are_bounded() {
        use crate::settings::{check_image_size, MAX_IMAGE_SIDE};
        assert!(check_image_size(1, MAX_IMAGE_SIDE).is_ok());
        for (w, h) in [
            (0, 1),
            (1, 0),
            (MAX_IMAGE_SIDE + 1, 1),
            (usize::MAX, usize::MAX),
        ] {
            assert!(check_image_size(w, h).is_err(), "{w}x{h}");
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

    /// The package's quantization of `L` (FORMAT.md: `value = q · scale`, `scale = 1 / qmax`,
    /// q rounded to nearest).
    fn quantized(l: &[f32], bits: u32) -> Vec<f32> {
        let qmax = ((1u32 << bits) - 1) as f32;
        l.iter().map(|&v| (v * qmax + 0.5).floor() / qmax).collect()
    }

    /// The multiple-scattering octaves read `L^{1/4}` deep in the shadow: from today's 8-bit
    /// linear `L` they band (whole regions where `L` rounds to 0 or to 1/255), from the 16-bit
    /// `L` of `--attenuation-bits 16` they do not. Compared in display codes (tone-mapped sRGB)
    /// against the unquantized `L`, sun only (the sky term would hide the shadow).
    #[test]
    fn octaves_do_not_band_with_16_bit_attenuation() {
        // τ through the ball's diameter: 2 · 10.5 · 0.5 = 10.5 (16-bit L resolves τ < 11.8).
        let n = 32;
        let rho = ball(n, 10.0, 1.0);
        let sun = normalize3([1.0, 0.3, 0.4]);
        let settings = RenderSettings {
            width: 96,
            height: 96,
            sun_direction: sun,
            extinction: 0.5,
            sky_light: false,
            ..RenderSettings::default()
        };
        let l = attenuation_reference(&rho, [n; 3], sun, settings.extinction, 0.1);
        let deep = l
            .iter()
            .zip(&rho)
            .filter(|(&l, &r)| r > 0.0 && l < 0.5 / 255.0)
            .count();
        assert!(
            deep > 500,
            "the test needs a deep shadow: {deep} voxels with L < 1/510"
        );
        // Looking at the shadowed side, from the side opposite the sun.
        let c = (n as f32 - 1.0) * 0.5;
        let cam = Camera {
            eye: [c - 2.6 * n as f32, c - 1.2 * n as f32, c + 0.6 * n as f32],
            target: [c, c, c],
            up: [0.0, 0.0, 1.0],
            fov_y_deg: 40.0,
        };
        let vol = Volume {
            density: &rho,
            dims: [n; 3],
            voxel_size: [1.0; 3],
            skylight: None,
        };
        let mut scratch = RenderScratch::new();
        let mut draw = |l: &[f32]| {
            let mut img = vec![0u8; 96 * 96 * 3];
            scratch
                .render(vol, &cam, Lighting::Precomputed(l), &settings, &mut img)
                .unwrap();
            img
        };
        let exact = draw(&l);
        let err = |img: &[u8]| {
            let d: Vec<i32> = img
                .iter()
                .zip(&exact)
                .map(|(&a, &b)| (i32::from(a) - i32::from(b)).abs())
                .collect();
            (
                *d.iter().max().unwrap(),
                d.iter().filter(|&&v| v >= 3).count(),
            )
        };
        let (max8, bad8) = err(&draw(&quantized(&l, 8)));
        let (max16, bad16) = err(&draw(&quantized(&l, 16)));
        println!(
            "8-bit L: max {max8} codes, {bad8} values off by >= 3; 16-bit L: max {max16}, {bad16}"
        );
        assert!(max16 <= 1, "16-bit L: off by {max16} codes");
        assert!(
            max8 >= 3 && bad8 > 100,
            "8-bit L bands: max {max8}, {bad8} values off by >= 3"
        );
    }
    /// Each term does what it is for, on a ball lit from above and seen from the side: the
    /// octaves add light and most of it (relatively) to the shadowed lower half; a sky
    /// visibility S (here the transmittance straight up, a stand-in for the baked channel)
    /// darkens the base against unshadowed sky light; no term leaves the top darker than the base.
    #[test]
    fn terms_light_the_top_and_the_octaves_fill_the_shadow() {
        let n = 32;
        let rho = ball(n, 11.0, 1.0);
        let up = [0.0, 0.0, 1.0];
        let base = RenderSettings {
            width: 64,
            height: 64,
            sun_direction: up,
            extinction: 0.4,
            tone_map: crate::ToneMap::Clamp,
            sky_top: [0.0; 3],
            sky_horizon: [0.0; 3],
            ..RenderSettings::default()
        };
        let l = attenuation_reference(&rho, [n; 3], up, base.extinction, 0.1);
        let cam = side_camera(n);
        let halves = |settings: &RenderSettings, sky: Option<&[f32]>| -> (f64, f64) {
            let vol = Volume {
                density: &rho,
                dims: [n; 3],
                voxel_size: [1.0; 3],
                skylight: sky,
            };
            let mut img = vec![0.0f32; 64 * 64 * 3];
            RenderScratch::new()
                .render_linear(vol, &cam, Lighting::Precomputed(&l), settings, &mut img)
                .unwrap();
            // The cloud's light (black background) in the upper and lower thirds of the ball's
            // disc (rows 18 to 46).
            let (mut top, mut bottom) = (0.0f64, 0.0f64);
            for py in 0..64 {
                for px in 24..40 {
                    let v = f64::from(img[3 * (px + 64 * py)]);
                    if (19..27).contains(&py) {
                        top += v;
                    } else if (37..45).contains(&py) {
                        bottom += v;
                    }
                }
            }
            (top, bottom)
        };
        let sun_only = RenderSettings {
            sky_light: false,
            multiple_scattering: None,
            ..base.clone()
        };
        let with_ms = RenderSettings {
            sky_light: false,
            ..base.clone()
        };
        let (t1, b1) = halves(&sun_only, None);
        let (t2, b2) = halves(&with_ms, None);
        assert!(t1 > 2.0 * b1, "sun only: top {t1} bottom {b1}");
        assert!(
            t2 > t1 && b2 > b1,
            "octaves add light: {t1}->{t2}, {b1}->{b2}"
        );
        assert!(
            b2 / b1 > t2 / t1,
            "octaves fill the shadow most: top x{} bottom x{}",
            t2 / t1,
            b2 / b1
        );
        let (t3, b3) = halves(&base, None);
        let (t4, b4) = halves(&base, Some(&l));
        assert!(t3 > t2 && b3 > b2, "sky light adds light");
        assert!(
            b4 < b3 && t4 <= t3,
            "shadowed sky light darkens: top {t3}->{t4}, bottom {b3}->{b4}"
        );
        assert!(
            (b3 - b4) / b3 > (t3 - t4) / t3,
            "the base loses more sky light than the top"
        );
        assert!(t4 > b4);
    }
}
