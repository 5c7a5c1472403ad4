//! The options that decide a package's bytes, as the command line spells them: one clap
//! [`Args`] group, flattened into `cloudloop-bake` and `cloudloop-farm plan`, so the two
//! binaries cannot drift apart. [`BakeArgs::check`] makes the checks the library does not,
//! [`BakeArgs::options`] gives the [`BakeOptions`], and [`BakeArgs::to_words`] /
//! [`BakeArgs::from_words`] round-trip them through a farm plan exactly. Where the bake runs
//! and with how much memory (`--memory`, `--tmp`) is not part of it: the farm leaves that to
//! the scheduler.

use clap::{Args, Parser, ValueEnum};
use cloudloop_cli::parse_vec3;
use cloudloop_format::Codec;

use crate::ingest::{RawSpec, RawType};
use crate::pipeline::{self, BakeOptions};
use crate::transition::TransitionOptions;

/// The largest `--interval`: far beyond any useful value (it needs 2m + 2 frames), small enough
/// that the frame counts derived from it cannot overflow.
pub const MAX_INTERVAL: usize = 1_000_000;

/// `--codec`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CodecArg {
    Zstd,
    Raw,
}

/// `--raw-type`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RawTypeArg {
    F32,
    F16,
    U8,
}

/// `--extinction`: a number, or `None` for `auto` (written back as `auto`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extinction(pub Option<f32>);

fn parse_extinction(s: &str) -> Result<Extinction, String> {
    if s == "auto" {
        return Ok(Extinction(None));
    }
    s.parse::<f32>()
        .map(|k| Extinction(Some(k)))
        .map_err(|e| format!("{s:?}: {e} (a number, or auto)"))
}

fn parse_bits(s: &str) -> Result<u8, String> {
    match s {
        "8" => Ok(8),
        "16" => Ok(16),
        _ => Err(format!("{s:?}: use 8 or 16")),
    }
}

/// The package-shaping options of a bake.
#[derive(Debug, Clone, Args)]
pub struct BakeArgs {
    /// OpenVDB grid to read.
    #[arg(long, default_value = "density")]
    pub grid: String,
    /// Direction toward the sun in grid index space (x,y,z; z up for Blender), any length.
    #[arg(long, value_parser = parse_vec3::<f32>, allow_hyphen_values = true, default_value = "0.45,-0.3,0.84")]
    pub sun: [f32; 3],
    /// Extinction K per unit density per voxel length (eq. 3), or `auto`: chosen from the data
    /// so that the 95th percentile of the column optical depth toward the sun is 4 (printed,
    /// and stored like an explicit K).
    #[arg(long, value_name = "K|auto", default_value = "auto", value_parser = parse_extinction)]
    pub extinction: Extinction,
    /// Sky directions N of the skylight channel: the sky visibility S = Σ c_k exp(-τ(ω_k)) over
    /// N directions of the upper hemisphere, one eq. 3 sweep each (N× the sun attenuation's
    /// cost); 0 bakes no skylight channel. At most 4096.
    #[arg(long, value_name = "N", default_value_t = pipeline::DEFAULT_SKYLIGHT,
          value_parser = clap::value_parser!(u32).range(0..=4096))]
    pub skylight: u32,
    /// Leap interval m: a leap may happen every m frames, crossfaded over m frames (eq. 2);
    /// 1 to 1000000.
    #[arg(long, default_value_t = pipeline::DEFAULT_INTERVAL)]
    pub interval: usize,
    /// sigma as a multiple of the mean nonzero window cost D' (P ∝ exp(-F/sigma), F = D' plus
    /// the future cost).
    #[arg(long)]
    pub sigma: Option<f64>,
    /// Drop transitions less likely than this, then renormalise.
    #[arg(long)]
    pub prune: Option<f64>,
    /// Future-cost discount alpha (Schödl's Q-learning).
    #[arg(long)]
    pub alpha: Option<f64>,
    /// Chunk codec.
    #[arg(long, value_enum, default_value = "zstd")]
    pub codec: CodecArg,
    /// zstd level (zstd's range: negative levels are faster, up to 22).
    #[arg(long, default_value_t = 3, allow_hyphen_values = true)]
    pub level: i32,
    /// Quantization bits per channel.
    #[arg(long, default_value_t = 8, value_parser = parse_bits)]
    pub bits: u8,
    /// Quantization bits of the attenuation channel alone (default: --bits). 16 resolves
    /// L = exp(-τ) up to τ ≈ 11.8 (8 bits: 6.2), which the renderer's multiple-scattering
    /// octaves need (L^{1/4}); it costs one more byte per voxel.
    #[arg(long, value_parser = parse_bits)]
    pub attenuation_bits: Option<u8>,
    /// z-slices per chunk (default: about 128 KiB per chunk, at least 8 chunks per frame).
    #[arg(long)]
    pub chunk_slices: Option<usize>,
    /// Raw grids: dimensions x,y,z (x fastest), each at least 1; only with .raw inputs.
    #[arg(long, value_parser = parse_vec3::<usize>)]
    pub raw_dims: Option<[usize; 3]>,
    /// Raw grids: voxel type.
    #[arg(long, value_enum, default_value = "f32")]
    pub raw_type: RawTypeArg,
    /// Clamp negative densities to 0 (with a warning) instead of refusing them.
    #[arg(long)]
    pub clamp: bool,
}

#[derive(Debug, Parser)]
#[command(no_binary_name = true)]
struct Words {
    #[command(flatten)]
    bake: BakeArgs,
}

impl BakeArgs {
    /// Parses words of [`BakeArgs::to_words`] (or any `cloudloop-bake` spelling of them).
    pub fn from_words(words: &[String]) -> Result<BakeArgs, String> {
        Words::try_parse_from(words)
            .map(|w| w.bake)
            .map_err(|e| e.to_string())
    }

    /// The words that parse back to these options: every option, numbers in Rust's shortest
    /// round-trip form, so a farm's tasks get exactly the same values.
    pub fn to_words(&self) -> Vec<String> {
        let v3 = |v: [f32; 3]| format!("{},{},{}", v[0], v[1], v[2]);
        let mut w: Vec<String> = vec![
            "--grid".into(),
            self.grid.clone(),
            "--sun".into(),
            v3(self.sun),
            "--extinction".into(),
            self.extinction
                .0
                .map_or_else(|| "auto".into(), |k| k.to_string()),
            "--skylight".into(),
            self.skylight.to_string(),
            "--interval".into(),
            self.interval.to_string(),
            "--codec".into(),
            match self.codec {
                CodecArg::Zstd => "zstd",
                CodecArg::Raw => "raw",
            }
            .into(),
            "--level".into(),
            self.level.to_string(),
            "--bits".into(),
            self.bits.to_string(),
            "--raw-type".into(),
            match self.raw_type {
                RawTypeArg::F32 => "f32",
                RawTypeArg::F16 => "f16",
                RawTypeArg::U8 => "u8",
            }
            .into(),
        ];
        let mut opt = |flag: &str, v: Option<String>| {
            if let Some(v) = v {
                w.extend([flag.to_string(), v]);
            }
        };
        opt("--sigma", self.sigma.map(|v| v.to_string()));
        opt(
            "--attenuation-bits",
            self.attenuation_bits.map(|v| v.to_string()),
        );
        opt("--prune", self.prune.map(|v| v.to_string()));
        opt("--alpha", self.alpha.map(|v| v.to_string()));
        opt("--chunk-slices", self.chunk_slices.map(|v| v.to_string()));
        opt(
            "--raw-dims",
            self.raw_dims.map(|d| format!("{},{},{}", d[0], d[1], d[2])),
        );
        if self.clamp {
            w.push("--clamp".into());
        }
        w
    }

    /// The checks that need no file and that the library does not make (a usage error each):
    /// `--level` in zstd's range, `--interval` at most [`MAX_INTERVAL`], a usable `--sun`,
    /// `--raw-dims` at least 1 each.
    pub fn check(&self) -> Result<(), String> {
        let levels = zstd::compression_level_range();
        if !levels.contains(&self.level) {
            return Err(format!(
                "--level {}: zstd levels are {} to {}",
                self.level,
                levels.start(),
                levels.end()
            ));
        }
        if !(1..=MAX_INTERVAL).contains(&self.interval) {
            return Err(format!(
                "--interval {}: must be between 1 and {MAX_INTERVAL}",
                self.interval
            ));
        }
        // The pipeline normalises the sun (in f64); a zero or non-finite one is refused here.
        pipeline::normalise_sun(self.sun).map_err(|e| e.to_string())?;
        if let Some(d) = self.raw_dims {
            if d.contains(&0) {
                return Err(format!(
                    "--raw-dims {},{},{}: every dimension must be at least 1",
                    d[0], d[1], d[2]
                ));
            }
        }
        Ok(())
    }

    /// The bake's options (with default resources: the caller sets `--memory` / `--tmp`).
    pub fn options(&self) -> BakeOptions {
        let mut t = TransitionOptions {
            interval: self.interval,
            ..TransitionOptions::default()
        };
        if let Some(s) = self.sigma {
            t.sigma_factor = s;
        }
        if let Some(p) = self.prune {
            t.prune_threshold = p;
        }
        if let Some(a) = self.alpha {
            t.alpha = a;
        }
        BakeOptions {
            grid: self.grid.clone(),
            raw: self.raw_dims.map(|dims| RawSpec {
                dims,
                ty: match self.raw_type {
                    RawTypeArg::F32 => RawType::F32,
                    RawTypeArg::F16 => RawType::F16,
                    RawTypeArg::U8 => RawType::U8,
                },
            }),
            clamp: self.clamp,
            sun: self.sun,
            extinction: self.extinction.0,
            skylight: self.skylight as usize,
            transition: t,
            codec: match self.codec {
                CodecArg::Zstd => Codec::Zstd,
                CodecArg::Raw => Codec::Raw,
            },
            level: self.level,
            bits: self.bits,
            attenuation_bits: self.attenuation_bits,
            chunk_slices: self.chunk_slices,
            resources: Default::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_round_trip_every_option() {
        let words: Vec<String> = [
            "--sun",
            "-0.1,0.2,0.97",
            "--extinction",
            "0.123456789",
            "--skylight",
            "8",
            "--interval",
            "5",
            "--sigma",
            "0.07",
            "--prune",
            "0.001",
            "--alpha",
            "0.9",
            "--codec",
            "raw",
            "--level",
            "-3",
            "--bits",
            "16",
            "--attenuation-bits",
            "8",
            "--chunk-slices",
            "3",
            "--raw-dims",
            "4,5,6",
            "--raw-type",
            "f16",
            "--clamp",
            "--grid",
            "smoke",
        ]
        .map(String::from)
        .to_vec();
        let a = BakeArgs::from_words(&words).unwrap();
        a.check().unwrap();
        let b = BakeArgs::from_words(&a.to_words()).unwrap();
        assert_eq!(format!("{:?}", a.options()), format!("{:?}", b.options()));
        assert_eq!(a.to_words(), b.to_words());
        assert_eq!(b.extinction, Extinction(Some(0.123_456_79)));
        let auto = BakeArgs::from_words(&[]).unwrap();
        assert!(auto
            .to_words()
            .windows(2)
            .any(|w| w == ["--extinction", "auto"]));
        assert_eq!(
            BakeArgs::from_words(&auto.to_words()).unwrap().extinction,
            Extinction(None)
        );
    }

    #[test]
    fn checks_name_the_option() {
        for (words, want) in [
            (&["--level", "99"][..], "--level 99"),
            (&["--interval", "0"], "--interval 0"),
            (&["--raw-dims", "0,2,3"], "--raw-dims 0,2,3"),
            (&["--sun", "0,0,0"], "sun"),
        ] {
            let words: Vec<String> = words.iter().map(|s| s.to_string()).collect();
            let e = BakeArgs::from_words(&words).unwrap().check().unwrap_err();
            assert!(e.contains(want), "{words:?}: {e}");
        }
    }
}
