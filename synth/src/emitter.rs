//! The emitter: a hot, dense sphere near the floor on a horizontal orbit, textured and
//! wobbled by a seeded value noise.

use std::f32::consts::TAU;

use crate::solver::Physics;

/// SplitMix64 finaliser.
fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hash of a 4-D integer lattice point to `[0, 1)`.
pub(crate) fn hash01(seed: u64, p: [i32; 4]) -> f32 {
    let mut h = mix64(seed);
    for c in p {
        h = mix64(h ^ (c as u32 as u64));
    }
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// Seeded 4-D value noise in `[0, 1]` (smoothstep-interpolated lattice hashes).
fn value_noise4(seed: u64, p: [f32; 4]) -> f32 {
    let mut base = [0i32; 4];
    let mut w = [0.0f32; 4];
    for k in 0..4 {
        let f = p[k].floor();
        base[k] = f as i32;
        let t = p[k] - f;
        w[k] = t * t * (3.0 - 2.0 * t);
    }
    let mut acc = 0.0;
    for corner in 0..16u32 {
        let mut weight = 1.0;
        let mut q = base;
        for k in 0..4 {
            if corner >> k & 1 == 1 {
                q[k] += 1;
                weight *= w[k];
            } else {
                weight *= 1.0 - w[k];
            }
        }
        acc += weight * hash01(seed, q);
    }
    acc
}

/// Adds density, heat and an upward push inside the orbiting spherical emitter.
pub(crate) fn emit(
    vel: &mut [[f32; 3]],
    scal: &mut [[f32; 2]],
    n: [usize; 3],
    ph: &Physics,
    t: f32,
    phase: f32,
) {
    let angle = ph.phase0 + TAU * phase;
    let slow =
        |k: f32| 2.0 * value_noise4(ph.seed ^ 0xabcd, [k, 0.5, 0.5, t * ph.wobble_rate]) - 1.0;
    // Slow wobble of the orbit radius and of the emission strength.
    let orbit = (ph.orbit_radius * (1.0 + ph.noise * slow(10.5))).min(1.5 * ph.orbit_radius);
    let strength = 1.0 + ph.noise * slow(20.5);
    let c = [
        ph.centre[0] + orbit * angle.cos(),
        ph.centre[1] + orbit * angle.sin(),
        ph.height,
    ];
    let r = ph.radius;
    let lo = |k: usize| ((c[k] - r).floor().max(0.0)) as usize;
    let hi = |k: usize| ((c[k] + r).ceil().max(0.0) as usize).min(n[k] - 1);
    let (nx, ny) = (n[0], n[1]);
    for z in lo(2)..=hi(2) {
        for y in lo(1)..=hi(1) {
            for x in lo(0)..=hi(0) {
                let d = [x as f32 - c[0], y as f32 - c[1], z as f32 - c[2]];
                let q = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) / (r * r);
                if q >= 1.0 {
                    continue;
                }
                let falloff = (1.0 - q) * (1.0 - q);
                // Noise in the emitter's own frame, drifting slowly in time.
                let f = ph.noise_freq;
                let nv = value_noise4(ph.seed, [d[0] * f, d[1] * f, d[2] * f, t * ph.noise_rate]);
                let amount = strength * falloff * (1.0 - ph.noise + 2.0 * ph.noise * nv);
                let i = x + nx * (y + ny * z);
                scal[i][0] += ph.dt * ph.rho_rate * amount;
                scal[i][1] += ph.dt * ph.temp_rate * amount;
                let target = ph.push * falloff;
                if vel[i][2] < target {
                    vel[i][2] += (target - vel[i][2]) * 0.5;
                }
            }
        }
    }
}
