//! One view of a package: the [`Camera`] and [`RenderSettings`] both renderers (this crate's
//! CPU renderer in `cloudloop-play render`, the GPU marcher of `cloudloop-gpu` in
//! `cloudloop-view`) build from a package's metadata and the user's choices, so the two show
//! the same image; and the notes both print about a package whose channels limit the image.

use std::fmt;
use std::path::Path;

use cloudloop_format::{ChannelKind, Metadata};

use crate::{Camera, Octaves, RenderSettings, ToneMap};

/// What the user chose about the view (the rest comes from the package): image size, step,
/// display and lighting switches, camera overrides. [`ViewOptions::default`] is the command
/// lines' defaults, from [`RenderSettings::default`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewOptions {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Camera-ray step in voxel lengths.
    pub step: f32,
    /// Multiplier before the tone map.
    pub exposure: f32,
    /// The display transform (`--tone-map`).
    pub tone_map: ToneMap,
    /// The sky term σ_s·S·L_sky/2 (off: `--no-sky`).
    pub sky_light: bool,
    /// Wrenninge's multiple-scattering octaves, [`Octaves::default`] (off:
    /// `--no-multiple-scattering`).
    pub multiple_scattering: bool,
    /// Camera position in world units (default: [`Camera::framing`]'s 3/4 view).
    pub eye: Option<[f32; 3]>,
    /// Point looked at, world units (default: the volume's centre).
    pub target: Option<[f32; 3]>,
    /// Vertical field of view in degrees (default: the framing's).
    pub fov: Option<f32>,
}

impl Default for ViewOptions {
    fn default() -> Self {
        let s = RenderSettings::default();
        ViewOptions {
            width: s.width,
            height: s.height,
            step: s.step,
            exposure: s.exposure,
            tone_map: s.tone_map,
            sky_light: s.sky_light,
            multiple_scattering: s.multiple_scattering.is_some(),
            eye: None,
            target: None,
            fov: None,
        }
    }
}

/// The camera and render settings of a package seen with `v`: the package's grid, voxel size,
/// sun direction and extinction, the preview renderer's optics ([`RenderSettings::default`])
/// and its 3/4 framing ([`Camera::framing`]), with the user's overrides. Both renderers render
/// exactly this.
pub fn view_for(meta: &Metadata, v: &ViewOptions) -> (Camera, RenderSettings) {
    let dims = meta.dims.map(|d| d as usize);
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

/// Something about a package that makes its image less than it could be, told to the user
/// before rendering ([`view_notes`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewNote {
    /// The octaves read an attenuation stored with this many bits (< 16): they band past
    /// τ ≈ 6.2.
    CoarseAttenuation { bits: u8 },
    /// The sky term is on but the package has no skylight channel: S = 1.
    NoSkylight,
}

/// The notes for rendering a package with `meta` under `settings`; `precomputed`: the sun's
/// attenuation comes from the package (not a light march).
pub fn view_notes(meta: &Metadata, settings: &RenderSettings, precomputed: bool) -> Vec<ViewNote> {
    let mut notes = Vec::new();
    if let Some(atten) = meta.channels.get(1) {
        if settings.multiple_scattering.is_some() && precomputed && atten.bits < 16 {
            notes.push(ViewNote::CoarseAttenuation { bits: atten.bits });
        }
    }
    if settings.sky_light && meta.channel_index(ChannelKind::Skylight).is_none() {
        notes.push(ViewNote::NoSkylight);
    }
    notes
}

impl ViewNote {
    /// The note as `program` prints it about `package`: `{program}: note: {package} ...`,
    /// the way out naming `verb` (`render`, `view`).
    pub fn message<'a>(
        self,
        program: &'a str,
        package: &'a Path,
        verb: &'a str,
    ) -> NoteMessage<'a> {
        NoteMessage {
            note: self,
            program,
            package,
            verb,
        }
    }
}

/// [`ViewNote::message`]: a note with its program, package and verb, for display.
#[derive(Debug, Clone, Copy)]
pub struct NoteMessage<'a> {
    note: ViewNote,
    program: &'a str,
    package: &'a Path,
    verb: &'a str,
}

impl fmt::Display for NoteMessage<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (program, package, verb) = (self.program, self.package.display(), self.verb);
        match self.note {
            ViewNote::CoarseAttenuation { bits } => write!(
                f,
                "{program}: note: {package} stores {bits}-bit attenuation: the \
                 multiple-scattering octaves band where the optical depth toward the sun \
                 exceeds 6.2; bake with --attenuation-bits 16 (or {verb} with \
                 --no-multiple-scattering)"
            ),
            ViewNote::NoSkylight => write!(
                f,
                "{program}: note: {package} has no skylight channel: the sky term lights every \
                 voxel unshadowed (S = 1); bake with --skylight N (or {verb} with --no-sky)"
            ),
        }
    }
}
