//! cloudloop-gpu: the GPU renderer library of cloudloop packages (wgpu, WGSL), for any front
//! end — `cloudloop-view` (a window and headless PNGs), a web page, an engine plug-in.
//!
//! The runtime path the paper is about: the precomputed sun attenuation (eq. 3) turns the
//! per-sample shadow ray into one texture fetch, so a GPU ray marcher renders the endless cloud
//! in real time. Per output frame the player's quantized planes are uploaded as 3D textures
//! (R8Unorm, or R16Unorm where the adapter has `TEXTURE_FORMAT_16BIT_NORM`, else R16Float),
//! and a compute shader (`march.wgsl`) ray-marches them with the CPU preview renderer's lighting
//! model (`cloudloop-preview`'s `shading.rs`, term by term: the sun through the precomputed
//! attenuation with Wrenninge's multiple-scattering octaves and the two-lobe HG phase, the sky
//! term from the package's sky visibility S (S = 1 without the channel), the sky gradient,
//! exposure, the ACES fitted tone map, sRGB) and sampling convention (voxel centres at integer
//! index coordinates, density zero outside the grid through one voxel of zero padding, the
//! other channels clamped to the edge), hardware trilinear filtering, empty-space skipping (a
//! per-brick maximum built on the GPU each frame, the CPU renderer's 8³ bricks) and early ray
//! termination. The camera and settings of a package are `cloudloop_preview::view_for`'s, the
//! CPU renderer's own, so both show the same image.
//!
//! With [`Frames::GpuBlend`] each source frame is uploaded once and the two frames of a
//! crossfade stay resident; the shader blends density (eq. 2), attenuation (eq. 6 linear, or
//! eq. 5 exact) and sky visibility (linear) with the weight w, so the CPU only decodes.
//!
//! ```no_run
//! use std::path::Path;
//! use cloudloop_gpu::{Frames, Gpu, Params, Renderer};
//! use cloudloop_player::{BlendMode, PlayerOptions};
//! use cloudloop_preview::{view_for, ViewOptions};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut frames = Frames::open(Path::new("clouds.cloudloop"), PlayerOptions::default(), false)?;
//! let meta = frames.package().meta().clone();
//! let (camera, settings) = view_for(&meta, &ViewOptions::default());
//! let params = Params::new(frames.dims(), meta.voxel_size, &camera, &settings, BlendMode::Linear)?;
//! let gpu = Gpu::headless()?;
//! let mut renderer = Renderer::new(&gpu, frames.dims(), frames.channels(), params)?;
//! let mut rgb = Vec::new();
//! for _ in 0..10 {
//!     let (_spec, w, _times) = frames.next(&gpu, &mut renderer)?;
//!     renderer.render(&gpu, w, true);
//!     renderer.read_rgb(&gpu, &mut rgb)?; // or draw renderer.image() with a Blit
//! }
//! # Ok(())
//! # }
//! ```
//!
//! Modules: [`device`] (adapter and device, the no-adapter error), [`params`] (the uniform
//! block, built from [`cloudloop_preview::RenderSettings`] and [`cloudloop_preview::Camera`]),
//! [`textures`] (the table of volume channels, [`CHANNELS`], and their textures), [`renderer`]
//! (textures, passes, readback, timestamps), [`frames`] (CPU- or GPU-blended frame stream),
//! [`blit`] (the image onto a render target: a window's surface, a canvas).
//!
//! Dependencies: the lean player library (frames), the preview library without its `cli`
//! feature (the view: settings and camera shared with the CPU renderer), wgpu; no window
//! system, no command line, no image files, never the bake (tidy rules). The front ends add
//! those: `viewer/` (`cloudloop-view`).
#![forbid(unsafe_code)]

pub mod blit;
pub mod device;
pub mod frames;
pub mod params;
pub mod renderer;
pub mod textures;

pub use blit::Blit;
pub use device::{Gpu, GpuError};
pub use frames::{FrameError, FrameTimes, Frames};
pub use params::Params;
pub use renderer::Renderer;
pub use textures::{frame_planes, package_channels, PerChannel, VolumeChannel, CHANNELS};
