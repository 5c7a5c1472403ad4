//! Forces and the pressure projection: curl, buoyancy and vorticity confinement, divergence,
//! Jacobi iterations, gradient subtraction.

use rayon::prelude::*;

use crate::solver::Physics;

/// Clamped neighbour indices along one axis: `(previous, next)` offsets in elements.
#[inline]
fn neighbours(i: usize, len: usize, stride: usize) -> (usize, usize, f32) {
    // Returns offsets to subtract / add and the inverse of the difference span.
    let back = if i > 0 { stride } else { 0 };
    let fwd = if i + 1 < len { stride } else { 0 };
    let span = ((back != 0) as u32 + (fwd != 0) as u32).max(1) as f32;
    (back, fwd, 1.0 / span)
}

/// Curl of the velocity (central differences, one-sided at the faces) into `curl_out`
/// and its magnitude into `mag_out`.
pub(crate) fn curl(
    vel: &[[f32; 3]],
    n: [usize; 3],
    curl_out: &mut [[f32; 3]],
    mag_out: &mut [f32],
) {
    let [nx, ny, nz] = n;
    let slab = nx * ny;
    curl_out
        .par_chunks_mut(slab)
        .zip(mag_out.par_chunks_mut(slab))
        .enumerate()
        .for_each(|(z, (co, mo))| {
            let (zb, zf, zs) = neighbours(z, nz, slab);
            for y in 0..ny {
                let (yb, yf, ys) = neighbours(y, ny, nx);
                for x in 0..nx {
                    let (xb, xf, xs) = neighbours(x, nx, 1);
                    let i = x + nx * y + slab * z;
                    let dx = |c: usize| (vel[i + xf][c] - vel[i - xb][c]) * xs;
                    let dy = |c: usize| (vel[i + yf][c] - vel[i - yb][c]) * ys;
                    let dz = |c: usize| (vel[i + zf][c] - vel[i - zb][c]) * zs;
                    let w = [dy(2) - dz(1), dz(0) - dx(2), dx(1) - dy(0)];
                    let l = x + nx * y;
                    co[l] = w;
                    mo[l] = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
                }
            }
        });
}

/// Buoyancy (temperature up, density down) and vorticity confinement `ε (N × ω)`,
/// `N = ∇|ω| / |∇|ω||`, added to the velocity for one step.
pub(crate) fn apply_forces(
    vel: &mut [[f32; 3]],
    scal: &[[f32; 2]],
    curl: &[[f32; 3]],
    mag: &[f32],
    n: [usize; 3],
    ph: &Physics,
) {
    let [nx, ny, nz] = n;
    let slab = nx * ny;
    let dt = ph.dt;
    vel.par_chunks_mut(slab).enumerate().for_each(|(z, vo)| {
        let (zb, zf, zs) = neighbours(z, nz, slab);
        for y in 0..ny {
            let (yb, yf, ys) = neighbours(y, ny, nx);
            for x in 0..nx {
                let (xb, xf, xs) = neighbours(x, nx, 1);
                let i = x + nx * y + slab * z;
                let g = [
                    (mag[i + xf] - mag[i - xb]) * xs,
                    (mag[i + yf] - mag[i - yb]) * ys,
                    (mag[i + zf] - mag[i - zb]) * zs,
                ];
                let gl = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt() + 1e-6;
                let nn = [g[0] / gl, g[1] / gl, g[2] / gl];
                let w = curl[i];
                let e = ph.confinement;
                let f = [
                    e * (nn[1] * w[2] - nn[2] * w[1]),
                    e * (nn[2] * w[0] - nn[0] * w[2]),
                    e * (nn[0] * w[1] - nn[1] * w[0]) + ph.lift * scal[i][1]
                        - ph.weight * scal[i][0],
                ];
                let v = &mut vo[x + nx * y];
                v[0] += dt * f[0];
                v[1] += dt * f[1];
                v[2] += dt * f[2];
            }
        }
    });
}

/// Central-difference divergence. Ghost cells: walls (x, y faces, floor) mirror the normal
/// velocity with the opposite sign (zero flux through the face); the open top copies it.
pub(crate) fn divergence(vel: &[[f32; 3]], n: [usize; 3], div: &mut [f32]) {
    let [nx, ny, nz] = n;
    let slab = nx * ny;
    div.par_chunks_mut(slab)
        .enumerate()
        .for_each(|(z, dz_out)| {
            for y in 0..ny {
                for x in 0..nx {
                    let i = x + nx * y + slab * z;
                    let c = vel[i];
                    let um = if x > 0 { vel[i - 1][0] } else { -c[0] };
                    let up = if x + 1 < nx { vel[i + 1][0] } else { -c[0] };
                    let vm = if y > 0 { vel[i - nx][1] } else { -c[1] };
                    let vp = if y + 1 < ny { vel[i + nx][1] } else { -c[1] };
                    let wm = if z > 0 { vel[i - slab][2] } else { -c[2] };
                    let wp = if z + 1 < nz { vel[i + slab][2] } else { c[2] };
                    dz_out[x + nx * y] = 0.5 * ((up - um) + (vp - vm) + (wp - wm));
                }
            }
        });
}

/// One Jacobi iteration of `∇²p = div` (7-point Laplacian): Neumann walls (the missing
/// neighbour is dropped from the diagonal), Dirichlet `p = 0` above the open top.
pub(crate) fn jacobi(p: &[f32], div: &[f32], n: [usize; 3], zeros: &[f32], out: &mut [f32]) {
    let [nx, ny, nz] = n;
    let slab = nx * ny;
    out.par_chunks_mut(slab).enumerate().for_each(|(z, oz)| {
        for y in 0..ny {
            let base = nx * y + slab * z;
            let row = &p[base..base + nx];
            let d = &div[base..base + nx];
            // Missing y/z neighbour rows on walls contribute a zero row and no diagonal term;
            // the Dirichlet row above the top contributes zero but counts in the diagonal.
            let mut k = 2.0f32;
            let ym = if y > 0 {
                k += 1.0;
                &p[base - nx..base]
            } else {
                zeros
            };
            let yp = if y + 1 < ny {
                k += 1.0;
                &p[base + nx..base + 2 * nx]
            } else {
                zeros
            };
            let zm = if z > 0 {
                k += 1.0;
                &p[base - slab..base - slab + nx]
            } else {
                zeros
            };
            k += 1.0; // top: interior neighbour or Dirichlet ghost
            let zp = if z + 1 < nz {
                &p[base + slab..base + slab + nx]
            } else {
                zeros
            };
            let o = &mut oz[nx * y..nx * y + nx];
            let inv = 1.0 / k;
            let inv_edge = 1.0 / (k - 1.0);
            let yz = |x: usize| ym[x] + yp[x] + zm[x] + zp[x] - d[x];
            o[0] = (row[1] + yz(0)) * inv_edge;
            for x in 1..nx - 1 {
                o[x] = (row[x - 1] + row[x + 1] + yz(x)) * inv;
            }
            o[nx - 1] = (row[nx - 2] + yz(nx - 1)) * inv_edge;
        }
    });
}

/// `u -= ∇p` (central differences with the same ghost rules as [`jacobi`]).
pub(crate) fn subtract_gradient(vel: &mut [[f32; 3]], p: &[f32], n: [usize; 3], zeros: &[f32]) {
    let [nx, ny, nz] = n;
    let slab = nx * ny;
    vel.par_chunks_mut(slab).enumerate().for_each(|(z, vz)| {
        for y in 0..ny {
            let base = nx * y + slab * z;
            let row = &p[base..base + nx];
            let ym = if y > 0 { &p[base - nx..base] } else { row };
            let yp = if y + 1 < ny {
                &p[base + nx..base + 2 * nx]
            } else {
                row
            };
            let zm = if z > 0 {
                &p[base - slab..base - slab + nx]
            } else {
                row
            };
            let zp = if z + 1 < nz {
                &p[base + slab..base + slab + nx]
            } else {
                zeros
            };
            let v = &mut vz[nx * y..nx * y + nx];
            for x in 0..nx {
                let pm = if x > 0 { row[x - 1] } else { row[x] };
                let pp = if x + 1 < nx { row[x + 1] } else { row[x] };
                v[x][0] -= 0.5 * (pp - pm);
                v[x][1] -= 0.5 * (yp[x] - ym[x]);
                v[x][2] -= 0.5 * (zp[x] - zm[x]);
            }
        }
    });
}
