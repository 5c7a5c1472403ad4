//! Semi-Lagrangian advection (RK2 back-trace, trilinear clamped to the grid) of velocity,
//! density and temperature, with tiny magnitudes flushed to 0.

use rayon::prelude::*;

use crate::solver::Physics;

/// Trilinear weights of an index-space point, clamped to the grid: the flat index of the
/// lower corner and the fractional offsets.
#[derive(Clone, Copy)]
struct Stencil {
    i: usize,
    t: [f32; 3],
}

#[inline(always)]
fn stencil(n: [usize; 3], p: [f32; 3]) -> Stencil {
    let mut i0 = [0usize; 3];
    let mut t = [0.0f32; 3];
    for k in 0..3 {
        let max = (n[k] - 1) as f32;
        // q >= 0, so truncation is floor (and avoids a libm call without SSE4.1).
        let q = p[k].clamp(0.0, max);
        let b = (q as usize).min(n[k] - 2);
        i0[k] = b;
        t[k] = q - b as f32;
    }
    Stencil {
        i: i0[0] + n[0] * (i0[1] + n[1] * i0[2]),
        t,
    }
}

/// Trilinear sample of a `C`-component field at a [`stencil`].
#[inline(always)]
fn gather<const C: usize>(f: &[[f32; C]], n: [usize; 3], st: Stencil) -> [f32; C] {
    let (nx, slab) = (n[0], n[0] * n[1]);
    let i = st.i;
    let c000 = f[i];
    let c100 = f[i + 1];
    let c010 = f[i + nx];
    let c110 = f[i + nx + 1];
    let c001 = f[i + slab];
    let c101 = f[i + slab + 1];
    let c011 = f[i + slab + nx];
    let c111 = f[i + slab + nx + 1];
    let mut out = [0.0f32; C];
    let [tx, ty, tz] = st.t;
    for c in 0..C {
        let a00 = c000[c] + tx * (c100[c] - c000[c]);
        let a10 = c010[c] + tx * (c110[c] - c010[c]);
        let a01 = c001[c] + tx * (c101[c] - c001[c]);
        let a11 = c011[c] + tx * (c111[c] - c011[c]);
        let b0 = a00 + ty * (a10 - a00);
        let b1 = a01 + ty * (a11 - a01);
        out[c] = b0 + tz * (b1 - b0);
    }
    out
}

/// Values below this magnitude are set to 0 after each advection: the exponential tails that
/// interpolation spreads into empty space would otherwise end up as subnormal floats (slow
/// arithmetic) and leave no part of the grid exactly empty for a renderer's space skipping.
const FLUSH_BELOW: f32 = 1e-9;

#[inline(always)]
fn flush(v: f32) -> f32 {
    if v.abs() < FLUSH_BELOW {
        0.0
    } else {
        v
    }
}

/// Semi-Lagrangian advection of velocity, density and temperature (RK2 back-trace through
/// the current velocity), with the per-step dissipation applied.
pub(crate) fn advect(
    vel: &[[f32; 3]],
    scal: &[[f32; 2]],
    n: [usize; 3],
    ph: &Physics,
    vel_out: &mut [[f32; 3]],
    scal_out: &mut [[f32; 2]],
) {
    let [nx, ny, _] = n;
    let slab = nx * ny;
    let dt = ph.dt;
    vel_out
        .par_chunks_mut(slab)
        .zip(scal_out.par_chunks_mut(slab))
        .enumerate()
        .for_each(|(z, (vo, so))| {
            let zf = z as f32;
            for y in 0..ny {
                let yf = y as f32;
                for x in 0..nx {
                    let l = x + nx * y;
                    let u = vel[l + slab * z];
                    let xf = x as f32;
                    let mid = [
                        xf - 0.5 * dt * u[0],
                        yf - 0.5 * dt * u[1],
                        zf - 0.5 * dt * u[2],
                    ];
                    let um = gather(vel, n, stencil(n, mid));
                    let src = stencil(n, [xf - dt * um[0], yf - dt * um[1], zf - dt * um[2]]);
                    let v = gather(vel, n, src);
                    let s = gather(scal, n, src);
                    vo[l] = [
                        flush(v[0] * ph.vel_decay),
                        flush(v[1] * ph.vel_decay),
                        flush(v[2] * ph.vel_decay),
                    ];
                    so[l] = [flush(s[0] * ph.rho_decay), flush(s[1] * ph.temp_decay)];
                }
            }
        });
}
