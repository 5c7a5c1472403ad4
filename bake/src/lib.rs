//! cloudloop-bake: the offline half of the pipeline.
//!
//! Stages, each a module named after what it computes, each testable alone on plain slices:
//! [`ingest`] (frames on disk → dense f32 volumes), [`distance`] (eq. 1), [`transition`]
//! (window cost, exp(-D'/σ), pruning, future cost, strongly connected component),
//! [`attenuation`] (eq. 3), [`skylight`] (sky visibility, eq. 3 summed over the sky),
//! [`quantize`], [`extinction`] (`--extinction auto`), and [`pipeline`] which runs them and writes the package.
//! Simulated test sequences are the `cloudloop-synth` crate's; command-line support is
//! `cloudloop-cli`'s, the package-shaping flags of both bake binaries are [`args`]; [`record`] is the canonical record of the options a package was baked
//! with. [`incremental`] runs the bake as a build step (the `--if-changed` up-to-date check) and
//! [`depfile`] writes the Make-format dependency file of `--depfile`.
#![forbid(unsafe_code)]

pub mod args;
pub mod attenuation;
pub mod depfile;
pub mod distance;
pub mod extinction;
pub mod incremental;
pub mod ingest;
pub mod pipeline;
pub mod quantize;
pub mod record;
pub mod skylight;
pub mod staged;
mod stages;
pub mod transition;

/// The examples of `bake/README.md`, compiled by `cargo test --doc` so that they stay true.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeExamples;
