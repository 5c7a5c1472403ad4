//! The CPU's best vector unit at run time, with results that do not depend on it.
//!
//! cloudloop's binaries are built for the portable baseline of their target (x86-64: SSE2), so
//! they run on any machine. The hot kernels (eq. 1 distances, the eq. 3 attenuation sweep and its
//! `exp`, quantization, the player's blends) are written once, as plain loops over fixed lane
//! structures, and [`dispatch`] compiles and runs each of them for the ISA chosen at run time:
//!
//! * [`Isa::Baseline`] — the target's baseline (`sse2` on x86-64, the only path elsewhere);
//! * [`Isa::Avx2`] — AVX2 + FMA (x86-64-v3);
//! * [`Isa::Avx512`] — AVX-512 F/BW/DQ/VL (+ AVX2, FMA).
//!
//! A kernel implements [`Kernel`] with an `#[inline(always)]` `run`; [`dispatch`] calls it from a
//! `#[target_feature]` function per ISA, so LLVM inlines the body there and vectorises it for
//! that ISA (the technique of the `pulp` crate; `multiversion` does the same per function, but has
//! no way to force a path, which the bit-identity tests and the benchmark need). The `unsafe` of
//! this crate is those calls, in [`run_on`]: calling a `#[target_feature]` function is
//! sound only on a CPU that has the features, which [`Isa::is_available`] checks at run time;
//! and [`prefetch`], a cache hint of the baseline ISA.
//!
//! # Bit-identical on every path
//!
//! Every path executes the same IEEE operations in the same order; only the register width
//! differs. That holds because Rust never contracts `a * b + c` into an FMA (LLVM gets no
//! `contract` flag), never reassociates floating-point sums (no fast-math), and the kernels fix
//! their lane structure in the source (e.g. eq. 1 sums into 32 independent f32 lanes, which SSE2
//! holds as 8 registers of 4, AVX2 as 4 of 8 and AVX-512 as 2 of 16, then reduces the lanes in
//! one fixed sequential order). Float→int casts saturate the same way on every path, and libm
//! calls are the same function. The tests force each available path on the same input and
//! compare bytes (this crate's tests, the kernels' tests in `cloudloop-bake` and
//! `cloudloop-player`, and `tests/tests/isa.rs` end to end).
//!
//! # Choosing and forcing a path
//!
//! By default the best available ISA runs. `CLOUDLOOP_ISA=baseline|sse2|avx2|avx512` (read once
//! per process, [`from_env`]) forces one; the binaries check it before any work ([`from_env`]
//! gives the error a user sees: an unknown name, or a path this CPU lacks). [`with_isa`] forces
//! a path for a scope inside one process (tests, benchmark).
#![deny(unsafe_code)]

use std::fmt;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Mutex, OnceLock};

/// The environment variable that forces a path.
pub const ENV: &str = "CLOUDLOOP_ISA";

/// A vector instruction set a kernel can be compiled for. Ordered from least to most capable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Isa {
    /// The target's baseline: SSE2 on x86-64 (what the binaries are compiled for).
    Baseline,
    /// x86-64 AVX2 and FMA.
    Avx2,
    /// x86-64 AVX-512 F, BW, DQ, VL (and AVX2, FMA).
    Avx512,
}

impl Isa {
    /// Every ISA, least capable first.
    pub const ALL: [Isa; 3] = [Isa::Baseline, Isa::Avx2, Isa::Avx512];

    /// The name `CLOUDLOOP_ISA` takes: `sse2` (the x86-64 baseline; `baseline` elsewhere),
    /// `avx2`, `avx512`.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Baseline if cfg!(target_arch = "x86_64") => "sse2",
            Isa::Baseline => "baseline",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }

    /// Parses a name of [`Isa::name`]; `baseline` is accepted on every target.
    pub fn parse(name: &str) -> Option<Isa> {
        match name.trim().to_ascii_lowercase().as_str() {
            "baseline" => Some(Isa::Baseline),
            "sse2" if cfg!(target_arch = "x86_64") => Some(Isa::Baseline),
            "avx2" => Some(Isa::Avx2),
            "avx512" => Some(Isa::Avx512),
            _ => None,
        }
    }

    /// Whether this CPU can run the path (detected at run time).
    pub fn is_available(self) -> bool {
        match self {
            Isa::Baseline => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => {
                Isa::Avx2.is_available()
                    && std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512bw")
                    && std::arch::is_x86_feature_detected!("avx512dq")
                    && std::arch::is_x86_feature_detected!("avx512vl")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The paths this CPU can run, least capable first.
    pub fn available() -> Vec<Isa> {
        Isa::ALL.into_iter().filter(|i| i.is_available()).collect()
    }

    /// The most capable path this CPU can run.
    pub fn best() -> Isa {
        Isa::available().pop().unwrap_or(Isa::Baseline)
    }

    fn code(self) -> u8 {
        self as u8 + 1
    }

    fn from_code(code: u8) -> Option<Isa> {
        Isa::ALL.get(usize::from(code).checked_sub(1)?).copied()
    }
}

impl fmt::Display for Isa {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why `CLOUDLOOP_ISA` cannot be honoured.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum IsaError {
    /// Not a name of [`Isa::name`].
    Unknown(String),
    /// A path this CPU lacks.
    Unavailable(Isa),
}

impl fmt::Display for IsaError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names: Vec<&str> = Isa::ALL.iter().map(|i| i.name()).collect();
        match self {
            IsaError::Unknown(s) => write!(
                f,
                "{ENV}={s:?} is not an instruction set (use {}, or unset it for the best)",
                names.join(", ")
            ),
            IsaError::Unavailable(isa) => {
                let have: Vec<&str> = Isa::available().iter().map(|i| i.name()).collect();
                write!(
                    f,
                    "{ENV}={isa}: this CPU has no {isa} (it has {})",
                    have.join(", ")
                )
            }
        }
    }
}

impl std::error::Error for IsaError {}

/// The path `CLOUDLOOP_ISA` asks for (read now, not cached): unset or empty gives [`Isa::best`].
pub fn from_env() -> Result<Isa, IsaError> {
    match std::env::var(ENV) {
        Ok(s) if !s.trim().is_empty() => parse_request(&s),
        _ => Ok(Isa::best()),
    }
}

fn parse_request(s: &str) -> Result<Isa, IsaError> {
    let isa = Isa::parse(s).ok_or_else(|| IsaError::Unknown(s.to_string()))?;
    if isa.is_available() {
        Ok(isa)
    } else {
        Err(IsaError::Unavailable(isa))
    }
}

/// 0: no [`with_isa`] scope; otherwise the forced path's code.
static OVERRIDE: AtomicU8 = AtomicU8::new(0);
/// Serialises [`with_isa`] scopes (tests run in parallel threads).
static SCOPE: Mutex<()> = Mutex::new(());

/// The path [`dispatch`] runs now: the innermost [`with_isa`] scope's, else [`from_env`]'s,
/// read once per process.
///
/// # Panics
/// When `CLOUDLOOP_ISA` is invalid or names a path this CPU lacks. The binaries call
/// [`from_env`] first and report that as an error; a library caller that sets the variable
/// must set it right.
pub fn active() -> Isa {
    if let Some(isa) = Isa::from_code(OVERRIDE.load(Ordering::Relaxed)) {
        return isa;
    }
    static CHOSEN: OnceLock<Isa> = OnceLock::new();
    *CHOSEN.get_or_init(|| from_env().unwrap_or_else(|e| panic!("{e}")))
}

/// Runs `f` with every [`dispatch`] in the process (all threads, so rayon's too) on `isa`.
/// Scopes are serialised by a global lock, so they must not nest (a nested call deadlocks);
/// kernels dispatched meanwhile by code outside the scope run on `isa` as well, which changes no
/// result (that is the point of this crate).
///
/// # Panics
/// When this CPU cannot run `isa`.
pub fn with_isa<R>(isa: Isa, f: impl FnOnce() -> R) -> R {
    assert!(isa.is_available(), "with_isa: this CPU has no {isa}");
    let _lock = SCOPE.lock().unwrap_or_else(|p| p.into_inner());
    struct Restore(u8);
    impl Drop for Restore {
        fn drop(&mut self) {
            OVERRIDE.store(self.0, Ordering::Relaxed);
        }
    }
    let _restore = Restore(OVERRIDE.swap(isa.code(), Ordering::Relaxed));
    f()
}

/// A kernel body [`dispatch`] compiles per ISA. `run` must be `#[inline(always)]`, and so must
/// every function of the crate it calls in its hot loop: a call that is not inlined runs the
/// baseline code.
pub trait Kernel {
    type Output;
    fn run(self) -> Self::Output;
}

/// Runs `kernel` on the [`active`] path.
#[inline]
pub fn dispatch<K: Kernel>(kernel: K) -> K::Output {
    run_on(active(), kernel)
}

/// Runs `kernel` compiled for `isa`.
///
/// # Panics
/// When this CPU cannot run `isa` (checked here, before the unchecked call).
#[inline]
#[allow(unsafe_code)]
pub fn run_on<K: Kernel>(isa: Isa, kernel: K) -> K::Output {
    match isa {
        Isa::Baseline => kernel.run(),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => {
            assert!(isa.is_available(), "run_on: this CPU has no {isa}");
            // SAFETY: the CPU has AVX2 and FMA (checked above).
            unsafe { x86::avx2(kernel) }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            assert!(isa.is_available(), "run_on: this CPU has no {isa}");
            // SAFETY: the CPU has AVX-512 F/BW/DQ/VL, AVX2 and FMA (checked above).
            unsafe { x86::avx512(kernel) }
        }
        #[cfg(not(target_arch = "x86_64"))]
        other => panic!("run_on: this CPU has no {other}"),
    }
}

/// Hints the CPU to bring the cache line holding `value` toward its caches (x86-64:
/// `prefetcht0`; elsewhere nothing). A hint only: it never faults, changes no value and costs one
/// load slot, so a kernel may use it on any element of a slice it holds.
#[inline(always)]
#[allow(unsafe_code)]
pub fn prefetch<T>(value: &T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE is part of the x86-64 baseline, and a prefetch reads no memory architecturally
    // (it cannot fault); the pointer comes from a reference in any case.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
            (value as *const T).cast(),
        );
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = value;
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::Kernel;

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn avx2<K: Kernel>(kernel: K) -> K::Output {
        kernel.run()
    }

    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,fma")]
    pub(super) fn avx512<K: Kernel>(kernel: K) -> K::Output {
        kernel.run()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_errors_say_what_is_wrong() {
        for isa in Isa::ALL {
            assert_eq!(Isa::parse(isa.name()), Some(isa));
        }
        assert_eq!(Isa::parse("baseline"), Some(Isa::Baseline));
        assert_eq!(Isa::parse(" AVX2 "), Some(Isa::Avx2));
        assert_eq!(Isa::parse("avx"), None);
        let e = parse_request("neon9").unwrap_err();
        assert!(e
            .to_string()
            .contains("\"neon9\" is not an instruction set"));
        for isa in Isa::ALL {
            match parse_request(isa.name()) {
                Ok(got) => assert!(got == isa && isa.is_available()),
                Err(e) => {
                    assert!(!isa.is_available());
                    assert!(e.to_string().contains("this CPU has no"), "{e}");
                }
            }
        }
        assert!(Isa::Baseline.is_available());
        assert!(Isa::available().contains(&Isa::best()));
    }

    /// Same arithmetic on every path, including a product and sum that an FMA would change.
    struct Mix<'a>(&'a [f32], &'a mut [f32]);
    impl Kernel for Mix<'_> {
        type Output = f32;
        #[inline(always)]
        fn run(self) -> f32 {
            let mut lanes = [0.0f32; 16];
            for (c, (o, &x)) in self.1.iter_mut().zip(self.0).enumerate() {
                *o = x * 1.1 + 0.3 * x;
                lanes[c % 16] += x * x;
            }
            lanes.iter().sum()
        }
    }

    #[test]
    fn every_path_gives_the_same_bits_and_the_scope_forces_it() {
        let x: Vec<f32> = (0..10_000).map(|i| (i as f32 * 0.37).sin() * 3.0).collect();
        let run = |isa| {
            let mut o = vec![0.0f32; x.len()];
            let s = with_isa(isa, || {
                assert_eq!(active(), isa);
                dispatch(Mix(&x, &mut o))
            });
            (
                s.to_bits(),
                o.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            )
        };
        let want = run(Isa::Baseline);
        for isa in Isa::available() {
            assert_eq!(run(isa), want, "{isa}");
        }
        // Outside a scope the process-wide choice is back.
        assert_eq!(OVERRIDE.load(Ordering::Relaxed), 0);
    }
}
