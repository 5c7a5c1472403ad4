//! cloudloop-preview: the preview renderer of a density volume lit by the sun (single and
//! multiple scattering) and the sky, from the package's precomputed channels.
//!
//! Everything works on plain slices; the grid conventions (index space, trilinear sampling, the
//! support box, ray–box clipping) are those of [`cloudloop_format::grid`], used here. The volume is a dense `f32` grid, x fastest
//! (`idx = x + nx * (y + ny * z)`), z up. Inside the renderer all marching happens in
//! **index space**: voxel `(x, y, z)` has its centre at `(x, y, z)`, density is trilinear
//! between centres and 0 outside the grid, so its support is the box `[-1, n]` per axis.
//! Step lengths, the extinction coefficient `K` and the sun direction are in index units, the
//! same convention as the bake's attenuation (`tau(p) = K ∫ rho(p + t s) dt`, `t` in voxel
//! lengths). The [`Camera`] lives in world units, `world = index * voxel_size`, so anisotropic
//! voxels show the box with its true proportions.
//!
//! Along each camera ray, for samples `t_k = t0 + (k + 1/2) Δ` (Δ = [`RenderSettings::step`]):
//!
//! ```text
//! σ = K ρ(p),  a = 1 - exp(-σ Δ)
//! C += T · a · albedo · in_scattered(L(p), S(p))       (shading::SampleShading)
//! T *= 1 - a                          (stop when T < 1e-3)
//! C += T · sky(d)                     (at the end of the ray)
//! in_scattered = E_sun Σ_{i<k} b^i p(θ, c^i g) L^{a^i}  +  L_sky S / 2
//! ```
//!
//! `a` is the exact in-segment extinction, so for small `σΔ` the in-scattered term is
//! `in_scattered · albedo · K ρ · T · Δ`. The terms (sun with Wrenninge's multiple-scattering
//! octaves, two-lobe HG phase; sky light through the baked sky visibility `S`) are documented
//! in [`shading`]; the 8-bit image is `srgb(tone_map(exposure · C))` with the ACES fitted
//! curve by default ([`image::aces_fitted`]). `L(p)` is the sun's attenuation
//! `exp(-tau(p))`: trilinear from a precomputed per-voxel field ([`Lighting::Precomputed`],
//! clamped to the edge voxels outside the grid), or marched toward the sun at every sample
//! ([`Lighting::Raymarch`], the baseline "without precomputation").
//!
//! Speed: rows in parallel (rayon), empty-space skipping with a per-brick (8³) maximum of
//! the density ([`BrickMap`], rebuilt per frame into reused storage), early ray termination,
//! no allocation per ray.
//!
//! Modules: [`camera`] (the pinhole camera and the default framing), [`settings`] (image size,
//! optical parameters, lighting, the volume), [`view`] (the camera and settings of a package,
//! [`view_for`], the one view both renderers show, and the notes about its channels),
//! [`shading`] (the lighting model of one sample, term by term), [`bricks`] (empty-space
//! skipping), [`march`] (the camera and light marches, [`RenderScratch`]), [`image`] (tone map,
//! sRGB encoding, PSNR, SSIM); with the `cli` feature, `cli` (the view's command-line flags,
//! shared by `cloudloop-play render` and `cloudloop-view`). Image *files* (PNG, GIF) are
//! written by the binaries through `cloudloop-cli`.
//!
//! The crate depends on `cloudloop-format` (grid geometry, package metadata), `glam`, `rayon`
//! and `thiserror` (the `cli` feature adds clap and `cloudloop-cli`): no bake, no player, no
//! image encoder.
#![forbid(unsafe_code)]

pub mod bricks;
pub mod camera;
#[cfg(feature = "cli")]
pub mod cli;
pub mod image;
pub mod march;
pub mod settings;
pub mod shading;
pub mod view;

pub use bricks::{BrickMap, BRICK};
pub use camera::{Camera, RayBasis};
pub use image::{aces_fitted, display_to_srgb8, linear_to_srgb8, psnr, ssim, PsnrSample};
pub use march::{render, render_linear, RenderScratch, MIN_TRANSMITTANCE};
pub use settings::{
    check_image_size, Lighting, Octaves, RenderSettings, ToneMap, TwoLobePhase, Volume,
    MAX_IMAGE_SIDE,
};
pub use shading::{phase_hg, phase_two_lobe, SampleShading, MAX_OCTAVES};
pub use view::{view_for, view_notes, ViewNote, ViewOptions};

/// Errors of the renderer and of [`psnr`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RenderError {
    /// A buffer has the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    BufferSize {
        /// Which buffer.
        what: &'static str,
        /// The length it must have.
        expected: usize,
        /// The length it has.
        got: usize,
    },
    /// A setting is out of range.
    #[error("invalid render settings: {0}")]
    InvalidSettings(String),
    /// The camera is degenerate.
    #[error("invalid camera: {0}")]
    InvalidCamera(String),
}
