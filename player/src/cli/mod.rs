//! Subcommands of `cloudloop-play`.

pub mod export;
pub mod frames;
pub mod inspect;
pub mod render;
pub mod stream;
