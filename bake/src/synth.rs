//! Deterministic simulated cloud sequences for tests, demos and benchmarks.
//!
//! A small smoke solver on an `N³` grid (index space, unit voxels, z up) in the style of
//! Stam's "Stable Fluids" and Fedkiw et al.'s "Visual Simulation of Smoke":
//!
//! * collocated (cell-centred) velocity, density and temperature, `f32`;
//! * an emitter near the floor that **orbits** on a horizontal circle with a period of
//!   [`SynthOptions::period`] frames, with a fixed number of solver steps per frame, so the flow
//!   locks onto the period and frames recur (a fixed emitter only gives a statistically steady
//!   flow: in Mantaflow, none of 60 frames had a close match 10 or more frames away);
//! * buoyancy (temperature lifts, density weighs), vorticity confinement;
//! * pressure projection by a fixed number of Jacobi iterations (warm-started from the
//!   previous step's pressure), walls on the sides and floor, open top (`p = 0` above it);
//! * semi-Lagrangian advection (RK2 back-trace, trilinear, clamped to the grid) of everything,
//!   with magnitudes below 1e-9 flushed to 0 (no subnormals, exactly empty space);
//! * exponential dissipation of density, temperature and velocity, which balances the
//!   emission so the sequence becomes statistically steady after the warm-up.
//!
//! Velocities are in voxels per frame; one solver step advances `1 / steps_per_frame` frames.
//! Physical constants are scaled with the grid size so a 32³ and a 128³ run show roughly the
//! same plume at different resolutions. The plume rises to the top within the density
//! lifetime (20 frames) and partly leaves through the open top.
//!
//! Determinism: the only randomness is a seeded hash-based value noise in the emitter; every
//! pass is a per-cell map that reads shared buffers and writes disjoint z-slabs (rayon), so the
//! result does not depend on the number of threads or their scheduling.

use rayon::prelude::*;
use std::f32::consts::TAU;

/// Options of [`generate`]. All fields are public; start from [`Default`].
#[derive(Debug, Clone, PartialEq)]
pub struct SynthOptions {
    /// Grid size `N`: the volume is `N × N × N` voxels. At least [`MIN_SIZE`].
    pub size: usize,
    /// Number of frames passed to the sink (after the warm-up). At least 1.
    pub frames: usize,
    /// Orbit period of the emitter in frames. At least 2.
    pub period: usize,
    /// Seed of the emitter noise and of the emitter's starting angle.
    pub seed: u64,
    /// Solver steps per frame (fixed, so the emitter phase is exactly periodic per frame).
    pub steps_per_frame: usize,
    /// Frames simulated and discarded before the first output frame; `None` picks
    /// [`SynthOptions::default_warmup`].
    pub warmup: Option<usize>,
    /// Jacobi iterations of the pressure projection per step.
    pub pressure_iterations: usize,
    /// Vorticity-confinement strength (dimensionless; scaled by the grid size internally).
    pub vorticity: f32,
    /// Relative amplitude of the emitter's seeded value noise in `[0, 1]`: a fine texture on
    /// the emitted density and heat, and a slow wobble of the orbit radius and of the
    /// emission strength. 0 gives a strictly periodic emitter (closest recurrences; the flow
    /// itself still varies a little from orbit to orbit); larger values give recurrences that
    /// are close but clearly not exact.
    pub noise: f32,
}

/// Smallest accepted grid size.
pub const MIN_SIZE: usize = 8;

impl Default for SynthOptions {
    fn default() -> Self {
        Self {
            size: 64,
            frames: 64,
            period: 20,
            seed: 1,
            steps_per_frame: 2,
            warmup: None,
            pressure_iterations: 24,
            vorticity: 0.4,
            noise: 0.5,
        }
    }
}

impl SynthOptions {
    /// Warm-up used when [`SynthOptions::warmup`] is `None`: 80 frames (the total density
    /// overshoots while the first plume rises and settles to within a few percent of its
    /// steady level after about 80 frames; the density and velocity lifetimes are 20 frames),
    /// and at least three emitter orbits.
    pub fn default_warmup(&self) -> usize {
        (3 * self.period).max(80)
    }

    /// The warm-up actually used.
    pub fn effective_warmup(&self) -> usize {
        self.warmup.unwrap_or_else(|| self.default_warmup())
    }

    /// Grid dimensions `[nx, ny, nz]`.
    pub fn dims(&self) -> [usize; 3] {
        [self.size; 3]
    }

    /// Checks the options; [`generate`] calls this first.
    pub fn validate(&self) -> Result<(), SynthError> {
        if self.size < MIN_SIZE {
            return Err(SynthError::InvalidOption(format!(
                "size {} is too small (minimum {MIN_SIZE})",
                self.size
            )));
        }
        if self.size > 1024 {
            return Err(SynthError::InvalidOption(format!(
                "size {} is too large (maximum 1024)",
                self.size
            )));
        }
        if self.frames == 0 {
            return Err(SynthError::InvalidOption(
                "frames must be at least 1".into(),
            ));
        }
        if self.period < 2 {
            return Err(SynthError::InvalidOption(format!(
                "period {} must be at least 2 frames",
                self.period
            )));
        }
        if self.steps_per_frame == 0 || self.steps_per_frame > 64 {
            return Err(SynthError::InvalidOption(format!(
                "steps per frame {} must be in 1..=64",
                self.steps_per_frame
            )));
        }
        if self.pressure_iterations > 10_000 {
            return Err(SynthError::InvalidOption(format!(
                "pressure iterations {} is unreasonably large",
                self.pressure_iterations
            )));
        }
        if !(self.vorticity.is_finite() && self.vorticity >= 0.0 && self.vorticity <= 10.0) {
            return Err(SynthError::InvalidOption(format!(
                "vorticity {} must be a finite number in [0, 10]",
                self.vorticity
            )));
        }
        if !(self.noise.is_finite() && (0.0..=1.0).contains(&self.noise)) {
            return Err(SynthError::InvalidOption(format!(
                "noise {} must be in [0, 1]",
                self.noise
            )));
        }
        Ok(())
    }
}

/// Errors of the generator.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SynthError {
    /// An option is out of range.
    #[error("invalid synth option: {0}")]
    InvalidOption(String),
}

impl From<SynthError> for std::io::Error {
    fn from(e: SynthError) -> Self {
        std::io::Error::new(std::io::ErrorKind::InvalidInput, e)
    }
}

/// Runs the simulation and passes each output frame to `sink` as `(frame_index, density)`,
/// `density` being `N³` values, x fastest (`idx = x + N * (y + N * z)`), z up, all finite and
/// `>= 0`. Frames are streamed: only the solver state (about 11 volumes) is held in memory.
/// Stops at the first error of the sink and returns it.
pub fn generate<E, F>(opts: &SynthOptions, mut sink: F) -> Result<(), E>
where
    E: From<SynthError>,
    F: FnMut(usize, &[f32]) -> Result<(), E>,
{
    opts.validate()?;
    let mut solver = Solver::new(opts);
    let warmup = opts.effective_warmup();
    let mut frame = vec![0.0f32; solver.cells()];
    for _ in 0..warmup {
        solver.advance_frame();
    }
    for i in 0..opts.frames {
        solver.advance_frame();
        solver.density_into(&mut frame);
        sink(i, &frame)?;
    }
    Ok(())
}

/// Convenience for small runs: all frames in memory.
pub fn generate_frames(opts: &SynthOptions) -> Result<Vec<Vec<f32>>, SynthError> {
    let mut frames = Vec::with_capacity(opts.frames.min(4096));
    generate(opts, |_, f: &[f32]| {
        frames.push(f.to_vec());
        Ok::<(), SynthError>(())
    })?;
    Ok(frames)
}

/// Physical constants of one run, in voxels and frames, derived from the options.
#[derive(Debug, Clone)]
struct Physics {
    dt: f32,
    /// Buoyancy per unit temperature (voxels / frame²).
    lift: f32,
    /// Weight per unit density (voxels / frame²).
    weight: f32,
    /// Vorticity confinement ε (voxels / frame).
    confinement: f32,
    /// Per-step decay factors (lifetimes in frames: 20 each).
    vel_decay: f32,
    rho_decay: f32,
    temp_decay: f32,
    /// Emitter: orbit centre, radius and height, sphere radius (voxels), emission rates per
    /// frame, upward push (voxels / frame), period (frames), starting angle, noise.
    centre: [f32; 2],
    orbit_radius: f32,
    height: f32,
    radius: f32,
    rho_rate: f32,
    temp_rate: f32,
    push: f32,
    period: usize,
    phase0: f32,
    noise: f32,
    noise_freq: f32,
    noise_rate: f32,
    wobble_rate: f32,
    seed: u64,
}

impl Physics {
    fn new(opts: &SynthOptions) -> Self {
        let n = opts.size as f32;
        let s = n / 64.0;
        let dt = 1.0 / opts.steps_per_frame as f32;
        let decay = |tau: f32| (-dt / tau).exp();
        Self {
            dt,
            lift: 0.30 * s,
            weight: 0.05 * s,
            confinement: opts.vorticity * s,
            vel_decay: decay(20.0),
            rho_decay: decay(20.0),
            temp_decay: decay(20.0),
            centre: [0.5 * (n - 1.0), 0.5 * (n - 1.0)],
            orbit_radius: 0.20 * n,
            height: 0.14 * n,
            radius: 0.09 * n,
            rho_rate: 2.0,
            temp_rate: 3.0,
            push: 1.5 * s,
            period: opts.period,
            phase0: hash01(opts.seed, [0x5eed, 0, 0, 0]) * TAU,
            noise: opts.noise,
            noise_freq: 6.0 / (0.09 * n),
            noise_rate: 0.35,
            wobble_rate: 0.1,
            seed: opts.seed,
        }
    }
}

/// The solver state and its preallocated scratch buffers.
struct Solver {
    n: [usize; 3],
    phys: Physics,
    pressure_iterations: usize,
    /// Global step counter (warm-up included).
    step: u64,
    steps_per_frame: usize,
    vel: Vec<[f32; 3]>,
    /// Advection target, and the curl during the force pass.
    vel_tmp: Vec<[f32; 3]>,
    /// Density and temperature.
    scal: Vec<[f32; 2]>,
    scal_tmp: Vec<[f32; 2]>,
    pressure: Vec<f32>,
    pressure_tmp: Vec<f32>,
    /// Divergence during projection, |curl| during the force pass.
    div: Vec<f32>,
    /// A row of zeros (Dirichlet ghost row above the open top).
    zeros: Vec<f32>,
}

impl Solver {
    fn new(opts: &SynthOptions) -> Self {
        let n = opts.dims();
        let cells = n[0] * n[1] * n[2];
        Self {
            n,
            phys: Physics::new(opts),
            pressure_iterations: opts.pressure_iterations,
            step: 0,
            steps_per_frame: opts.steps_per_frame,
            vel: vec![[0.0; 3]; cells],
            vel_tmp: vec![[0.0; 3]; cells],
            scal: vec![[0.0; 2]; cells],
            scal_tmp: vec![[0.0; 2]; cells],
            pressure: vec![0.0; cells],
            pressure_tmp: vec![0.0; cells],
            div: vec![0.0; cells],
            zeros: vec![0.0; n[0]],
        }
    }

    fn cells(&self) -> usize {
        self.n[0] * self.n[1] * self.n[2]
    }

    fn density_into(&self, out: &mut [f32]) {
        out.par_iter_mut()
            .zip(self.scal.par_iter())
            .for_each(|(o, s)| *o = s[0]);
    }

    fn advance_frame(&mut self) {
        for _ in 0..self.steps_per_frame {
            self.advance_step();
        }
    }

    fn advance_step(&mut self) {
        // Emitter time at the middle of the step, in frames, and the orbit phase in [0, 1)
        // from the integer step count, so the emitter is exactly periodic in frames.
        let steps_per_orbit = (self.phys.period * self.steps_per_frame) as u64;
        let t = ((self.step as f64 + 0.5) / self.steps_per_frame as f64) as f32;
        let phase = ((self.step % steps_per_orbit) as f64 + 0.5) / steps_per_orbit as f64;
        emit(
            &mut self.vel,
            &mut self.scal,
            self.n,
            &self.phys,
            t,
            phase as f32,
        );
        curl(&self.vel, self.n, &mut self.vel_tmp, &mut self.div);
        apply_forces(
            &mut self.vel,
            &self.scal,
            &self.vel_tmp,
            &self.div,
            self.n,
            &self.phys,
        );
        divergence(&self.vel, self.n, &mut self.div);
        for _ in 0..self.pressure_iterations {
            jacobi(
                &self.pressure,
                &self.div,
                self.n,
                &self.zeros,
                &mut self.pressure_tmp,
            );
            std::mem::swap(&mut self.pressure, &mut self.pressure_tmp);
        }
        subtract_gradient(&mut self.vel, &self.pressure, self.n, &self.zeros);
        advect(
            &self.vel,
            &self.scal,
            self.n,
            &self.phys,
            &mut self.vel_tmp,
            &mut self.scal_tmp,
        );
        std::mem::swap(&mut self.vel, &mut self.vel_tmp);
        std::mem::swap(&mut self.scal, &mut self.scal_tmp);
        self.step += 1;
    }
}

/// SplitMix64 finaliser.
fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hash of a 4-D integer lattice point to `[0, 1)`.
fn hash01(seed: u64, p: [i32; 4]) -> f32 {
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
fn emit(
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
fn curl(vel: &[[f32; 3]], n: [usize; 3], curl_out: &mut [[f32; 3]], mag_out: &mut [f32]) {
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
fn apply_forces(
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
fn divergence(vel: &[[f32; 3]], n: [usize; 3], div: &mut [f32]) {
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
fn jacobi(p: &[f32], div: &[f32], n: [usize; 3], zeros: &[f32], out: &mut [f32]) {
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
fn subtract_gradient(vel: &mut [[f32; 3]], p: &[f32], n: [usize; 3], zeros: &[f32]) {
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
fn advect(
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

#[cfg(test)]
mod tests {
    use super::*;

    fn small(size: usize, frames: usize) -> SynthOptions {
        SynthOptions {
            size,
            frames,
            warmup: Some(10),
            ..SynthOptions::default()
        }
    }

    fn l2(a: &[f32], b: &[f32]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(&x, &y)| {
                let d = f64::from(x) - f64::from(y);
                d * d
            })
            .sum::<f64>()
            .sqrt()
    }

    #[test]
    fn same_seed_gives_identical_bytes() {
        let opts = small(24, 6);
        let a = generate_frames(&opts).unwrap();
        let b = generate_frames(&opts).unwrap();
        assert_eq!(a.len(), 6);
        for (fa, fb) in a.iter().zip(&b) {
            let ba: Vec<u32> = fa.iter().map(|v| v.to_bits()).collect();
            let bb: Vec<u32> = fb.iter().map(|v| v.to_bits()).collect();
            assert_eq!(ba, bb);
        }
        // A single-threaded pool must give the same bytes as the default pool.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let c = pool.install(|| generate_frames(&opts).unwrap());
        assert!(a
            .iter()
            .zip(&c)
            .all(|(x, y)| x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits())));
        // A different seed gives a different sequence.
        let d = generate_frames(&SynthOptions { seed: 2, ..opts }).unwrap();
        assert!(l2(&a[5], &d[5]) > 0.0);
    }

    #[test]
    fn density_is_finite_nonnegative_and_nonzero() {
        let frames = generate_frames(&small(24, 4)).unwrap();
        for f in &frames {
            assert_eq!(f.len(), 24 * 24 * 24);
            assert!(f.iter().all(|v| v.is_finite() && *v >= 0.0));
            let total: f64 = f.iter().map(|&v| f64::from(v)).sum();
            assert!(total > 1.0, "total density {total}");
            // The plume stays away from the side walls: almost all mass inside the box
            // interior, and the top layer carries only a small share.
            let top: f64 = f[24 * 24 * 23..].iter().map(|&v| f64::from(v)).sum();
            assert!(top < 0.1 * total, "top {top} of {total}");
        }
    }

    #[test]
    fn invalid_options_are_errors() {
        for bad in [
            SynthOptions {
                size: 4,
                ..SynthOptions::default()
            },
            SynthOptions {
                frames: 0,
                ..SynthOptions::default()
            },
            SynthOptions {
                period: 1,
                ..SynthOptions::default()
            },
            SynthOptions {
                steps_per_frame: 0,
                ..SynthOptions::default()
            },
            SynthOptions {
                noise: f32::NAN,
                ..SynthOptions::default()
            },
        ] {
            assert!(matches!(
                generate_frames(&bad),
                Err(SynthError::InvalidOption(_))
            ));
        }
    }

    #[test]
    fn sink_error_stops_generation() {
        let mut seen = 0;
        let r = generate(&small(16, 10), |i, _| {
            seen += 1;
            if i == 2 {
                Err(std::io::Error::other("disk full"))
            } else {
                Ok(())
            }
        });
        assert!(r.is_err());
        assert_eq!(seen, 3);
    }

    /// Mean distance between frames `lag` apart.
    fn mean_lag_distance(frames: &[Vec<f32>], lag: usize) -> f64 {
        let n = frames.len() - lag;
        (0..n)
            .map(|i| l2(&frames[i], &frames[i + lag]))
            .sum::<f64>()
            / n as f64
    }

    /// `mean D(lag P) / mean D(lag P/2)` on a 32³ run of 40 frames with period 10.
    fn recurrence_ratio(seed: u64, noise: f32) -> f64 {
        let period = 10;
        let opts = SynthOptions {
            size: 32,
            frames: 40,
            period,
            seed,
            noise,
            ..SynthOptions::default()
        };
        let frames = generate_frames(&opts).unwrap();
        mean_lag_distance(&frames, period) / mean_lag_distance(&frames, period / 2)
    }

    #[test]
    fn orbiting_emitter_makes_frames_recur_at_the_period() {
        // Half an orbit apart the emitter is on the other side of the domain; a whole orbit
        // apart the flow is close to where it was.
        let default_noise = SynthOptions::default().noise;
        let noisy = [
            recurrence_ratio(1, default_noise),
            recurrence_ratio(2, default_noise),
        ];
        for r in noisy {
            assert!(r < 0.9, "lag P / lag P/2 = {r}");
        }
        // Without emitter noise the recurrence is much closer, and closer than with noise.
        let clean = recurrence_ratio(1, 0.0);
        assert!(
            clean < 0.6 && clean < noisy[0],
            "clean {clean}, noisy {noisy:?}"
        );
    }

    /// Loopability figure for the report (run with `--ignored --nocapture`).
    #[test]
    #[ignore]
    fn loopability_figure() {
        let size: usize = std::env::var("SYNTH_SIZE")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(64);
        let opts = SynthOptions {
            size,
            frames: 60,
            ..SynthOptions::default()
        };
        let frames = generate_frames(&opts).unwrap();
        let n = frames.len();
        let mut d = vec![0.0f64; n * n];
        for i in 0..n {
            for j in i + 1..n {
                let v = l2(&frames[i], &frames[j]);
                d[i * n + j] = v;
                d[j * n + i] = v;
            }
        }
        let adj = (0..n - 1).map(|i| d[i * n + i + 1]).sum::<f64>() / (n - 1) as f64;
        let matched = (0..n)
            .filter(|&i| (0..n).any(|j| i.abs_diff(j) >= 10 && d[i * n + j] <= 2.0 * adj))
            .count();
        for lag in [1, 5, 10, 15, 20, 40] {
            println!("lag {lag}: mean D {:.3}", mean_lag_distance(&frames, lag));
        }
        println!(
            "{size}^3 x {n}: mean adjacent D {adj:.3}; {matched} of {n} frames have a match >= 10 frames away within 2x"
        );
    }
}
