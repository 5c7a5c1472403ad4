//! The preview renderer through the CLI: precomputed vs ray-marched lighting, PNG and GIF output,
//! and the demo pipeline on the shipped sample with fast settings.

use cloudloop_tests::*;
use std::path::Path;

fn read_png(path: &Path) -> (u32, u32, Vec<u8>) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

fn psnr(a: &[u8], b: &[u8]) -> f64 {
    let mse = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 - y as f64).powi(2))
        .sum::<f64>()
        / a.len() as f64;
    10.0 * (255.0f64 * 255.0 / mse.max(1e-12)).log10()
}

#[test]
fn precomputed_and_raymarched_lighting_agree_and_outputs_decode() {
    let dir = tempdir();
    let pkg = dir.path().join("steady.cloudloop");
    let s = sample("mantaflow-steady");
    run_ok(
        "cloudloop-bake",
        &[
            s.to_str().unwrap(),
            "-o",
            pkg.to_str().unwrap(),
            "--quiet",
            "--bits",
            "16",
        ],
    );
    let p = pkg.to_str().unwrap();
    let pre = dir.path().join("pre");
    let ray = dir.path().join("ray");
    let gif = dir.path().join("anim/cloud.gif");
    for (out, lighting) in [(&pre, "precomputed"), (&ray, "raymarch")] {
        let mut args = vec![
            "render",
            p,
            "--frames",
            "3",
            "--seed",
            "5",
            "--start",
            "20",
            "--size",
            "96x80",
            "--out",
            out.to_str().unwrap(),
            "--lighting",
            lighting,
        ];
        if lighting == "precomputed" {
            args.extend(["--gif", gif.to_str().unwrap()]);
        }
        let o = run("cloudloop-play", &args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(String::from_utf8_lossy(&o.stderr).contains("ms/frame"));
    }
    for l in 0..3 {
        let name = format!("frame_{l:06}.png");
        let (w, h, a) = read_png(&pre.join(&name));
        let (_, _, b) = read_png(&ray.join(&name));
        assert_eq!((w, h), (96, 80));
        let q = psnr(&a, &b);
        assert!(
            q >= 35.0,
            "frame {l}: precomputed vs raymarch PSNR {q:.1} dB"
        );
        // The cloud is visible: the image is not just sky.
        let (lo, hi) = a
            .iter()
            .fold((255u8, 0u8), |(lo, hi), &v| (lo.min(v), hi.max(v)));
        assert!(hi - lo > 40, "flat image");
    }
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut d = opts.read_info(std::fs::File::open(&gif).unwrap()).unwrap();
    let mut frames = 0;
    while let Some(f) = d.read_next_frame().unwrap() {
        assert_eq!((f.width, f.height), (96, 80));
        frames += 1;
    }
    assert_eq!(frames, 3);
}

#[test]
fn render_rejects_bad_options_cleanly() {
    let dir = tempdir();
    let pkg = dir.path().join("missing.cloudloop");
    let err = run_err(
        "cloudloop-play",
        &[
            "render",
            pkg.to_str().unwrap(),
            "--out",
            dir.path().to_str().unwrap(),
        ],
    );
    assert!(err.contains("missing.cloudloop"), "{err}");
}

/// `make demo` (the README's main command) on the shipped cumulus sample, with fast settings.
#[test]
fn make_demo_runs_on_the_shipped_sample() {
    let dir = tempdir();
    let out = dir.path().join("demo");
    let status = std::process::Command::new("make")
        .current_dir(root())
        .args([
            "--no-print-directory",
            "demo",
            &format!("OUT={}", out.display()),
            "DEMO_FRAMES=12",
            "DEMO_SIZE=64x64",
        ])
        .output()
        .expect("make is installed");
    assert!(
        status.status.success(),
        "make demo failed:\n{}\n{}",
        String::from_utf8_lossy(&status.stdout),
        String::from_utf8_lossy(&status.stderr)
    );
    assert!(out.join("cloud.cloudloop").is_file());
    assert!(out.join("cloud.gif").is_file());
    let pngs = std::fs::read_dir(out.join("frames")).unwrap().count();
    assert_eq!(pngs, 12);
}

/// The light terms on a package with a skylight channel and 16-bit attenuation: each of
/// `--no-sky` and `--no-multiple-scattering` changes the image and darkens the cloud (both terms
/// only add light); no note. A package without those gets the two notes that say why.
#[test]
fn render_terms_switch_off_and_missing_channels_are_noted() {
    let dir = tempdir();
    let s = sample("mantaflow-steady");
    let (full, plain) = (
        dir.path().join("full.cloudloop"),
        dir.path().join("plain.cloudloop"),
    );
    let bake = |pkg: &Path, extra: &[&str]| {
        let mut args = vec![s.to_str().unwrap(), "-o", pkg.to_str().unwrap(), "--quiet"];
        args.extend(extra);
        run_ok("cloudloop-bake", &args);
    };
    bake(
        &full,
        &[
            "--skylight",
            "8",
            "--attenuation-bits",
            "16",
            "--extinction",
            "1.5",
        ],
    );
    bake(&plain, &["--extinction", "1.5"]);
    let render = |pkg: &Path, name: &str, extra: &[&str]| -> (String, Vec<u8>) {
        let out = dir.path().join(name);
        let mut args = vec![
            "render",
            pkg.to_str().unwrap(),
            "--frames",
            "1",
            "--size",
            "64x64",
            "--tone-map",
            "clamp",
            "--exposure",
            "0.25",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        let o = run("cloudloop-play", &args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let (_, _, px) = read_png(&out.join("frame_000000.png"));
        (String::from_utf8_lossy(&o.stderr).into_owned(), px)
    };
    let sum = |px: &[u8]| px.iter().map(|&v| u64::from(v)).sum::<u64>();
    let (note, all) = render(&full, "all", &[]);
    assert!(!note.contains("note:"), "{note}");
    let (_, no_sky) = render(&full, "no_sky", &["--no-sky"]);
    let (_, no_ms) = render(&full, "no_ms", &["--no-multiple-scattering"]);
    // The cloud's light: the sum over the image minus the background (the corner pixel).
    let cloud = |px: &[u8]| {
        let bg: u64 = px[..3].iter().map(|&v| u64::from(v)).sum::<u64>() * (px.len() / 3) as u64;
        sum(px) as f64 - bg as f64
    };
    let c_all = cloud(&all);
    assert!(c_all > 0.0);
    for (what, img) in [("--no-sky", &no_sky), ("--no-multiple-scattering", &no_ms)] {
        let c = cloud(img);
        println!("{what}: cloud light {c} of {c_all}");
        assert!(c < 0.97 * c_all, "{what} takes light away: {c} of {c_all}");
    }
    let (note, _) = render(&plain, "plain", &[]);
    assert!(
        note.contains("has no skylight channel") && note.contains("--skylight"),
        "{note}"
    );
    assert!(
        note.contains("8-bit attenuation") && note.contains("--attenuation-bits 16"),
        "{note}"
    );
}
