//! The bake as a build step: the up-to-date check of `--if-changed`, the dependency file of
//! `--depfile` ([`crate::depfile`]), and the machine-readable outcome of `--json`.
//!
//! A package is **up to date** ([`check`]) when it opens cleanly (the open-time validation of
//! `Package::open`, not a decode of its frames), was written by this tool version, records the
//! same canonical options ([`crate::record::options_record`], which includes the source hash
//! kind), and lists the same source names in the same order with the same content hashes as the
//! inputs have now. Names, options and version are compared first (no input is read when they
//! differ); then every input is streamed once through the source hash ([`source_hash_file`]), in
//! parallel. When up to date, [`BuildStep::run`] touches the package's modification time (so
//! make settles after an input was touched without being changed) and writes the depfile, and
//! bakes nothing.

use std::path::{Path, PathBuf};
use std::time::SystemTime;

use rayon::prelude::*;
use serde::Serialize;

use cloudloop_format::Package;

use crate::depfile::{self, DepfileError};
use crate::ingest::{expanded_folders, source_hash_file};
use crate::pipeline::{self, BakeError, BakeOptions, BakeSummary, Observer};
use crate::record::options_record;

/// What [`check`] found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Freshness {
    /// The package needs no bake: `frames` frames, `package_bytes` long.
    UpToDate { frames: usize, package_bytes: u64 },
    /// It must be baked, and why (one line naming the file or the option).
    Stale(String),
}

/// Whether the package at `out` was baked from `inputs` (in this order) with `opts` by this
/// version of the tool (see the module docs). Never fails: anything that keeps the check from
/// concluding (a missing or damaged package, an unreadable input) makes the package stale, and
/// the bake that follows reports the problem itself.
pub fn check(out: &Path, inputs: &[PathBuf], opts: &BakeOptions) -> Freshness {
    let stale = |s: String| Freshness::Stale(s);
    let pkg = match Package::open(out) {
        Ok(p) => p,
        Err(_) if !out.exists() => return stale("it does not exist yet".into()),
        Err(e) => return stale(format!("the existing package does not open ({e})")),
    };
    let meta = pkg.meta();
    let tool = pipeline::tool_version();
    if meta.tool_version != tool {
        return stale(format!(
            "it was baked by {}, this is {tool}",
            meta.tool_version
        ));
    }
    let record = options_record(opts);
    if meta.bake_options != record {
        let old = |k: &str| meta.bake_option(k).unwrap_or("(not recorded)");
        let why = record
            .iter()
            .find(|o| old(&o.key) != o.value)
            .map(|o| format!("option {} was {}, is now {}", o.key, old(&o.key), o.value))
            .unwrap_or_else(|| "the package records options this bake does not know".into());
        return stale(why);
    }
    if meta.sources.len() != inputs.len() {
        return stale(format!(
            "{} frames were baked, {} are input now",
            meta.sources.len(),
            inputs.len()
        ));
    }
    for (i, (s, p)) in meta.sources.iter().zip(inputs).enumerate() {
        if p.file_name().map(|n| n.to_string_lossy()).as_deref() != Some(s.name.as_str()) {
            return stale(format!("frame {i} was {}, is now {}", s.name, p.display()));
        }
    }
    let changed =
        meta.sources
            .par_iter()
            .zip(inputs)
            .find_map_first(|(s, p)| match source_hash_file(p) {
                Ok(h) if h == s.hash => None,
                Ok(_) => Some(format!("{} changed", p.display())),
                Err(e) => Some(format!("{} cannot be read ({e})", p.display())),
            });
    match changed {
        Some(why) => stale(why),
        None => Freshness::UpToDate {
            frames: inputs.len(),
            package_bytes: pkg.file_len(),
        },
    }
}

/// Sets the modification time of `path` to now (without changing its bytes).
pub fn touch(path: &Path) -> Result<(), cloudloop_format::Error> {
    let now = SystemTime::now();
    // The owner may set the time through a read-only descriptor; others need write access.
    let set = |f: std::fs::File| f.set_modified(now);
    std::fs::File::open(path)
        .and_then(set)
        .or_else(|_| {
            std::fs::File::options()
                .write(true)
                .open(path)
                .and_then(set)
        })
        .map_err(|source| cloudloop_format::Error::Io {
            path: path.to_path_buf(),
            action: "cannot update the modification time of the package",
            source,
        })
}

/// Build-step failures.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StepError {
    #[error(transparent)]
    Bake(#[from] BakeError),
    #[error(transparent)]
    Depfile(#[from] DepfileError),
    #[error(transparent)]
    Format(#[from] cloudloop_format::Error),
}

/// One run of the bake as a build step.
#[derive(Debug, Clone, Copy)]
pub struct BuildStep<'a> {
    /// The package (`-o`), spelled as given: it is the depfile's target.
    pub output: &'a Path,
    /// `--depfile`.
    pub depfile: Option<&'a Path>,
    /// `--if-changed`: bake only when [`check`] finds the package stale.
    pub if_changed: bool,
    /// With `if_changed`: touch an up-to-date package (make needs it; ninja with `restat = 1`
    /// does not, and then skips the package's dependents).
    pub touch: bool,
    /// The inputs as given (files, folders, globs), for the folders the depfile lists.
    pub patterns: &'a [String],
    /// The frame files they expand to, in order.
    pub inputs: &'a [PathBuf],
}

/// What a [`BuildStep`] did.
#[derive(Debug, Clone)]
pub enum Outcome {
    /// `--if-changed` found the package up to date: nothing baked (its time touched unless
    /// [`BuildStep::touch`] is false).
    UpToDate { frames: usize, package_bytes: u64 },
    /// Baked; `reason` is what `--if-changed` found stale (`None` without `--if-changed`).
    Baked {
        summary: Box<BakeSummary>,
        reason: Option<String>,
    },
}

impl BuildStep<'_> {
    /// The depfile's prerequisites: every input, then every folder the expansion listed.
    pub fn prerequisites(&self) -> Vec<PathBuf> {
        let mut p = self.inputs.to_vec();
        p.extend(expanded_folders(self.patterns));
        p
    }

    /// Checks (with `if_changed`), bakes when needed, touches or writes the package, writes the
    /// depfile. The depfile is rendered and its path checked first, so a path it cannot spell or
    /// a place it cannot be written fails before any work.
    /// `say` receives the one-line reason for a bake that `--if-changed` decided on.
    pub fn run(
        &self,
        opts: &BakeOptions,
        obs: &dyn Observer,
        say: &dyn Fn(&str),
    ) -> Result<Outcome, StepError> {
        let prerequisites = self.prerequisites();
        let dep = match self.depfile {
            Some(d) => {
                depfile::check_distinct(d, self.output, self.inputs)?;
                // An unusable depfile path (missing folder, a folder, a device) fails now.
                cloudloop_format::atomic::check_target(d)?;
                Some((d, depfile::render(d, self.output, &prerequisites)?))
            }
            None => None,
        };
        self.warn_about_loops(&prerequisites, obs);
        let write_dep = || -> Result<(), StepError> {
            if let Some((d, text)) = &dep {
                depfile::write(d, text, self.output, self.inputs)?;
            }
            Ok(())
        };
        let mut reason = None;
        if self.if_changed {
            match check(self.output, self.inputs, opts) {
                Freshness::UpToDate {
                    frames,
                    package_bytes,
                } => {
                    if self.touch {
                        touch(self.output)?;
                    }
                    write_dep()?;
                    return Ok(Outcome::UpToDate {
                        frames,
                        package_bytes,
                    });
                }
                Freshness::Stale(why) => {
                    say(&format!("baking {}: {why}", self.output.display()));
                    reason = Some(why);
                }
            }
        }
        let summary = pipeline::bake(self.inputs, self.output, opts, obs)?;
        write_dep()?;
        Ok(Outcome::Baked {
            summary: Box::new(summary),
            reason,
        })
    }

    /// A package or depfile written into a folder the depfile lists changes that folder's time
    /// on every run, so the build system would re-run the bake forever: say so.
    fn warn_about_loops(&self, prerequisites: &[PathBuf], obs: &dyn Observer) {
        if self.depfile.is_none() {
            return;
        }
        let canon = |p: &Path| std::fs::canonicalize(p).ok();
        let folder = |p: &Path| match p.parent() {
            Some(d) if !d.as_os_str().is_empty() => canon(d),
            _ => canon(Path::new(".")),
        };
        let folders: Vec<_> = prerequisites
            .iter()
            .filter(|p| p.is_dir())
            .filter_map(|p| canon(p))
            .collect();
        for out in [Some(self.output), self.depfile].into_iter().flatten() {
            if let Some(f) = folder(out).filter(|f| folders.contains(f)) {
                obs.warn(&format!(
                    "{} is written into the input folder {}: the depfile lists that folder, so \
                     the build system will re-run the bake every time (write outputs elsewhere)",
                    out.display(),
                    f.display()
                ));
            }
        }
    }
}

/// `--json` when up to date.
#[derive(Debug, Serialize)]
struct UpToDateReport<'a> {
    output: &'a Path,
    up_to_date: bool,
    frames: usize,
    package_bytes: u64,
    inputs: &'a [PathBuf],
}

impl Outcome {
    /// The `--json` object: the bake summary (when baked) plus `up_to_date`, `inputs` and, for a
    /// bake `--if-changed` decided on, `reason`.
    pub fn to_json(
        &self,
        output: &Path,
        inputs: &[PathBuf],
    ) -> serde_json::Result<serde_json::Value> {
        match self {
            Outcome::UpToDate {
                frames,
                package_bytes,
            } => serde_json::to_value(UpToDateReport {
                output,
                up_to_date: true,
                frames: *frames,
                package_bytes: *package_bytes,
                inputs,
            }),
            Outcome::Baked { summary, reason } => {
                let mut v = serde_json::to_value(summary)?;
                if let Some(o) = v.as_object_mut() {
                    o.insert("up_to_date".into(), false.into());
                    o.insert("inputs".into(), serde_json::to_value(inputs)?);
                    if let Some(r) = reason {
                        o.insert("reason".into(), r.clone().into());
                    }
                }
                Ok(v)
            }
        }
    }
}
