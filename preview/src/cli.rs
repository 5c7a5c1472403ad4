//! The view's command-line flags (feature `cli`), one definition for `cloudloop-play render`
//! and `cloudloop-view`: flattened into both commands, they fill a [`ViewOptions`].

use cloudloop_cli::parse_vec3;

use crate::{ToneMap, ViewOptions};

/// `--tone-map`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ToneMapArg {
    /// Narkowicz's ACES filmic fit (soft shoulder).
    Aces,
    /// Clamp to [0, 1].
    Clamp,
}

impl From<ToneMapArg> for ToneMap {
    fn from(a: ToneMapArg) -> ToneMap {
        match a {
            ToneMapArg::Aces => ToneMap::AcesFitted,
            ToneMapArg::Clamp => ToneMap::Clamp,
        }
    }
}

/// The camera, step, display and lighting flags of a view (`#[command(flatten)]`); the image
/// size is the command's own (its default differs).
#[derive(Debug, Clone, clap::Args)]
pub struct ViewArgs {
    /// Camera-ray step in voxel lengths.
    #[arg(long, default_value_t = ViewOptions::default().step)]
    pub step: f32,
    /// Camera position in world units (default: a 3/4 view framing the volume).
    #[arg(long, value_parser = parse_vec3::<f32>, allow_hyphen_values = true)]
    pub eye: Option<[f32; 3]>,
    /// Point the camera looks at, world units (default: the volume's centre).
    #[arg(long, value_parser = parse_vec3::<f32>, allow_hyphen_values = true)]
    pub target: Option<[f32; 3]>,
    /// Vertical field of view in degrees.
    #[arg(long)]
    pub fov: Option<f32>,
    /// Exposure multiplier before the tone map and sRGB encoding.
    #[arg(long, default_value_t = ViewOptions::default().exposure)]
    pub exposure: f32,
    /// Display transform of the exposed linear image.
    #[arg(long, value_enum, default_value_t = ToneMapArg::Aces)]
    pub tone_map: ToneMapArg,
    /// Leave out the sky term σ_s·S·L_sky/2 (sun light only).
    #[arg(long)]
    pub no_sky: bool,
    /// Leave out the multiple-scattering octaves (single scattering of sunlight only).
    #[arg(long)]
    pub no_multiple_scattering: bool,
}

impl ViewArgs {
    /// The view of a `width`×`height` image.
    pub fn options(&self, (width, height): (usize, usize)) -> ViewOptions {
        ViewOptions {
            width,
            height,
            step: self.step,
            exposure: self.exposure,
            tone_map: self.tone_map.into(),
            sky_light: !self.no_sky,
            multiple_scattering: !self.no_multiple_scattering,
            eye: self.eye,
            target: self.target,
            fov: self.fov,
        }
    }
}
