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

//!
//! Modules: `solver` (the state and one step: the order of the passes), `emitter` (the
//! orbiting, noisy source), `forces` (curl, buoyancy, vorticity confinement, the pressure
//! projection), `advect` (semi-Lagrangian transport).

mod advect;
mod emitter;
mod forces;
mod solver;

use solver::Solver;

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
