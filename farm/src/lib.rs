//! cloudloop-farm: the bake split into tasks a scheduler runs anywhere, with shared storage
//! between them (docs/FARM.md). `plan` writes `DIR/plan.json` (inputs and their hashes, the
//! bake options, the frame blocks, the stages); stage 1 ([`task`]) ingests one block of frames
//! per task; stage 2 computes each task's share of the distance tiles and encodes its block;
//! [`link`] assembles D, builds the transitions and writes the package, byte-identical to a
//! one-shot `cloudloop-bake`. The stages are the bake library's: the scan, `distance_block`
//! under one `DistancePlan`, `FrameEncoder`, the transitions and the format's writer.
#![forbid(unsafe_code)]

pub mod artifact;
pub mod link;
pub mod plan;
pub mod task;

use std::path::PathBuf;

use cloudloop_bake::pipeline::BakeError;

/// Farm failures; each message names the file and the problem.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FarmError {
    #[error(transparent)]
    Bake(#[from] BakeError),
    #[error(transparent)]
    Artifact(#[from] artifact::ArtifactError),
    #[error(transparent)]
    Format(#[from] cloudloop_format::Error),
    #[error("{0}")]
    Options(String),
    #[error("{0}")]
    Plan(String),
    /// `link` found task outputs missing, stale or damaged (one line each).
    #[error("cannot link, some task outputs are not usable:\n{0}")]
    Incomplete(String),
    #[error("{}: {action}: {source}", path.display())]
    Io {
        path: PathBuf,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
}

impl From<cloudloop_bake::ingest::IngestError> for FarmError {
    fn from(e: cloudloop_bake::ingest::IngestError) -> Self {
        FarmError::Bake(e.into())
    }
}

impl From<cloudloop_bake::transition::TransitionError> for FarmError {
    fn from(e: cloudloop_bake::transition::TransitionError) -> Self {
        FarmError::Bake(e.into())
    }
}
