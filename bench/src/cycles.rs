//! The render section against a path tracer: one frame of the shipped steady sample and one
//! synthetic frame, written by the VDB writer (`cloudloop_vdbout`), rendered by Blender 3.4
//! Cycles (`vdbout/tools/cycles_frame.py`) and by ours with the sun's single scattering only,
//! plus the sky term, plus the multiple-scattering octaves; after one least-squares gain per
//! image, PSNR and SSIM of each of ours against Cycles, and the time per frame of each.
//!
//! Matched: the density (the same dense grid, Cycles reads the VDB), camera (eye, target, up,
//! vertical fov, mapped through the package's index-to-world transform), sun direction and
//! irradiance (Cycles' sun strength is irradiance; its angle 0.53°), a uniform sky that lights
//! the cloud but is not seen by the camera (black background in both), extinction
//! (`τ = K ρ t`, t in voxel lengths, so Cycles' density = K / voxel size), albedo (Principled
//! Volume colour, absorption colour black), one HG lobe of the same asymmetry, linear output
//! (EXR, Standard view transform) compared before any tone map.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use anyhow::{bail, Context};
use cloudloop_bake::ingest::{self, IngestOptions};
use cloudloop_bake::{attenuation, pipeline, skylight};
use cloudloop_preview::{
    self as preview, Camera, Lighting, Octaves, RenderScratch, RenderSettings, ToneMap,
    TwoLobePhase, Volume,
};

use crate::child;
use crate::limits::best_of;
use crate::report::{secs, Report};

/// Image side (pixels), Cycles samples per pixel, Cycles threads, Cycles volume bounces.
const SIDE: usize = 160;
const SAMPLES: u32 = 128;
const THREADS: usize = 2;
const BOUNCES: u32 = 64;
/// The comparison's lighting: sun irradiance, sky radiance, albedo, HG asymmetry.
const SUN: [f32; 3] = [6.0, 6.0, 6.0];
const SKY: [f32; 3] = [0.25, 0.35, 0.6];
const ALBEDO: f32 = 0.99;
const G: f32 = 0.5;
/// Sky directions of the baked sky visibility S (`cloudloop-bake --skylight N`).
const SKY_DIRECTIONS: usize = 16;

/// One frame to compare.
struct Case {
    name: String,
    density: Vec<f32>,
    dims: [usize; 3],
    voxel_size: [f64; 3],
    index_origin: [i32; 3],
    index_to_world: [[f64; 4]; 4],
    extinction: f32,
}

/// Our three renderings: (label, sky term, octaves).
const OURS: [(&str, bool, bool); 3] = [
    ("sun single scattering", false, false),
    ("+ sky", true, false),
    ("+ multiple scattering", true, true),
];

fn blender() -> Option<PathBuf> {
    crate::render::which("blender")
}

/// The Cycles comparison (skipped with a note where `blender` is absent).
pub fn compare(r: &mut Report, samples: Option<&Path>, tmp: &Path) -> anyhow::Result<()> {
    let Some(blender) = blender() else {
        r.row(
            "Cycles comparison",
            "skipped: blender is not installed (Debian package `blender`, 3.4)",
        );
        return Ok(());
    };
    let script = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../vdbout/tools/cycles_frame.py"
    ));
    r.note(format!(
        "Cycles 3.4 CPU, {SIDE}x{SIDE} px, {SAMPLES} samples/px, no denoising, {BOUNCES} volume bounces, \
         {THREADS} threads;\nours {SIDE}x{SIDE} px, step 0.5 voxel, {} threads. Sun irradiance {SUN:?}, \
         sky radiance {SKY:?},\nalbedo {ALBEDO}, one HG lobe g = {G}, black background, S from {SKY_DIRECTIONS} sky directions, f32 L and S. PSNR/SSIM on linear RGB \
         after a least-squares gain\non ours, both divided by the Cycles image's maximum (peak 1).",
        rayon::current_num_threads()
    ));
    let mut cases = Vec::new();
    if let Some(dir) = samples {
        let file = dir.join("mantaflow-steady").join("fluid_data_0090.vdb");
        if file.is_file() {
            let seq =
                ingest::load_sequence(std::slice::from_ref(&file), &IngestOptions::default())?;
            cases.push(Case {
                name: "mantaflow-steady/fluid_data_0090.vdb".into(),
                density: seq.frames[0].clone(),
                dims: seq.dims,
                voxel_size: seq.voxel_size,
                index_origin: seq.index_origin,
                index_to_world: cloudloop_format::meta::index_to_world(
                    seq.index_origin,
                    seq.voxel_size,
                    seq.translation,
                ),
                extinction: 1.5,
            });
        }
    }
    let side = 48;
    let frame = crate::synthetic::frames(side, 1)?.remove(0);
    cases.push(Case {
        name: format!("cloudloop_synth {side}^3 frame 0"),
        density: frame,
        dims: [side; 3],
        voxel_size: [1.0 / side as f64; 3],
        index_origin: [0; 3],
        index_to_world: cloudloop_format::meta::index_to_world(
            [0; 3],
            [1.0 / side as f64; 3],
            [0.0; 3],
        ),
        extinction: 0.5,
    });
    for (i, case) in cases.iter().enumerate() {
        one(r, &blender, &script, case, i, tmp)
            .with_context(|| format!("Cycles comparison on {}", case.name))?;
    }
    Ok(())
}

fn one(
    r: &mut Report,
    blender: &Path,
    script: &Path,
    case: &Case,
    index: usize,
    tmp: &Path,
) -> anyhow::Result<()> {
    let sun = pipeline::normalise_sun(pipeline::DEFAULT_SUN)?;
    let k = case.extinction;
    let mut l = vec![0f32; case.density.len()];
    attenuation::attenuation(&case.density, case.dims, sun, k, &mut l);
    let mut sky = vec![0f32; case.density.len()];
    skylight::sky_visibility(
        &case.density,
        case.dims,
        &skylight::sky_directions(SKY_DIRECTIONS),
        k,
        &mut sky,
        &mut skylight::SkyScratch::new(),
    );
    let vdb = tmp.join("cycles_frame.vdb");
    cloudloop_vdbout::write_vdb(
        &vdb,
        &cloudloop_vdbout::Frame {
            dims: case.dims,
            index_origin: case.index_origin,
            index_to_world: case.index_to_world,
            density: &case.density,
            transmittance: &l,
            sky_visibility: Some(&sky),
        },
        cloudloop_vdbout::VdbOptions::default(),
    )?;
    let cam = Camera::framing(case.dims, case.voxel_size);
    let m = case.index_to_world;
    let vs = case.voxel_size;
    // Our camera is in `index · voxel_size`; Blender's world is `M · (index, 1)`.
    let to_world = |p: [f32; 3], w: f64| -> [f64; 3] {
        let q = [0, 1, 2].map(|a| f64::from(p[a]) / vs[a]);
        [0, 1, 2].map(|i| m[i][0] * q[0] + m[i][1] * q[1] + m[i][2] * q[2] + m[i][3] * w)
    };
    let eye = to_world(cam.eye, 1.0);
    let target = to_world(cam.target, 1.0);
    let s = [0, 1, 2].map(|a| sun[a] * vs[a] as f32);
    let sun_world = to_world(s, 0.0);
    let out = tmp.join("cycles_frame.f32");
    let setup = serde_json::json!({
        "vdb": vdb, "out": out, "width": SIDE, "height": SIDE, "samples": SAMPLES,
        "threads": THREADS, "eye": eye, "target": target, "up": cam.up,
        "fov_y_deg": cam.fov_y_deg, "sun_direction": sun_world, "sun_irradiance": SUN,
        "sky_radiance": SKY, "density": f64::from(k) / vs[0], "albedo": [ALBEDO, ALBEDO, ALBEDO],
        "anisotropy": G, "bounces": BOUNCES,
    });
    let json = tmp.join("cycles_setup.json");
    std::fs::write(&json, serde_json::to_vec_pretty(&setup)?)
        .with_context(|| format!("writing {}", json.display()))?;
    let run = child::run_measured(
        Command::new(blender)
            .args(["-b", "--factory-startup", "--python"])
            .arg(script)
            .arg("--")
            .arg(&json),
    )?;
    let text = format!("{}{}", run.stdout, run.stderr);
    if !run.success {
        bail!("blender failed ({}):\n{}", run.exit, text.trim());
    }
    let t_cycles: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("render seconds: "))
        .and_then(|v| v.trim().parse().ok())
        .with_context(|| format!("no render time in blender's output:\n{text}"))?;
    let bytes = std::fs::read(&out).with_context(|| format!("reading {}", out.display()))?;
    if bytes.len() != SIDE * SIDE * 3 * 4 {
        bail!(
            "{}: {} bytes, expected {SIDE}x{SIDE} RGB f32",
            out.display(),
            bytes.len()
        );
    }
    let cycles: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    let peak = cycles.iter().copied().fold(0f32, f32::max).max(1e-12);
    let reference: Vec<f32> = cycles.iter().map(|v| v / peak).collect();
    r.row(
        &case.name,
        format!(
            "{}x{}x{} voxels, K = {k}, Cycles density {:.3} per world unit",
            case.dims[0],
            case.dims[1],
            case.dims[2],
            f64::from(k) / vs[0]
        ),
    );
    r.row(
        "  Cycles",
        format!(
            "{:>9}/frame (bpy render call, {THREADS} threads)",
            secs(t_cycles)
        ),
    );
    crate::render::save_sized(
        &format!("cycles_{index}_reference.png"),
        SIDE,
        &linear_png(&reference),
    );
    let vol = Volume {
        density: &case.density,
        dims: case.dims,
        voxel_size: vs,
        skylight: Some(&sky),
    };
    let mut scratch = RenderScratch::new();
    let mut img = vec![0f32; SIDE * SIDE * 3];
    let mut scores = Vec::new();
    for (label, sky, ms) in OURS {
        let settings = RenderSettings {
            width: SIDE,
            height: SIDE,
            step: 0.5,
            sun_direction: sun,
            sun_color: SUN,
            sky_top: [0.0; 3],
            sky_horizon: [0.0; 3],
            sky_radiance: SKY,
            sky_light: sky,
            extinction: k,
            albedo: ALBEDO,
            phase: TwoLobePhase {
                g_forward: G,
                ..TwoLobePhase::ISOTROPIC
            },
            multiple_scattering: ms.then(Octaves::default),
            exposure: 1.0,
            tone_map: ToneMap::Clamp,
        };
        let mut err = None;
        let t = best_of(3, Duration::from_millis(300), || {
            if let Err(e) =
                scratch.render_linear(vol, &cam, Lighting::Precomputed(&l), &settings, &mut img)
            {
                err = Some(e);
            }
        });
        if let Some(e) = err {
            bail!("rendering: {e}");
        }
        let gain = least_squares_gain(&img, &cycles);
        let ours: Vec<f32> = img.iter().map(|v| v * gain / peak).collect();
        let p = preview::psnr(&ours, &reference)?;
        let ss = preview::ssim(&ours, &reference, SIDE, SIDE, 3, 1.0)?;
        crate::render::save_sized(
            &format!("cycles_{index}_ours_{}.png", scores.len()),
            SIDE,
            &linear_png(&ours),
        );
        r.row(
            &format!("  ours, {label}"),
            format!(
                "PSNR {p:5.1} dB  SSIM {ss:.3}  gain {gain:.2}  {:>9}/frame  (Cycles / ours {:.0}x)",
                secs(t),
                t_cycles / t
            ),
        );
        scores.push((p, ss, t));
    }
    let closer = scores
        .windows(2)
        .all(|w| w[1].0 > w[0].0 && w[1].1 >= w[0].1);
    r.goal(
        &format!("{}: each term closer to Cycles", short(&case.name)),
        scores
            .iter()
            .map(|s| format!("{:.1} dB/{:.3}", s.0, s.1))
            .collect::<Vec<_>>()
            .join(" -> "),
        "PSNR up, SSIM not down",
        closer,
    );
    let slowest = scores.iter().map(|s| s.2).fold(0.0, f64::max);
    r.goal(
        &format!("{}: ours vs Cycles time per frame", short(&case.name)),
        format!("{:.0}x less", t_cycles / slowest),
        ">= 100x",
        t_cycles / slowest >= 100.0,
    );
    Ok(())
}

fn short(name: &str) -> &str {
    name.split('/').next().unwrap_or(name)
}

/// The gain `g` minimising `Σ (g·ours − reference)²`: `Σ ours·ref / Σ ours²` (1 if ours is 0).
fn least_squares_gain(ours: &[f32], reference: &[f32]) -> f32 {
    let (mut num, mut den) = (0f64, 0f64);
    for (&o, &c) in ours.iter().zip(reference) {
        num += f64::from(o) * f64::from(c);
        den += f64::from(o) * f64::from(o);
    }
    if den > 0.0 {
        (num / den) as f32
    } else {
        1.0
    }
}

/// Linear `[0, 1]` values to 8-bit sRGB for looking at them (`CLOUDLOOP_BENCH_IMAGES`).
fn linear_png(v: &[f32]) -> Vec<u8> {
    v.iter().map(|&x| preview::linear_to_srgb8(x)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gain_is_the_least_squares_fit() {
        let reference = [2.0f32, 4.0, 6.0];
        assert!((least_squares_gain(&[1.0, 2.0, 3.0], &reference) - 2.0).abs() < 1e-6);
        // Off by a different factor per value: the fit minimises the squared error.
        let g = least_squares_gain(&[1.0, 1.0], &[1.0, 3.0]);
        assert!((g - 2.0).abs() < 1e-6);
        assert_eq!(least_squares_gain(&[0.0, 0.0], &[1.0, 1.0]), 1.0);
    }
}
