//! cloudloop-format: the `.cloudloop` package (work in progress).
pub mod meta;
pub use meta::*;
