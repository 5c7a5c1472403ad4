//! cloudloop-view: the GPU renderer and viewer of cloudloop packages (wgpu, WGSL).
//!
//! The runtime path the paper is about: the precomputed sun attenuation (eq. 3) turns the
//! per-sample shadow ray into one texture fetch, so a GPU ray marcher renders the endless cloud
//! in real time. Per output frame the player's quantized planes are uploaded as 3D textures
//! (R8Unorm, or R16Unorm where the adapter has `TEXTURE_FORMAT_16BIT_NORM`, else R16Float),
//! and a compute shader (`march.wgsl`) ray-marches them with the CPU preview renderer's lighting
//! model (`cloudloop-preview`'s `shading.rs`, term by term: the sun through the precomputed
//! attenuation with Wrenninge's multiple-scattering octaves and the two-lobe HG phase, the sky
//! term from the package's sky visibility S (a third 3D texture; S = 1 without the channel),
//! the sky gradient, exposure, the ACES fitted tone map, sRGB) and sampling convention (voxel centres at integer
//! index coordinates, density zero outside the grid through one voxel of zero padding,
//! attenuation clamped to the edge), hardware trilinear filtering, empty-space skipping
//! (a per-brick maximum built on the GPU each frame, the CPU renderer's 8³ bricks) and early ray
//! termination.
//!
//! With `--gpu-blend` ([`Frames::GpuBlend`]) each source frame is uploaded once and the two
//! frames of a crossfade stay resident; the shader blends density (eq. 2) and attenuation
//! (eq. 6 linear, or eq. 5 with `--blend exact`) and sky visibility (linear) with the weight w, so the CPU only decodes.
//!
//! Modules: [`gpu`] (adapter and device, the no-adapter error), [`params`] (the uniform block,
//! built from [`cloudloop_preview::RenderSettings`] and [`cloudloop_preview::Camera`]),
//! [`renderer`] (textures, passes, readback, timestamps), [`frames`] (CPU- or GPU-blended frame
//! stream), [`headless`] (offscreen rendering to PNGs), [`window`] (winit window, orbit camera).
//!
//! Dependencies: the player library (frames), the preview library (the settings and camera types
//! shared with the CPU renderer, and its renderer as the tests' reference), `cloudloop-cli`
//! (PNG output, error reporting); never the bake.
#![forbid(unsafe_code)]

pub mod frames;
pub mod gpu;
pub mod headless;
pub mod params;
pub mod renderer;
mod textures;
pub mod window;

pub use frames::{FrameTimes, Frames};
pub use gpu::{Gpu, GpuError};
pub use params::Params;
pub use renderer::Renderer;

use cloudloop_format::Metadata;
use cloudloop_preview::{Camera, Octaves, RenderSettings, ToneMap};

/// What the user chose on the command line about the view (the rest comes from the package).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewOptions {
    pub width: usize,
    pub height: usize,
    /// Camera-ray step in voxel lengths.
    pub step: f32,
    pub exposure: f32,
    /// The display transform (`--tone-map`).
    pub tone_map: ToneMap,
    /// The sky term σ_s·S·L_sky/2 (off: `--no-sky`).
    pub sky_light: bool,
    /// Wrenninge's multiple-scattering octaves (off: `--no-multiple-scattering`).
    pub multiple_scattering: bool,
    pub eye: Option<[f32; 3]>,
    pub target: Option<[f32; 3]>,
    pub fov: Option<f32>,
}

/// The camera and render settings for a package: `cloudloop-play render`'s defaults (the
/// package's sun direction and extinction, the preview renderer's optics, its 3/4 framing)
/// with the user's overrides, so both renderers show the same image.
pub fn view_for(meta: &Metadata, dims: [usize; 3], v: &ViewOptions) -> (Camera, RenderSettings) {
    let mut camera = Camera::framing(dims, meta.voxel_size);
    if let Some(e) = v.eye {
        camera.eye = e;
    }
    if let Some(t) = v.target {
        camera.target = t;
    }
    if let Some(f) = v.fov {
        camera.fov_y_deg = f;
    }
    let settings = RenderSettings {
        width: v.width,
        height: v.height,
        step: v.step,
        sun_direction: meta.sun_direction,
        extinction: meta.extinction,
        exposure: v.exposure,
        tone_map: v.tone_map,
        sky_light: v.sky_light,
        multiple_scattering: v.multiple_scattering.then(Octaves::default),
        ..RenderSettings::default()
    };
    (camera, settings)
}
