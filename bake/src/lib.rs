//! cloudloop-bake: the offline half of the pipeline.
//!
//! Stages, each a module named after what it computes, each testable alone on plain slices:
//! [`ingest`] (frames on disk → dense f32 volumes), [`distance`] (eq. 1), [`transition`]
//! (window cost, exp(-D'/σ), pruning, future cost, strongly connected component),
//! [`attenuation`] (eq. 3), [`quantize`], and [`pipeline`] which runs them and writes the package;
//! [`record`] is the canonical record of the options a package was baked with.
//! [`synth`] generates deterministic simulated sequences for tests and benchmarks.
#![forbid(unsafe_code)]

pub mod attenuation;
pub mod distance;
pub mod ingest;
pub mod pipeline;
pub mod quantize;
pub mod record;
pub mod synth;
pub mod transition;
