//! The GPU viewer (`cloudloop-view`) on Mesa's CPU Vulkan driver (lavapipe), no GPU needed:
//! headless frames against the CPU preview renderer (the library, same frame, camera and
//! lighting: sun octaves, two-lobe phase, the sky term from the package's skylight plane, tone
//! map; with and without the switches `--no-sky`, `--no-multiple-scattering`, `--tone-map`), GPU crossfades against CPU-blended ones, the no-adapter error, a SIGBUS (a
//! package truncated while mapped) as a clear error, and the window under Xvfb.
//!
//! Needs a Vulkan driver (Debian `mesa-vulkan-drivers`) and, for the window, `xvfb-run`
//! (`xvfb`): `.ci/run` installs both; without them these tests fail, naming what is missing.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use cloudloop_player::{Player, PlayerOptions};
use cloudloop_preview::{view_for, Lighting, RenderScratch, ToneMap, ViewOptions, Volume};
use cloudloop_tests::*;

const SEED: u64 = 5;
const START: u32 = 20;
const SIZE: (usize, usize) = (128, 96);

fn read_png(path: &Path) -> (u32, u32, Vec<u8>) {
    let dec = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    ));
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

/// The skylight package's bake flags: the sky visibility S and 16-bit attenuation (the octaves).
const SKY: &[&str] = &["--skylight", "8", "--attenuation-bits", "16"];

fn bake(dir: &Path, bits: &str) -> PathBuf {
    bake_with(dir, &format!("steady{bits}"), &["--bits", bits])
}

fn bake_with(dir: &Path, name: &str, flags: &[&str]) -> PathBuf {
    let pkg = dir.join(format!("{name}.cloudloop"));
    let s = sample("mantaflow-steady");
    let mut args = vec![s.to_str().unwrap(), "-o", pkg.to_str().unwrap(), "--quiet"];
    args.extend(flags);
    run_ok("cloudloop-bake", &args);
    pkg
}

fn view(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(bin("cloudloop-view"));
    c.args(args);
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("cannot run cloudloop-view")
}

/// Headless frames `0..frames` of `pkg` into `out`; returns stderr.
fn headless(pkg: &Path, out: &Path, frames: u64, extra: &[&str]) -> String {
    headless_seed(pkg, out, frames, SEED, extra)
}

fn headless_seed(pkg: &Path, out: &Path, frames: u64, seed: u64, extra: &[&str]) -> String {
    headless_env(pkg, out, frames, seed, extra, &[])
}

fn headless_env(
    pkg: &Path,
    out: &Path,
    frames: u64,
    seed: u64,
    extra: &[&str],
    env: &[(&str, &str)],
) -> String {
    headless_sized(pkg, out, frames, seed, SIZE, extra, env)
}

fn headless_sized(
    pkg: &Path,
    out: &Path,
    frames: u64,
    seed: u64,
    (w, h): (usize, usize),
    extra: &[&str],
    env: &[(&str, &str)],
) -> String {
    let (frames, seed, start, size) = (
        frames.to_string(),
        seed.to_string(),
        START.to_string(),
        format!("{w}x{h}"),
    );
    let mut args = vec![
        pkg.to_str().unwrap(),
        "--headless",
        "--frames",
        &frames,
        "--seed",
        &seed,
        "--start",
        &start,
        "--size",
        &size,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(extra);
    let o = view(&args, env);
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(
        o.status.success(),
        "cloudloop-view {args:?} failed (a Vulkan driver is needed: Debian mesa-vulkan-drivers):\n{stderr}"
    );
    assert!(stderr.contains("adapter: "), "{stderr}");
    assert!(stderr.contains("ms/frame"), "{stderr}");
    stderr
}

/// The lighting switches of a run: (`--no-sky`, `--no-multiple-scattering`, `--tone-map clamp`).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Switches {
    no_sky: bool,
    no_ms: bool,
    clamp: bool,
}

const DEFAULT: Switches = Switches {
    no_sky: false,
    no_ms: false,
    clamp: false,
};

impl Switches {
    fn args(self) -> Vec<&'static str> {
        let mut a = Vec::new();
        if self.no_sky {
            a.push("--no-sky");
        }
        if self.no_ms {
            a.push("--no-multiple-scattering");
        }
        if self.clamp {
            a.extend(["--tone-map", "clamp"]);
        }
        a
    }
}

/// The CPU preview renderer's image of output frame `l` of the same walk, with the view
/// `cloudloop-play render` uses (`view_for`: the package's sun and extinction, default optics,
/// 3/4 view; the package's sky visibility where it has the channel, else S = 1) under `sw`. With
/// `use_sky: false` the plane is ignored (S = 1), to show that it matters.
fn cpu_frames(pkg: &Path, frames: u64, sw: Switches, use_sky: bool) -> Vec<Vec<u8>> {
    let opts = PlayerOptions {
        seed: SEED,
        start: START,
        ..PlayerOptions::default()
    };
    let mut player = Player::open_with(pkg, opts).unwrap();
    let meta = player.package().meta().clone();
    let dims = player.dims();
    let view = ViewOptions {
        width: SIZE.0,
        height: SIZE.1,
        sky_light: !sw.no_sky,
        multiple_scattering: !sw.no_ms,
        tone_map: if sw.clamp {
            ToneMap::Clamp
        } else {
            ToneMap::AcesFitted
        },
        ..ViewOptions::default()
    };
    let (camera, settings) = view_for(&meta, &view);
    let n: usize = dims.iter().product();
    let (mut d, mut a, mut s) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
    let mut scratch = RenderScratch::new();
    (0..frames)
        .map(|_| {
            let f = player.next_frame().unwrap();
            f.density_f32(&mut d).unwrap();
            f.attenuation_f32(&mut a).unwrap();
            let has_sky = use_sky && f.skylight_f32(&mut s).unwrap();
            let mut rgb = vec![0u8; SIZE.0 * SIZE.1 * 3];
            let volume = Volume {
                density: &d,
                dims,
                voxel_size: meta.voxel_size,
                skylight: has_sky.then_some(&s[..]),
            };
            scratch
                .render(
                    volume,
                    &camera,
                    Lighting::Precomputed(&a),
                    &settings,
                    &mut rgb,
                )
                .unwrap();
            rgb
        })
        .collect()
}

fn frame(dir: &Path, l: u64) -> Vec<u8> {
    let (w, h, rgb) = read_png(&frame_path(dir, l));
    assert_eq!((w as usize, h as usize), SIZE);
    rgb
}

fn frame_path(dir: &Path, l: u64) -> PathBuf {
    dir.join(format!("frame_{l:06}.png"))
}

/// The output frames among `0..frames` of the walk of `seed` that are crossfades.
fn crossfades(pkg: &Path, seed: u64, frames: u64) -> Vec<u64> {
    let opts = PlayerOptions {
        seed,
        start: START,
        ..PlayerOptions::default()
    };
    let mut player = Player::open_with(pkg, opts).unwrap();
    (0..frames)
        .filter_map(|_| {
            let s = player.next_frame().unwrap().spec;
            s.is_crossfade().then_some(s.frame)
        })
        .collect()
}

/// The first seed whose walk has at least `n` crossfades within `frames` output frames (a leap
/// every ~24 frames on average in the steady sample), and those frames.
fn crossfading_seed(pkg: &Path, frames: u64, n: usize) -> (u64, Vec<u64>) {
    (0..200)
        .map(|seed| (seed, crossfades(pkg, seed, frames)))
        .find(|(_, f)| f.len() >= n)
        .unwrap_or_else(|| panic!("no seed has {n} crossfades within {frames} frames"))
}

fn not_flat(rgb: &[u8]) {
    let (lo, hi) = rgb
        .iter()
        .fold((255u8, 0u8), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    assert!(hi - lo > 40, "flat image: the cloud is not visible");
}

/// The GPU frames `0..cpu.len()` in `out` are not flat and match the CPU renderer's `cpu` images
/// at PSNR ≥ 35 dB.
fn assert_frames_match(name: &str, out: &Path, cpu: &[Vec<u8>]) {
    for (l, cpu) in cpu.iter().enumerate() {
        let gpu = frame(out, l as u64);
        not_flat(&gpu);
        let q = cloudloop_preview::psnr(&gpu, cpu).unwrap();
        eprintln!("{name} frame {l}: GPU vs CPU renderer {q:.1} dB");
        assert!(q >= 35.0, "{name} frame {l}: GPU vs CPU PSNR {q:.1} dB");
    }
}

#[test]
fn gpu_frames_match_the_cpu_preview_renderer() {
    let dir = tempdir();
    let off = Switches {
        no_sky: true,
        no_ms: true,
        clamp: true,
    };
    let sky = bake_with(dir.path(), "sky", &[&["--bits", "8"][..], SKY].concat());
    let cases = [
        ("8-bit", bake(dir.path(), "8"), DEFAULT),
        ("16-bit", bake(dir.path(), "16"), DEFAULT),
        ("skylight", sky.clone(), DEFAULT),
        ("skylight, switches off", sky.clone(), off),
    ];
    let mut images = Vec::new();
    for (i, (name, pkg, sw)) in cases.iter().enumerate() {
        let out = dir.path().join(format!("gpu{i}"));
        let stderr = headless(pkg, &out, 3, &sw.args());
        // The notes of `cloudloop-play render`: no skylight channel, 8-bit attenuation.
        assert_eq!(
            stderr.contains("no skylight channel"),
            *pkg != sky && !sw.no_sky,
            "{name}: {stderr}"
        );
        assert_frames_match(name, &out, &cpu_frames(pkg, 3, *sw, true));
        images.push(frame(&out, 0));
    }
    // The GPU reads the sky plane: its image is much closer to the CPU image with the plane than
    // to the CPU image with S = 1 (the sky term is a small part of the light, so S = 1 alone
    // would still pass 35 dB: compare the two instead).
    let shadowed = &cpu_frames(&sky, 1, DEFAULT, true)[0];
    let unshadowed = &cpu_frames(&sky, 1, DEFAULT, false)[0];
    let with = cloudloop_preview::psnr(&images[2], shadowed).unwrap();
    let without = cloudloop_preview::psnr(&images[2], unshadowed).unwrap();
    eprintln!("skylight GPU vs CPU: {with:.1} dB with the sky plane, {without:.1} dB with S = 1");
    assert!(
        with >= without + 10.0,
        "the GPU ignores the sky plane: {with:.1} dB with it, {without:.1} dB without"
    );
    // The switches change the image by more than the GPU/CPU tolerance, so a GPU that ignored
    // them would fail above.
    let q = cloudloop_preview::psnr(&images[2], &images[3]).unwrap();
    eprintln!("skylight GPU default vs switches off: {q:.1} dB");
    assert!(q < 35.0, "the switches change nothing visible: {q:.1} dB");
}

/// 16-bit channels in R16Float textures (the path of adapters without
/// `TEXTURE_FORMAT_16BIT_NORM`, forced with `CLOUDLOOP_VIEW_NO_NORM16=1`) render what R16Unorm
/// ones do: the CPU renderer's image at ≥ 35 dB. A value other than 0 or 1 is a clear error.
#[test]
fn r16float_textures_match_the_cpu_preview_renderer() {
    let dir = tempdir();
    let pkg = bake_with(
        dir.path(),
        "sky16",
        &[
            "--bits",
            "16",
            "--skylight",
            "8",
            "--attenuation-bits",
            "16",
        ],
    );
    let cpu = cpu_frames(&pkg, 2, DEFAULT, true);
    for (env, format) in [("0", "R16Unorm"), ("1", "R16Float")] {
        let out = dir.path().join(format!("norm16-{env}"));
        let stderr = headless_env(
            &pkg,
            &out,
            2,
            SEED,
            &[],
            &[("CLOUDLOOP_VIEW_NO_NORM16", env)],
        );
        if env == "1" {
            assert!(
                stderr.contains("textures: density R16Float, attenuation R16Float"),
                "{stderr}"
            );
        } else if !stderr.contains("R16Unorm") {
            eprintln!("this adapter has no 16-bit normalized textures: R16Float both times");
        }
        assert_frames_match(format, &out, &cpu);
    }
    let o = view(
        &[pkg.to_str().unwrap(), "--headless", "--frames", "1"],
        &[("CLOUDLOOP_VIEW_NO_NORM16", "yes")],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("cloudloop-view: error: CLOUDLOOP_VIEW_NO_NORM16=\"yes\": want 0 or 1"),
        "{stderr}"
    );
}

#[test]
fn gpu_crossfades_match_cpu_blended_frames() {
    let dir = tempdir();
    let pkg = bake(dir.path(), "8");
    let frames = 16u64;
    let (seed, _) = crossfading_seed(&pkg, frames, 2);
    // The skylight package has the same frames and schedule: its S planes crossfade too.
    let sky = bake_with(dir.path(), "sky", &[&["--bits", "8"][..], SKY].concat());
    for (name, pkg, blend) in [
        ("plain", &pkg, "linear"),
        ("plain", &pkg, "exact"),
        ("skylight", &sky, "linear"),
    ] {
        let fades = crossfades(pkg, seed, frames);
        assert!(!fades.is_empty(), "{name}: seed {seed} does not crossfade");
        let cpu = dir.path().join(format!("cpu-{name}-{blend}"));
        let gpu = dir.path().join(format!("gpu-{name}-{blend}"));
        headless_seed(pkg, &cpu, frames, seed, &["--blend", blend]);
        let s = headless_seed(pkg, &gpu, frames, seed, &["--blend", blend, "--gpu-blend"]);
        assert!(s.contains("GPU blend"), "{s}");
        for &l in &fades {
            let (a, b) = (frame(&cpu, l), frame(&gpu, l));
            not_flat(&b);
            let q = cloudloop_preview::psnr(&a, &b).unwrap();
            eprintln!("{name} {blend} crossfade frame {l}: GPU vs CPU blend {q:.1} dB");
            assert!(
                q >= 40.0,
                "{name} {blend} crossfade frame {l}: GPU vs CPU blend PSNR {q:.1} dB"
            );
        }
        // Plain frames are the same source either way.
        let plain = (0..frames).find(|l| !fades.contains(l)).unwrap();
        let q = cloudloop_preview::psnr(&frame(&cpu, plain), &frame(&gpu, plain)).unwrap();
        assert!(q >= 50.0, "plain frame {plain}: {q:.1} dB");
    }
}

/// The golden images' size: small, so the committed PNGs stay a few kB each.
const GOLDEN_SIZE: (usize, usize) = (64, 64);

/// The golden images' field of view: the cloud fills the frame (the default framing shows the
/// whole box, the cloud a quarter of it).
const GOLDEN_FOV: &str = "14";

/// The least PSNR (dB) a frame may have against its golden image. Measured on lavapipe (Mesa
/// 22.3.6, LLVM 15; the three cases below): lavapipe against itself is bit-identical run to run
/// and with `LP_NUM_THREADS=1` or `LP_NATIVE_VECTOR_WIDTH=128`, through GL (`WGPU_BACKEND=gl`)
/// 89 dB to bit-identical, with R16Float textures (`CLOUDLOOP_VIEW_NO_NORM16=1`) 74-82 dB to
/// bit-identical; an independent implementation, the CPU renderer, is 62.6-63.7 dB away (values
/// off by 1). A change of the look: exposure +1% 50.7 dB, +2% 47.6 dB, `--no-sky` 40.2 dB, the
/// GPU's sky term alone 10% down 56.0 and 53.8 dB (the GPU-vs-CPU tests pass it at 62 dB). 60 dB
/// is 14 dB below the lavapipe variants, under a whole other implementation, and fails those.
const GOLDEN_MIN_PSNR: f64 = 60.0;

/// The golden images are lavapipe's (Mesa's CPU Vulkan driver, what CI has): pinned by name so
/// a machine with a GPU compares the same driver's images.
const GOLDEN_ADAPTER: (&str, &str) = ("WGPU_ADAPTER_NAME", "llvmpipe");

/// A change the golden images must catch: the exposure 2% up (the planted regression).
const PLANTED_EXPOSURE: &str = "1.02";

fn golden_path(name: &str) -> PathBuf {
    root()
        .join("tests/golden/viewer")
        .join(format!("{name}.png"))
}

/// The PSNR in dB of `rendered` against the committed `tests/golden/viewer/{name}.png`.
fn psnr_to_golden(name: &str, rendered: &Path) -> f64 {
    let golden = golden_path(name);
    assert!(
        golden.exists(),
        "{} is missing: regenerate the golden images with `{UPDATE_GOLDEN}=1 cargo test -p \
         cloudloop-tests --test viewer golden` (and commit them)",
        golden.display()
    );
    let (gw, gh, want) = read_png(&golden);
    let (w, h, got) = read_png(rendered);
    assert_eq!(
        (w, h),
        (gw, gh),
        "{name}: size differs from {}",
        golden.display()
    );
    cloudloop_preview::psnr(&got, &want).unwrap()
}

/// Small headless frames against committed golden images (`tests/golden/viewer/`, 64x64 PNGs)
/// within [`GOLDEN_MIN_PSNR`]: the skylight package with the default lighting and with the
/// switches off, and a crossfade blended on the GPU (eq. 5). A change that moves both
/// renderers together (the shared view, the lighting mirrored CPU/WGSL) passes the GPU-vs-CPU
/// tests above but not these. A planted regression (the exposure 2% up) must fail the
/// tolerance. Regenerate with `CLOUDLOOP_UPDATE_GOLDEN=1`, as every golden file.
#[test]
fn gpu_frames_match_the_golden_images() {
    let dir = tempdir();
    let sky = bake_with(dir.path(), "sky", &[&["--bits", "8"][..], SKY].concat());
    let plain = bake(dir.path(), "8");
    let (seed, fades) = crossfading_seed(&plain, 16, 1);
    let fade = fades[0];
    let fov = ["--fov", GOLDEN_FOV];
    let off = [
        &fov[..],
        &[
            "--no-sky",
            "--no-multiple-scattering",
            "--tone-map",
            "clamp",
        ],
    ]
    .concat();
    let exact = [&fov[..], &["--gpu-blend", "--blend", "exact"]].concat();
    let cases: [(&str, &Path, u64, u64, &[&str]); 3] = [
        ("skylight", &sky, SEED, 0, &fov),
        ("skylight-switches-off", &sky, SEED, 0, &off),
        ("crossfade-exact", &plain, seed, fade, &exact),
    ];
    for (name, pkg, seed, l, extra) in cases {
        let out = dir.path().join(name);
        let stderr = headless_sized(
            pkg,
            &out,
            l + 1,
            seed,
            GOLDEN_SIZE,
            extra,
            &[GOLDEN_ADAPTER],
        );
        assert!(stderr.contains("adapter: llvmpipe"), "{stderr}");
        let rendered = frame_path(&out, l);
        if update_golden() {
            let golden = golden_path(name);
            std::fs::create_dir_all(golden.parent().unwrap()).unwrap();
            std::fs::copy(&rendered, &golden).unwrap();
            eprintln!("wrote {}", golden.display());
        }
        let q = psnr_to_golden(name, &rendered);
        eprintln!("{name} (frame {l} of seed {seed}): {q:.1} dB against the golden image");
        assert!(
            q >= GOLDEN_MIN_PSNR,
            "{name}: frame {l} is {q:.1} dB from its golden image (at least {GOLDEN_MIN_PSNR} dB \
             wanted); if the change is meant, regenerate with `{UPDATE_GOLDEN}=1`"
        );
    }
    // The planted regression: the tolerance is tight enough to see it.
    let out = dir.path().join("planted");
    headless_sized(
        &sky,
        &out,
        1,
        SEED,
        GOLDEN_SIZE,
        &["--fov", GOLDEN_FOV, "--exposure", PLANTED_EXPOSURE],
        &[GOLDEN_ADAPTER],
    );
    let q = psnr_to_golden("skylight", &frame_path(&out, 0));
    eprintln!("planted regression (--exposure {PLANTED_EXPOSURE}): {q:.1} dB");
    assert!(
        q < GOLDEN_MIN_PSNR,
        "the golden tolerance ({GOLDEN_MIN_PSNR} dB) misses a {PLANTED_EXPOSURE}x exposure: \
         {q:.1} dB"
    );
}

#[test]
fn no_adapter_is_a_clear_error() {
    let dir = tempdir();
    let pkg = bake(dir.path(), "8");
    let out = dir.path().join("never");
    let o = view(
        &[
            pkg.to_str().unwrap(),
            "--headless",
            "--frames",
            "1",
            "--out",
            out.to_str().unwrap(),
        ],
        &[
            // The Vulkan loader finds no driver, and wgpu tries no other backend.
            ("VK_ICD_FILENAMES", "/nonexistent/icd.json"),
            ("VK_DRIVER_FILES", "/nonexistent/icd.json"),
            ("WGPU_BACKEND", "vulkan"),
        ],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.starts_with("cloudloop-view: error: "), "{stderr}");
    assert!(stderr.contains("no Vulkan/GL adapter"), "{stderr}");
    assert!(stderr.contains("mesa-vulkan-drivers"), "{stderr}");
    assert!(!out.join("frame_000000.png").exists());
}

/// A SIGBUS (what touching a page of a package truncated under its map raises) ends the viewer
/// with the "changed on disk" error naming the package and exit 1, not a crash.
#[test]
fn sigbus_is_a_clear_error() {
    let dir = tempdir();
    let pkg = bake(dir.path(), "8");
    let child = Command::new(bin("cloudloop-view"))
        .args([
            pkg.to_str().unwrap(),
            "--headless",
            "--frames",
            "100000000",
            "--size",
            "16x16",
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    assert_sigbus_is_a_clear_error(
        child,
        "cloudloop-view",
        &pkg,
        std::time::Duration::from_millis(1500),
    );
}

#[test]
fn bad_arguments_are_clear_errors() {
    let dir = tempdir();
    let missing = dir.path().join("missing.cloudloop");
    let o = view(&[missing.to_str().unwrap(), "--headless"], &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("missing.cloudloop"), "{stderr}");
    let pkg = bake(dir.path(), "8");
    for (args, needle) in [
        (&["--headless", "--frames", "0"][..], "--frames"),
        (&["--headless", "--size", "0x10"][..], "--size"),
        (&["--exit-after", "0"][..], "--exit-after"),
    ] {
        let mut all = vec![pkg.to_str().unwrap()];
        all.extend(args);
        let o = view(&all, &[]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}

#[test]
fn window_renders_frames_under_xvfb() {
    let dir = tempdir();
    let pkg = bake(dir.path(), "8");
    let o = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 320x240x24"])
        .arg(bin("cloudloop-view"))
        .args([
            pkg.to_str().unwrap(),
            "--size",
            "128x128",
            "--exit-after",
            "2",
        ])
        .output()
        .expect("cannot run xvfb-run: install Debian xvfb");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let frames: u64 = stderr
        .lines()
        .find_map(|l| l.strip_prefix("window: "))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no frame count in:\n{stderr}"));
    assert!(frames > 0, "{stderr}");
}
