//! The render section: the preview renderer with precomputed attenuation vs the per-sample
//! light march (same image, PSNR between them), and the same frame through OpenVDB's
//! `vdb_render` when it is installed.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use anyhow::{bail, Context};
use cloudloop_bake::ingest::{self, IngestOptions};
use cloudloop_bake::{attenuation, pipeline};
use cloudloop_player::{Player, PlayerOptions};
use cloudloop_preview::{
    self as render, display_to_srgb8, view_for, Camera, Lighting, RenderScratch, RenderSettings,
    ToneMap, TwoLobePhase, ViewOptions, Volume,
};

use crate::child;
use crate::limits::{best_of, time};
use crate::report::{secs, Report};

const SIZE: usize = 256;
/// Light-march step of the baseline (voxel lengths), as the bake's reference ray march.
const MARCH_STEP: f32 = 0.5;

/// Where `CLOUDLOOP_BENCH_IMAGES` says to save the rendered images (for looking at them).
fn image_dir() -> Option<PathBuf> {
    std::env::var_os("CLOUDLOOP_BENCH_IMAGES").map(PathBuf::from)
}

fn save(name: &str, rgb8: &[u8]) {
    save_sized(name, SIZE, rgb8);
}

/// Saves a `side`² image where `CLOUDLOOP_BENCH_IMAGES` says (nothing when it is unset).
pub(crate) fn save_sized(name: &str, side: usize, rgb8: &[u8]) {
    if let Some(dir) = image_dir() {
        let _ = std::fs::create_dir_all(&dir);
        let _ = cloudloop_cli::image::write_png(dir.join(name), side, side, rgb8);
    }
}

/// What `cloudloop-play render` shows: exposure, tone map, sRGB.
fn srgb(linear: &[f32], s: &RenderSettings) -> Vec<u8> {
    linear
        .iter()
        .map(|&v| display_to_srgb8(v * s.exposure, s.tone_map))
        .collect()
}

/// Linear values to 8-bit without a transfer curve (how vdb_render writes its PPM).
fn linear8(linear: &[f32]) -> Vec<u8> {
    linear
        .iter()
        .map(|&v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8)
        .collect()
}

/// Precomputed vs ray-marched lighting on one plain frame of the workload package.
pub fn workload(r: &mut Report, pkg: &Path, full: bool) -> anyhow::Result<()> {
    let mut p = Player::open_with(
        pkg,
        PlayerOptions {
            seed: 7,
            ..PlayerOptions::default()
        },
    )?;
    let dims = p.dims();
    let nv: usize = dims.iter().product();
    let meta = p.package().meta().clone();
    let (mut density, mut l) = (vec![0f32; nv], vec![0f32; nv]);
    let att_info = p.channels()[1];
    let mut source = None;
    let mut att_bytes = Vec::new();
    for _ in 0..1000 {
        let f = p.next_frame()?;
        if f.spec.b.is_none() && f.spec.a >= 5 {
            f.density_f32(&mut density)?;
            att_bytes = f.attenuation.to_vec();
            source = Some(f.spec.a);
            break;
        }
    }
    let Some(source) = source else {
        bail!("no plain frame in 1000 frames of {}", pkg.display());
    };
    // The renderer takes f32 L: dequantizing the 8-bit plane is part of a frame's cost.
    let t_dq = best_of(5, Duration::from_millis(100), || {
        cloudloop_player::blend::dequantize(&att_info, &att_bytes, &mut l)
    });
    let view = ViewOptions {
        width: SIZE,
        height: SIZE,
        ..ViewOptions::default()
    };
    let (cam, settings) = view_for(&meta, &view);
    let vol = Volume {
        density: &density,
        dims,
        voxel_size: meta.voxel_size,
        skylight: None,
    };
    let mut scratch = RenderScratch::new();
    let (mut img_p, mut img_m) = (vec![0f32; SIZE * SIZE * 3], vec![0f32; SIZE * SIZE * 3]);
    let mut err = None;
    let t_pre = best_of(3, Duration::from_millis(500), || {
        if let Err(e) =
            scratch.render_linear(vol, &cam, Lighting::Precomputed(&l), &settings, &mut img_p)
        {
            err = Some(e);
        }
    });
    let t_march = best_of(if full { 1 } else { 2 }, Duration::ZERO, || {
        if let Err(e) = scratch.render_linear(
            vol,
            &cam,
            Lighting::Raymarch { step: MARCH_STEP },
            &settings,
            &mut img_m,
        ) {
            err = Some(e);
        }
    });
    if let Some(e) = err {
        bail!("rendering frame {source} of {}: {e}", pkg.display());
    }
    let (s_p, s_m) = (srgb(&img_p, &settings), srgb(&img_m, &settings));
    save("workload_precomputed.png", &s_p);
    save("workload_raymarch.png", &s_m);
    let psnr8 = render::psnr(&s_p, &s_m)?;
    let psnr_lin = render::psnr(&img_p, &img_m)?;
    r.row(
        "frame",
        format!(
            "source frame {source} of the zstd workload package, {}x{}x{}, {SIZE}x{SIZE} px, \
             camera step {}, Camera::framing, default look",
            dims[0], dims[1], dims[2], settings.step
        ),
    );
    r.row(
        "precomputed L (baked, 8-bit, trilinear)",
        format!(
            "{:>9}/frame (+ {} to dequantize the L plane to f32)",
            secs(t_pre),
            secs(t_dq)
        ),
    );
    r.row(
        &format!("light march at every sample, step {MARCH_STEP}"),
        format!("{:>9}/frame", secs(t_march)),
    );
    let x = t_march / t_pre;
    r.goal(
        "speed-up of precomputed lighting",
        format!("{x:.1}x (paper: 1.54x)"),
        ">= 10x",
        x >= 10.0,
    );
    r.row(
        "same image? PSNR precomputed vs marched",
        format!("{psnr8:.1} dB (8-bit sRGB), {psnr_lin:.1} dB (linear, peak 1)"),
    );
    Ok(())
}

pub(crate) fn which(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

fn read_ppm(path: &Path) -> anyhow::Result<(usize, usize, Vec<u8>)> {
    let b = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    // "P6" w h maxval, whitespace separated, then one whitespace byte and the pixels.
    let mut fields = Vec::new();
    let mut i = 0;
    while fields.len() < 4 && i < b.len() {
        while i < b.len() && b[i].is_ascii_whitespace() {
            i += 1;
        }
        if i < b.len() && b[i] == b'#' {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
            continue;
        }
        let s = i;
        while i < b.len() && !b[i].is_ascii_whitespace() {
            i += 1;
        }
        fields.push(String::from_utf8_lossy(&b[s..i]).to_string());
    }
    i += 1;
    if fields.len() != 4 || fields[0] != "P6" || fields[3] != "255" {
        bail!("{}: not an 8-bit binary PPM ({fields:?})", path.display());
    }
    let (w, h): (usize, usize) = (fields[1].parse()?, fields[2].parse()?);
    let px = b.get(i..i + w * h * 3).with_context(|| {
        format!(
            "{}: {} pixel bytes, need {}",
            path.display(),
            b.len() - i.min(b.len()),
            w * h * 3
        )
    })?;
    Ok((w, h, px.to_vec()))
}

/// Our renderer and `vdb_render` on the same VDB frame at the same resolution.
pub fn vdb(r: &mut Report, samples: &Path, tmp: &Path) -> anyhow::Result<()> {
    let file = samples.join("mantaflow-steady").join("fluid_data_0090.vdb");
    if !file.is_file() {
        r.row(
            "vdb_render comparison",
            format!("skipped: {} missing", file.display()),
        );
        return Ok(());
    }
    let seq = ingest::load_sequence(std::slice::from_ref(&file), &IngestOptions::default())?;
    let (dims, origin, vs) = (seq.dims, seq.index_origin, seq.voxel_size);
    let density = &seq.frames[0];
    let sun = pipeline::normalise_sun(pipeline::DEFAULT_SUN)?;
    let k = pipeline::DEFAULT_EXTINCTION;
    let albedo = 0.95f32;
    let mut l = vec![0f32; density.len()];
    attenuation::attenuation(density, dims, sun, k, &mut l);
    // vdb_render's model: isotropic single scattering of a directional light, no phase
    // normalisation, no ambient, black background; ours with HG g = 0 has phase 1/(4π).
    let four_pi = 4.0 * std::f32::consts::PI;
    let settings = RenderSettings {
        width: SIZE,
        height: SIZE,
        step: 0.5,
        sun_direction: sun,
        sun_color: [four_pi; 3],
        sky_top: [0.0; 3],
        sky_horizon: [0.0; 3],
        sky_radiance: [0.0; 3],
        sky_light: false,
        extinction: k,
        albedo,
        phase: TwoLobePhase::ISOTROPIC,
        multiple_scattering: None,
        exposure: 1.0,
        tone_map: ToneMap::Clamp,
    };
    let cam = Camera::framing(dims, vs);
    let vol = Volume {
        density,
        dims,
        voxel_size: vs,
        skylight: None,
    };
    let mut scratch = RenderScratch::new();
    let (mut img_p, mut img_m) = (vec![0f32; SIZE * SIZE * 3], vec![0f32; SIZE * SIZE * 3]);
    let mut err = None;
    let t_pre = best_of(3, Duration::from_millis(300), || {
        if let Err(e) =
            scratch.render_linear(vol, &cam, Lighting::Precomputed(&l), &settings, &mut img_p)
        {
            err = Some(e);
        }
    });
    let t_march = best_of(3, Duration::from_millis(300), || {
        if let Err(e) = scratch.render_linear(
            vol,
            &cam,
            Lighting::Raymarch { step: MARCH_STEP },
            &settings,
            &mut img_m,
        ) {
            err = Some(e);
        }
    });
    if let Some(e) = err {
        bail!("rendering {}: {e}", file.display());
    }
    r.row(
        "frame",
        format!(
            "samples/mantaflow-steady/fluid_data_0090.vdb, {}x{}x{} voxels (active box), {SIZE}x{SIZE} px",
            dims[0], dims[1], dims[2]
        ),
    );
    r.row(
        "ours, precomputed L (f32 sweep)",
        format!("{:>9}/frame", secs(t_pre)),
    );
    r.row(
        &format!("ours, light march step {MARCH_STEP}"),
        format!("{:>9}/frame", secs(t_march)),
    );
    let Some(bin) = which("vdb_render") else {
        r.row(
            "vdb_render",
            "not installed (apt-get install -y libopenvdb-tools): comparison skipped",
        );
        return Ok(());
    };
    let w = |v: [f32; 3]| format!("{},{},{}", v[0], v[1], v[2]);
    let shift = [0, 1, 2].map(|a| origin[a] as f32 * vs[a] as f32);
    let eye = [0, 1, 2].map(|a| cam.eye[a] + shift[a]);
    let target = [0, 1, 2].map(|a| cam.target[a] + shift[a]);
    let sigma = k;
    let out = tmp.join("vdb_render_0090.ppm");
    let args: Vec<String> = vec![
        file.display().to_string(),
        out.display().to_string(),
        "-name".into(),
        "density".into(),
        "-res".into(),
        format!("{SIZE}x{SIZE}"),
        "-translate".into(),
        w(eye),
        "-lookat".into(),
        w(target),
        "-up".into(),
        "0,0,1".into(),
        "-fov".into(),
        format!("{}", cam.fov_y_deg),
        "-light".into(),
        format!("{},1,1,1", w(sun)),
        "-scatter".into(),
        w([sigma * albedo; 3]),
        "-absorb".into(),
        w([sigma * (1.0 - albedo); 3]),
        "-gain".into(),
        "0".into(),
        "-cutoff".into(),
        "1e-6".into(),
        "-step".into(),
        "0.5".into(),
        "-shadowstep".into(),
        format!("{MARCH_STEP}"),
        "-cpus".into(),
        "0".into(),
        "-v".into(),
    ];
    let (mut best_trace, mut best_wall) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..3 {
        let run = child::run_measured(Command::new(&bin).args(&args))?;
        if !run.success {
            bail!("vdb_render failed ({}): {}", run.exit, run.stderr.trim());
        }
        let text = format!("{}{}", run.stdout, run.stderr);
        best_trace = best_trace.min(parse_trace_seconds(&text).unwrap_or(run.wall));
        best_wall = best_wall.min(run.wall);
    }
    let (pw, ph, theirs) = read_ppm(&out)?;
    if (pw, ph) != (SIZE, SIZE) {
        bail!("vdb_render wrote {pw}x{ph}, asked {SIZE}x{SIZE}");
    }
    let (ours_p, ours_m) = (linear8(&img_p), linear8(&img_m));
    save("vdb_ours_precomputed.png", &ours_p);
    save("vdb_ours_raymarch.png", &ours_m);
    save("vdb_render.png", &theirs);
    let (ps_m, ps_p) = (
        render::psnr(&ours_m, &theirs)?,
        render::psnr(&ours_p, &theirs)?,
    );
    let (t_read, _) =
        time(|| ingest::load_sequence(std::slice::from_ref(&file), &IngestOptions::default()).ok());
    r.row(
        "vdb_render (OpenVDB, -cpus 0)",
        format!(
            "{:>9} ray-trace (its -v timing; whole process {}, best of 3)",
            secs(best_trace),
            secs(best_wall)
        ),
    );
    r.row(
        "  vdb_render / ours",
        format!(
            "{:.1}x our light march, {:.1}x our precomputed (our VDB read + densify: {})",
            best_trace / t_march,
            best_trace / t_pre,
            secs(t_read)
        ),
    );
    r.row(
        "  PSNR vs vdb_render (8-bit linear)",
        format!("ours marched {ps_m:.1} dB, ours precomputed {ps_p:.1} dB"),
    );
    r.note(
        "  matched: resolution, eye/target/up (index origin shifted to VDB world), fov 35° (square image),\n  \
         sun direction, extinction K = scatter + absorb, albedo 0.95, primary and shadow step 0.5 voxel,\n  \
         trilinear density, isotropic phase (our HG g = 0, sun colour 4π), no ambient, black sky, gain 0.\n  \
         not matched: vdb_render samples from the start of each active span (ours: midpoints from the\n  \
         box entry), stops at T² sum < cutoff 1e-6 (T < 5.8e-4; ours 1e-3), skips bricks by active\n  \
         VDB nodes (ours: 8³ density maxima), writes linear 8-bit; our precomputed L is the O(N) sweep.",
    );
    Ok(())
}

/// The seconds of "ray-tracing ... completed in X sec" in vdb_render's -v output.
fn parse_trace_seconds(text: &str) -> Option<f64> {
    let mut lines = text.lines();
    while let Some(line) = lines.next() {
        if line.contains("ray-tracing") {
            for next in lines.by_ref() {
                if let Some(rest) = next.split("completed in").nth(1) {
                    return rest.split_whitespace().next()?.parse().ok();
                }
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ppm_is_read_with_comments_and_checked() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("a.ppm");
        let mut bytes = b"P6\n# made by a test\n2 1\n255\n".to_vec();
        bytes.extend([1, 2, 3, 4, 5, 6]);
        std::fs::write(&p, &bytes).expect("write");
        assert_eq!(read_ppm(&p).expect("ppm"), (2, 1, vec![1, 2, 3, 4, 5, 6]));
        std::fs::write(&p, b"P6\n2 1\n255\n\x01\x02").expect("write");
        assert!(read_ppm(&p).is_err(), "short pixel data must be refused");
        std::fs::write(&p, b"P3\n1 1\n255\n1 2 3").expect("write");
        assert!(
            read_ppm(&p).is_err(),
            "ASCII PPM is not what vdb_render writes"
        );
    }

    #[test]
    fn vdb_render_timing_is_parsed() {
        let text = "vdb_render: reading density from f.vdb...\nvdb_render: ...completed in 0.00439 sec\n \
                    -absorb 0.1\nvdb_render: ray-tracing density...\nvdb_render: ...completed in 0.819 sec\n";
        assert_eq!(parse_trace_seconds(text), Some(0.819));
        assert_eq!(parse_trace_seconds("nothing"), None);
    }
}
