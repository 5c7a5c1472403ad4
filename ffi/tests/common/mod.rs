//! Packages baked from the shipped sample, once per test binary.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use cloudloop_bake::ingest::expand_inputs;
use cloudloop_bake::pipeline::{bake, BakeOptions, Silent};
use cloudloop_format::Codec;

pub struct Packages {
    _dir: tempfile::TempDir,
    /// zstd, 8 bits (the bake's defaults).
    pub zstd: PathBuf,
    /// raw chunks, 8 bits: planes zero-copy from the map.
    pub raw: PathBuf,
    /// zstd, 16 bits.
    pub bits16: PathBuf,
    /// raw chunks, 8 bits, with a skylight channel (`--skylight 4`).
    #[allow(dead_code)] // read by the api tests, not by the C example's
    pub skylight: PathBuf,
}

pub fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../samples/mantaflow-steady")
}

pub fn packages() -> &'static Packages {
    static P: OnceLock<Packages> = OnceLock::new();
    P.get_or_init(|| {
        let dir = tempfile::tempdir().expect("temp dir");
        let inputs = expand_inputs(&[sample().display().to_string()]).expect("sample inputs");
        let make_sky = |name: &str, codec: Codec, bits: u8, skylight: usize| {
            let out = dir.path().join(name);
            let opts = BakeOptions {
                codec,
                bits,
                skylight,
                ..BakeOptions::default()
            };
            bake(&inputs, &out, &opts, &Silent).expect("bake the sample");
            out
        };
        let make = |name: &str, codec: Codec, bits: u8| make_sky(name, codec, bits, 0);
        Packages {
            zstd: make("zstd.cloudloop", Codec::Zstd, 8),
            raw: make("raw.cloudloop", Codec::Raw, 8),
            bits16: make("bits16.cloudloop", Codec::Zstd, 16),
            skylight: make_sky("skylight.cloudloop", Codec::Raw, 8, 4),
            _dir: dir,
        }
    })
}
