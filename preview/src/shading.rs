//! The lighting model of one sample, term by term: the one place it lives (the camera march
//! calls [`SampleShading::in_scattered`]; a GPU port mirrors this file).
//!
//! At a camera-ray sample `p` with extinction `σ_t = K ρ(p)` and scattering `σ_s = albedo · σ_t`,
//! the radiance scattered toward the eye is `σ_s` times
//!
//! ```text
//! sun:  E_sun · Σ_{i=0}^{k-1} b^i · p(θ, c^i g) · L(p)^{a^i}     (Wrenninge's octaves; k = 1 is
//!                                                                single scattering)
//! sky:  L_sky · S(p) / 2                                        (uniform sky, isotropic phase)
//! ```
//!
//! * `E_sun` is the sun's irradiance ([`RenderSettings::sun_color`]), `θ` the scattering angle
//!   (`cos θ = d · s`, view direction `d` from the eye, `s` toward the sun), `p` the two-lobe
//!   Henyey–Greenstein phase ([`phase_two_lobe`]) with both asymmetries scaled by `c^i`.
//! * `L(p) = exp(−τ(p))` is the stored sun attenuation (eq. 3): `L^{a^i} = exp(−a^i τ)` is the
//!   attenuation through the optical depth scaled by `a^i`, so the octaves need no extra march.
//!   They do need `L` resolved deep into the cloud: with `a = 1/2` the third octave is `L^{1/4}`,
//!   and an 8-bit `L` (step 1/255) rounds to 0 once `τ > 6.2`, where `L^{1/4}` is still 0.21 —
//!   a band. Bake with `--attenuation-bits 16` (ARCHITECTURE.md, "Attenuation precision").
//! * `S(p) = Σ_k c_k exp(−τ(p, ω_k))` is the baked sky visibility (the solid-angle-weighted mean
//!   transmittance over the upper hemisphere, `Σ c_k = 1`). The in-scattered sky radiance is
//!   `σ_s ∫_{2π} p · L_sky · T dω = σ_s · L_sky · (2π / 4π) · S` for an isotropic phase.
//!
//! The octave sum is Wrenninge, *Oz: The Great and Volumetric* (SIGGRAPH 2013 talk; also in
//! *Production Volume Rendering*, SIGGRAPH 2017 course notes): it adds energy (Σ b^i = 1.75 for
//! the defaults), which stands in for the light that many bounces carry into the shadowed
//! interior and toward the back of the cloud.

use glam::Vec3;

use crate::settings::{RenderSettings, TwoLobePhase};

/// The most octaves [`crate::Octaves`] may ask for.
pub const MAX_OCTAVES: usize = 8;

/// Henyey–Greenstein phase function `(1 - g²) / (4π (1 + g² - 2 g cos θ)^{3/2})`.
#[inline]
pub fn phase_hg(cos_theta: f32, g: f32) -> f32 {
    let denom = (1.0 + g * g - 2.0 * g * cos_theta).max(1e-12);
    (1.0 - g * g) / (4.0 * std::f32::consts::PI * denom * denom.sqrt())
}

/// The two-lobe phase `w · HG(θ, s·g_forward) + (1 − w) · HG(θ, s·g_back)`, the asymmetries
/// scaled by `g_scale` (the octaves' `c^i`). Normalised to 1 over the sphere.
#[inline]
pub fn phase_two_lobe(cos_theta: f32, phase: &TwoLobePhase, g_scale: f32) -> f32 {
    let w = phase.forward_weight;
    w * phase_hg(cos_theta, g_scale * phase.g_forward)
        + (1.0 - w) * phase_hg(cos_theta, g_scale * phase.g_back)
}

/// What [`SampleShading::in_scattered`] needs that is constant along a camera ray (the phase
/// depends only on the angle between the ray and the sun): built once per ray, no allocation.
#[derive(Debug, Clone, Copy)]
pub struct SampleShading {
    /// `E_sun · b^i · p(θ, c^i g)` per octave.
    sun: [Vec3; MAX_OCTAVES],
    /// `a^i` per octave.
    exponent: [f32; MAX_OCTAVES],
    octaves: usize,
    /// `a = 1/2`: the powers are a chain of square roots.
    halving: bool,
    /// `L_sky / 2`, zero when the sky term is off.
    half_sky: Vec3,
}

impl SampleShading {
    /// The per-ray constants for a ray whose direction makes `cos θ = d · s` with the sun.
    pub fn new(settings: &RenderSettings, cos_theta: f32) -> SampleShading {
        let e_sun = Vec3::from_array(settings.sun_color);
        let (octaves, a, b, c) = match settings.multiple_scattering {
            Some(o) => (
                (o.octaves as usize).clamp(1, MAX_OCTAVES),
                o.extinction,
                o.contribution,
                o.eccentricity,
            ),
            None => (1, 1.0, 1.0, 1.0),
        };
        let mut sun = [Vec3::ZERO; MAX_OCTAVES];
        let mut exponent = [0.0; MAX_OCTAVES];
        let (mut ai, mut bi, mut ci) = (1.0f32, 1.0f32, 1.0f32);
        for i in 0..octaves {
            sun[i] = e_sun * (bi * phase_two_lobe(cos_theta, &settings.phase, ci));
            exponent[i] = ai;
            ai *= a;
            bi *= b;
            ci *= c;
        }
        let half_sky = if settings.sky_light {
            Vec3::from_array(settings.sky_radiance) * 0.5
        } else {
            Vec3::ZERO
        };
        SampleShading {
            sun,
            exponent,
            octaves,
            halving: a == 0.5,
            half_sky,
        }
    }

    /// Radiance scattered toward the eye per unit `σ_s` at a sample with sun attenuation `l`
    /// and sky visibility `s`: [`Self::sun_octaves`] + [`Self::sky`].
    #[inline]
    pub fn in_scattered(&self, l: f32, s: f32) -> Vec3 {
        self.sun_octaves(l) + self.sky(s)
    }

    /// The sun term, single and multiple scattering: `E_sun Σ_{i<k} b^i p(θ, c^i g) L^{a^i}`
    /// (Wrenninge's octaves).
    #[inline]
    pub fn sun_octaves(&self, l: f32) -> Vec3 {
        let l = l.clamp(0.0, 1.0);
        let mut c = self.sun[0] * l;
        if self.octaves > 1 {
            if self.halving {
                let mut p = l;
                for sun in &self.sun[1..self.octaves] {
                    p = p.sqrt();
                    c += *sun * p;
                }
            } else if l > 0.0 {
                let ln = l.ln();
                for i in 1..self.octaves {
                    c += self.sun[i] * (self.exponent[i] * ln).exp();
                }
            }
        }
        c
    }

    /// The sky term `L_sky · S / 2` (uniform sky, isotropic phase); zero when it is off.
    #[inline]
    pub fn sky(&self, s: f32) -> Vec3 {
        self.half_sky * s
    }

    /// Whether the sky term contributes (the march skips sampling `S` otherwise).
    pub fn has_sky(&self) -> bool {
        self.half_sky != Vec3::ZERO
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::settings::Octaves;

    fn settings(ms: Option<Octaves>) -> RenderSettings {
        RenderSettings {
            sun_color: [2.0, 2.0, 2.0],
            sky_radiance: [0.4, 0.5, 0.6],
            multiple_scattering: ms,
            ..RenderSettings::default()
        }
    }

    #[test]
    fn single_scattering_is_sun_times_phase_times_l() {
        let s = settings(None);
        let sh = SampleShading::new(&s, 0.3);
        let want = 2.0 * phase_two_lobe(0.3, &s.phase, 1.0) * 0.25;
        let got = sh.sun_octaves(0.25);
        assert!((got.x - want).abs() < 1e-6, "{got} vs {want}");
    }

    #[test]
    fn octaves_follow_wrenninge_for_any_a() {
        // a = 1/2 (square-root chain) and a = 0.4 (exp/ln) against the literal sum.
        for a in [0.5f32, 0.4] {
            let o = Octaves {
                octaves: 4,
                extinction: a,
                contribution: 0.6,
                eccentricity: 0.7,
            };
            let s = settings(Some(o));
            let sh = SampleShading::new(&s, -0.2);
            for l in [0.0f32, 1e-6, 0.01, 0.5, 1.0] {
                let want: f32 = (0..4)
                    .map(|i| {
                        2.0 * 0.6f32.powi(i)
                            * phase_two_lobe(-0.2, &s.phase, 0.7f32.powi(i))
                            * l.powf(a.powi(i))
                    })
                    .sum();
                let got = sh.sun_octaves(l).x;
                assert!(
                    (got - want).abs() <= 1e-5 * want.max(1.0),
                    "a {a} l {l}: {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn sky_term_is_half_the_sky_radiance_times_visibility_and_can_be_off() {
        let s = settings(None);
        let sh = SampleShading::new(&s, 0.0);
        assert!(
            (sh.sky(0.5) - Vec3::new(0.1, 0.125, 0.15))
                .abs()
                .max_element()
                < 1e-7
        );
        let off = RenderSettings {
            sky_light: false,
            ..s
        };
        let sh = SampleShading::new(&off, 0.0);
        assert!(!sh.has_sky());
        assert_eq!(sh.in_scattered(0.0, 1.0), Vec3::ZERO);
    }

    #[test]
    fn phase_functions_are_normalised() {
        let two = TwoLobePhase {
            g_forward: 0.8,
            g_back: -0.3,
            forward_weight: 0.7,
        };
        for (g, scale) in [
            (-0.5f32, 1.0f32),
            (0.0, 1.0),
            (0.3, 1.0),
            (0.8, 1.0),
            (0.0, 0.5),
        ] {
            // ∫ p dω = 2π ∫_{-1}^{1} p(μ) dμ = 1
            let m = 40000;
            let int = |f: &dyn Fn(f32) -> f32| {
                (0..m)
                    .map(|i| {
                        let mu = -1.0 + 2.0 * (i as f64 + 0.5) / m as f64;
                        f64::from(f(mu as f32)) * 2.0 / m as f64
                    })
                    .sum::<f64>()
                    * 2.0
                    * std::f64::consts::PI
            };
            let hg = int(&|mu| phase_hg(mu, g));
            assert!((hg - 1.0).abs() < 1e-3, "g {g}: {hg}");
            let tl = int(&|mu| phase_two_lobe(mu, &two, scale));
            assert!((tl - 1.0).abs() < 2e-3, "two-lobe scale {scale}: {tl}");
        }
        // The forward lobe dominates toward the sun.
        assert!(phase_two_lobe(1.0, &two, 1.0) > 10.0 * phase_two_lobe(-1.0, &two, 1.0));
    }
}
