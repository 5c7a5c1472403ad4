//! The bake options a farm plan takes, as `cloudloop-bake` spells them (only those that decide
//! the package bytes: the farm's memory is the scheduler's business). `plan` records the words
//! in `plan.json`; every task parses the same words back, so every task bakes with the same
//! [`BakeOptions`].

use clap::{Args, Parser, ValueEnum};
use cloudloop_bake::ingest::{RawSpec, RawType};
use cloudloop_bake::pipeline::{self, BakeOptions};
use cloudloop_bake::transition::TransitionOptions;
use cloudloop_cli::parse_vec3;
use cloudloop_format::Codec;

#[derive(Debug, Clone, Copy, ValueEnum)]
enum CodecArg {
    Zstd,
    Raw,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum RawTypeArg {
    F32,
    F16,
    U8,
}

/// The largest `--interval` (as `cloudloop-bake`'s).
pub const MAX_INTERVAL: usize = 1_000_000;

fn parse_bits(s: &str) -> Result<u8, String> {
    match s {
        "8" => Ok(8),
        "16" => Ok(16),
        _ => Err(format!("{s:?}: use 8 or 16")),
    }
}

/// `--extinction`: a number, or `auto` (kept as written: the words round-trip).
fn parse_extinction(s: &str) -> Result<String, String> {
    if s == "auto" {
        return Ok(s.into());
    }
    s.parse::<f32>()
        .map(|_| s.to_string())
        .map_err(|e| format!("{s:?}: {e} (a number, or auto)"))
}

/// The bake options (`cloudloop-bake --help` says what each does).
#[derive(Debug, Clone, Args)]
pub struct BakeArgs {
    /// OpenVDB grid to read.
    #[arg(long, default_value = "density")]
    grid: String,
    /// Direction toward the sun in grid index space (x,y,z), any length.
    #[arg(long, value_parser = parse_vec3::<f32>, allow_hyphen_values = true, default_value = "0.45,-0.3,0.84")]
    sun: [f32; 3],
    /// Extinction K per unit density per voxel length (eq. 3), or `auto` (from the data).
    #[arg(long, value_name = "K|auto", default_value = "auto", value_parser = parse_extinction)]
    extinction: String,
    /// Sky directions N of the skylight channel; 0: none.
    #[arg(long, value_name = "N", default_value_t = pipeline::DEFAULT_SKYLIGHT,
          value_parser = clap::value_parser!(u32).range(0..=4096))]
    skylight: u32,
    /// Quantization bits of the attenuation channel alone (default: --bits).
    #[arg(long, value_parser = parse_bits)]
    attenuation_bits: Option<u8>,
    /// Leap interval m (eq. 2).
    #[arg(long, default_value_t = pipeline::DEFAULT_INTERVAL)]
    interval: usize,
    /// sigma as a multiple of the mean nonzero window cost.
    #[arg(long)]
    sigma: Option<f64>,
    /// Drop transitions less likely than this, then renormalise.
    #[arg(long)]
    prune: Option<f64>,
    /// Future-cost discount alpha.
    #[arg(long)]
    alpha: Option<f64>,
    /// Chunk codec.
    #[arg(long, value_enum, default_value = "zstd")]
    codec: CodecArg,
    /// zstd level.
    #[arg(long, default_value_t = 3, allow_hyphen_values = true)]
    level: i32,
    /// Quantization bits per channel.
    #[arg(long, default_value_t = 8, value_parser = parse_bits)]
    bits: u8,
    /// z-slices per chunk (default: about 128 KiB per chunk).
    #[arg(long)]
    chunk_slices: Option<usize>,
    /// Raw grids: dimensions x,y,z (x fastest).
    #[arg(long, value_parser = parse_vec3::<usize>)]
    raw_dims: Option<[usize; 3]>,
    /// Raw grids: voxel type.
    #[arg(long, value_enum, default_value = "f32")]
    raw_type: RawTypeArg,
    /// Clamp negative densities to 0 (with a warning) instead of refusing them.
    #[arg(long)]
    clamp: bool,
}

#[derive(Debug, Parser)]
#[command(no_binary_name = true)]
struct Words {
    #[command(flatten)]
    bake: BakeArgs,
}

impl BakeArgs {
    /// Parses the words `plan` recorded.
    pub fn from_words(words: &[String]) -> Result<BakeArgs, String> {
        Words::try_parse_from(words)
            .map(|w| w.bake)
            .map_err(|e| e.to_string())
    }

    /// The words that parse back to these options ([`BakeArgs::from_words`]): every option,
    /// numbers in Rust's shortest round-trip form, so the tasks get exactly the same values.
    pub fn to_words(&self) -> Vec<String> {
        let v3 = |v: [f32; 3]| format!("{},{},{}", v[0], v[1], v[2]);
        let mut w: Vec<String> = vec![
            "--grid".into(),
            self.grid.clone(),
            "--sun".into(),
            v3(self.sun),
            "--extinction".into(),
            self.extinction.clone(),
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
        let opt = |w: &mut Vec<String>, flag: &str, v: Option<String>| {
            if let Some(v) = v {
                w.extend([flag.to_string(), v]);
            }
        };
        opt(&mut w, "--sigma", self.sigma.map(|v| v.to_string()));
        opt(
            &mut w,
            "--attenuation-bits",
            self.attenuation_bits.map(|v| v.to_string()),
        );
        opt(&mut w, "--prune", self.prune.map(|v| v.to_string()));
        opt(&mut w, "--alpha", self.alpha.map(|v| v.to_string()));
        opt(
            &mut w,
            "--chunk-slices",
            self.chunk_slices.map(|v| v.to_string()),
        );
        opt(
            &mut w,
            "--raw-dims",
            self.raw_dims.map(|d| format!("{},{},{}", d[0], d[1], d[2])),
        );
        if self.clamp {
            w.push("--clamp".into());
        }
        w
    }

    /// The checks of `cloudloop-bake`'s command line that the library does not make: `--level`
    /// in zstd's range, `--interval` at most [`MAX_INTERVAL`].
    pub fn check(&self) -> Result<(), String> {
        if !(1..=MAX_INTERVAL).contains(&self.interval) {
            return Err(format!(
                "--interval {}: must be between 1 and {MAX_INTERVAL}",
                self.interval
            ));
        }
        let levels = zstd::compression_level_range();
        if !levels.contains(&self.level) {
            return Err(format!(
                "--level {}: zstd levels are {} to {}",
                self.level,
                levels.start(),
                levels.end()
            ));
        }
        Ok(())
    }

    /// The options of the bake.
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
            // parse_extinction accepted it: `auto` or a number.
            extinction: self.extinction.parse().ok(),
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
