//! The canonical record of the bake options that affect the package bytes
//! ([`cloudloop_format::Metadata::bake_options`]): a later bake compares it with its own to tell
//! whether a package is up to date.
//!
//! Canonical form (FORMAT.md, "Bake options"): one `(key, value)` text pair per option, sorted by
//! key, keys unique; numbers in Rust's shortest round-trip decimal form (`0.1`, `3`), vectors as
//! comma-separated components, booleans `true`/`false`, absent values `none`. A new option adds
//! a key; a bake that records a key an older package lacks treats the package as out of date.

use cloudloop_format::BakeOption;

use crate::pipeline::{normalise_sun, BakeOptions};

/// The record of `opts`, in canonical form. The sun is recorded normalised (what the bake uses;
/// an unusable sun, which the bake refuses, is recorded as given); `chunk_slices` as given
/// (`auto` when chosen by the bake from the grid). `source_hash` is not an option but the digest
/// the sources' hashes are (`ingest::SOURCE_HASH`): it decides the `sources` bytes too.
pub fn options_record(opts: &BakeOptions) -> Vec<BakeOption> {
    let t = &opts.transition;
    let sun = normalise_sun(opts.sun).unwrap_or(opts.sun);
    let vec3 = |v: [f32; 3]| format!("{},{},{}", v[0], v[1], v[2]);
    let mut r: Vec<BakeOption> = [
        ("alpha", t.alpha.to_string()),
        ("attenuation_bits", opts.attenuation_bits().to_string()),
        ("bits", opts.bits.to_string()),
        (
            "chunk_slices",
            opts.chunk_slices
                .map_or_else(|| "auto".to_string(), |c| c.to_string()),
        ),
        ("clamp", opts.clamp.to_string()),
        ("codec", opts.codec.name()),
        (
            "extinction",
            opts.extinction
                .map_or_else(|| "auto".to_string(), |k| k.to_string()),
        ),
        ("grid", opts.grid.clone()),
        ("interval", t.interval.to_string()),
        ("level", opts.level.to_string()),
        ("prune", t.prune_threshold.to_string()),
        (
            "raw.dims",
            opts.raw.map_or_else(
                || "none".to_string(),
                |r| format!("{},{},{}", r.dims[0], r.dims[1], r.dims[2]),
            ),
        ),
        (
            "raw.type",
            opts.raw
                .map_or_else(|| "none".to_string(), |r| r.ty.to_string()),
        ),
        ("sigma", t.sigma_factor.to_string()),
        ("skylight", opts.skylight.to_string()),
        ("source_hash", crate::ingest::SOURCE_HASH.to_string()),
        ("sun", vec3(sun)),
    ]
    .into_iter()
    .map(|(key, value)| BakeOption {
        key: key.to_string(),
        value,
    })
    .collect();
    r.sort();
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ingest::{RawSpec, RawType};
    use cloudloop_format::Codec;

    #[test]
    fn canonical_and_sensitive_to_every_option() {
        let base = BakeOptions::default();
        let r = options_record(&base);
        assert!(r.windows(2).all(|w| w[0].key < w[1].key), "{r:?}");
        let get = |r: &[BakeOption], k: &str| {
            r.iter()
                .find(|o| o.key == k)
                .map(|o| o.value.clone())
                .unwrap()
        };
        assert_eq!(get(&r, "sigma"), "0.1");
        assert_eq!(get(&r, "codec"), "zstd");
        assert_eq!(get(&r, "raw.dims"), "none");
        assert_eq!(get(&r, "chunk_slices"), "auto");
        assert_eq!(get(&r, "source_hash"), "xxh3-64");
        assert_eq!(get(&r, "extinction"), "auto");
        assert_eq!(get(&r, "skylight"), "0");
        type Edit = Box<dyn Fn(&mut BakeOptions)>;
        let edits: Vec<(&str, Edit)> = vec![
            ("alpha", Box::new(|o| o.transition.alpha = 0.5)),
            (
                "attenuation_bits",
                Box::new(|o| o.attenuation_bits = Some(16)),
            ),
            ("bits", Box::new(|o| o.bits = 16)),
            ("chunk_slices", Box::new(|o| o.chunk_slices = Some(4))),
            ("clamp", Box::new(|o| o.clamp = true)),
            ("codec", Box::new(|o| o.codec = Codec::Raw)),
            ("extinction", Box::new(|o| o.extinction = Some(2.0))),
            ("grid", Box::new(|o| o.grid = "smoke".into())),
            ("interval", Box::new(|o| o.transition.interval = 3)),
            ("level", Box::new(|o| o.level = 19)),
            ("prune", Box::new(|o| o.transition.prune_threshold = 0.2)),
            (
                "raw.dims",
                Box::new(|o| {
                    o.raw = Some(RawSpec {
                        dims: [4, 5, 6],
                        ty: RawType::F16,
                    })
                }),
            ),
            ("sigma", Box::new(|o| o.transition.sigma_factor = 0.3)),
            ("skylight", Box::new(|o| o.skylight = 16)),
            ("sun", Box::new(|o| o.sun = [0.0, 0.0, 1.0])),
        ];
        for (key, edit) in edits {
            let mut o = base.clone();
            edit(&mut o);
            let e = options_record(&o);
            assert_ne!(get(&e, key), get(&r, key), "{key}");
            assert_eq!(e.len(), r.len());
        }
        // A scaled sun is the same direction: the same record.
        let mut o = base.clone();
        o.sun = base.sun.map(|v| v * 2.0);
        assert_eq!(options_record(&o), r);
    }
}
