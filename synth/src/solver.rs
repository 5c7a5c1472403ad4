//! The solver state and one step (the order of the passes); the passes are in the sibling
//! modules.

use rayon::prelude::*;
use std::f32::consts::TAU;

use crate::advect::advect;
use crate::emitter::{emit, hash01};
use crate::forces::{apply_forces, curl, divergence, jacobi, subtract_gradient};
use crate::SynthOptions;

/// Physical constants of one run, in voxels and frames, derived from the options.
#[derive(Debug, Clone)]
pub(crate) struct Physics {
    pub(crate) dt: f32,
    /// Buoyancy per unit temperature (voxels / frame²).
    pub(crate) lift: f32,
    /// Weight per unit density (voxels / frame²).
    pub(crate) weight: f32,
    /// Vorticity confinement ε (voxels / frame).
    pub(crate) confinement: f32,
    /// Per-step decay factors (lifetimes in frames: 20 each).
    pub(crate) vel_decay: f32,
    pub(crate) rho_decay: f32,
    pub(crate) temp_decay: f32,
    /// Emitter: orbit centre, radius and height, sphere radius (voxels), emission rates per
    /// frame, upward push (voxels / frame), period (frames), starting angle, noise.
    pub(crate) centre: [f32; 2],
    pub(crate) orbit_radius: f32,
    pub(crate) height: f32,
    pub(crate) radius: f32,
    pub(crate) rho_rate: f32,
    pub(crate) temp_rate: f32,
    pub(crate) push: f32,
    pub(crate) period: usize,
    pub(crate) phase0: f32,
    pub(crate) noise: f32,
    pub(crate) noise_freq: f32,
    pub(crate) noise_rate: f32,
    pub(crate) wobble_rate: f32,
    pub(crate) seed: u64,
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
pub(crate) struct Solver {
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
    pub(crate) fn new(opts: &SynthOptions) -> Self {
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

    pub(crate) fn cells(&self) -> usize {
        self.n[0] * self.n[1] * self.n[2]
    }

    pub(crate) fn density_into(&self, out: &mut [f32]) {
        out.par_iter_mut()
            .zip(self.scal.par_iter())
            .for_each(|(o, s)| *o = s[0]);
    }

    pub(crate) fn advance_frame(&mut self) {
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
