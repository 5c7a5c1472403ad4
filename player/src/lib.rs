//! cloudloop-player: the runtime half of cloudloop (Eguchi, Dobashi & Yamamoto, "Fast Rendering
//! of Dynamic Clouds by Using Video Texture").
//!
//! A baked `.cloudloop` package holds n quantized density frames, their sun attenuation
//! L = exp(-τ) (eq. 3), and a table of random leaps. The player turns it into an endless,
//! seeded, reproducible stream:
//!
//! * [`Schedule`] — the pure walk: which source frames each output frame shows, with the
//!   crossfade of eq. 2 around every leap (see [`schedule`] for the binding semantics and the
//!   stable random stream).
//! * [`Player`] — frames as quantized planes: zero-copy from the memory map for raw packages,
//!   parallel chunk decode into reusable buffers for zstd, crossfades blended in place
//!   ([`blend`]: eq. 2 for density, eq. 6 read linearly or eq. 5 exactly for attenuation). No
//!   allocation per frame in steady state.
//! * [`find_loop`] — a seamless loop of a requested length: the cheapest closed walk through
//!   the decision graph (worst leap first, then the total), played forever by
//!   [`Loop::schedule`] and [`Player::with_schedule`] ([`loops`]).
//! * [`Prefetcher`] — the player on its own thread, frames handed over through a bounded channel
//!   with buffer recycling.
//!
//! ```no_run
//! use cloudloop_player::{Player, PlayerOptions};
//! let mut p = Player::open_with("clouds.cloudloop", PlayerOptions { seed: 7, ..Default::default() })?;
//! let mut density = vec![0f32; p.dims().iter().product()];
//! for _ in 0..100 {
//!     let f = p.next_frame()?;
//!     f.density_f32(&mut density)?;
//!     // upload f.attenuation (quantized) or density to the renderer ...
//! }
//! # Ok::<(), cloudloop_player::PlayerError>(())
//! ```
#![forbid(unsafe_code)]

pub mod blend;
pub mod error;
pub mod loops;
pub mod player;
pub mod prefetch;
pub mod schedule;

pub use blend::BlendMode;
pub use cloudloop_format::{ChannelInfo, Package, ReadMode};
pub use error::PlayerError;
pub use loops::{find_loop, find_loop_in, Loop, LoopError, LoopLeap, LoopReport};
pub use player::{FrameView, Player, PlayerOptions, PlayerStats, SourcePlane};
pub use prefetch::{OwnedFrame, Prefetcher};
pub use schedule::{Decision, FrameSpec, Schedule, ScheduleError};
