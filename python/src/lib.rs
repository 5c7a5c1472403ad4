//! `cloudloop._cloudloop`: the native half of the `cloudloop` Python package (PyO3, abi3).
//!
//! Thin bindings: [`bake`] runs `cloudloop_bake::pipeline::bake`, [`open`] validates a package
//! with `cloudloop_format::Package`, and [`player::Player`] drives `cloudloop_player::Player`.
//! Reports that have a JSON form in the CLI (`bake --json`, `inspect --json`,
//! `export --transitions`) go through serde_json and `json.loads`, so the dict keys are the
//! CLI's by construction. Code map: `errors` (exception types and the mapping of Rust errors),
//! `package` (`Package`), `player` (`Player`, `Frame`), `arrays` (the read-only zero-copy
//! numpy views, this crate's only `unsafe`).

use std::path::PathBuf;
use std::sync::Arc;

use pyo3::prelude::*;
use pyo3::types::PyList;

use cloudloop_bake::incremental::Outcome;
use cloudloop_bake::ingest::expand_inputs;
use cloudloop_bake::pipeline::{self, BakeOptions, Silent};
use cloudloop_format::{atomic::same_file, Codec, OpenOptions, ReadMode};

mod arrays;
mod errors;
mod package;
mod player;

use errors::{error, to_py};

/// Serialise `value` with serde_json and turn it into Python objects with `json.loads`.
pub(crate) fn json_to_py<T: serde::Serialize>(py: Python<'_>, value: &T) -> PyResult<Py<PyAny>> {
    let text = serde_json::to_string(value)
        .map_err(|e| error(py, format!("cannot serialise a report: {e}")))?;
    Ok(py.import("json")?.call_method1("loads", (text,))?.unbind())
}

/// Bake frames into a package, like `cloudloop-bake INPUTS -o OUT --json`, with the CLI's
/// defaults for every option left at None. Returns the bake's `--json` summary as a dict.
#[pyfunction]
#[pyo3(signature = (inputs, out, *, sun=None, extinction=None, interval=None, sigma=None,
                    codec=None, bits=None, grid=None, skylight=None, attenuation_bits=None))]
#[allow(clippy::too_many_arguments)]
fn bake(
    py: Python<'_>,
    inputs: &Bound<'_, PyAny>,
    out: PathBuf,
    sun: Option<[f32; 3]>,
    extinction: Option<f32>,
    interval: Option<usize>,
    sigma: Option<f64>,
    codec: Option<&str>,
    bits: Option<u8>,
    grid: Option<String>,
    skylight: Option<usize>,
    attenuation_bits: Option<u8>,
) -> PyResult<Py<PyAny>> {
    let given: Vec<PathBuf> = match inputs.extract::<PathBuf>() {
        Ok(p) if !inputs.is_instance_of::<PyList>() => vec![p],
        _ => inputs.extract::<Vec<PathBuf>>().map_err(|_| {
            pyo3::exceptions::PyTypeError::new_err(
                "inputs must be a path or a list of paths (files, folders or glob patterns)",
            )
        })?,
    };
    let mut patterns = Vec::with_capacity(given.len());
    for p in &given {
        let s = p
            .to_str()
            .ok_or_else(|| error(py, format!("{}: the path is not valid UTF-8", p.display())))?;
        patterns.push(s.to_owned());
    }
    let inputs = expand_inputs(&patterns).map_err(|e| to_py(py, &e))?;
    if let Some(i) = inputs.iter().find(|i| same_file(i, &out)) {
        return Err(error(
            py,
            format!(
                "{}: the output is also an input ({})",
                out.display(),
                i.display()
            ),
        ));
    }
    let mut opts = BakeOptions::default();
    if let Some(g) = grid {
        opts.grid = g;
    }
    if let Some(s) = sun {
        opts.sun = s;
    }
    if let Some(k) = extinction {
        opts.extinction = Some(k);
    }
    if let Some(m) = interval {
        opts.transition.interval = m;
    }
    if let Some(s) = sigma {
        opts.transition.sigma_factor = s;
    }
    if let Some(b) = bits {
        opts.bits = b;
    }
    if let Some(n) = skylight {
        opts.skylight = n;
    }
    opts.attenuation_bits = attenuation_bits;
    opts.codec = match codec {
        None | Some("zstd") => Codec::Zstd,
        Some("raw") => Codec::Raw,
        Some(other) => {
            return Err(error(
                py,
                format!("codec {other:?} is not \"zstd\" or \"raw\""),
            ))
        }
    };
    let summary = py
        .detach(|| pipeline::bake(&inputs, &out, &opts, &Silent))
        .map_err(|e| to_py(py, &e))?;
    // The same JSON as `cloudloop-bake --json` (up_to_date, inputs included).
    let report = Outcome::Baked {
        summary: Box::new(summary),
        reason: None,
    }
    .to_json(&out, &inputs)
    .map_err(|e| {
        error(
            py,
            format!("{}: cannot encode the summary: {e}", out.display()),
        )
    })?;
    json_to_py(py, &report)
}

/// Open and validate a package. `mode="map"` (default) memory-maps it; `mode="read"` reads the
/// whole file into memory (see the README for what a truncation does in each mode).
#[pyfunction]
#[pyo3(signature = (path, *, mode="map"))]
fn open(py: Python<'_>, path: PathBuf, mode: &str) -> PyResult<package::Package> {
    let mode = match mode {
        "map" => ReadMode::Map,
        "read" => ReadMode::Read,
        other => {
            return Err(error(
                py,
                format!("mode {other:?} is not \"map\" or \"read\""),
            ))
        }
    };
    if mode == ReadMode::Map {
        // A mapped file truncated by someone else raises SIGBUS when a view of it is read:
        // make sure that prints a traceback instead of ending the interpreter silently.
        let fh = py.import("faulthandler")?;
        if !fh.call_method0("is_enabled")?.is_truthy()? {
            fh.call_method0("enable")?;
        }
    }
    let pkg = py
        .detach(|| {
            cloudloop_format::Package::open_with(
                &path,
                OpenOptions {
                    mode,
                    ..OpenOptions::default()
                },
            )
        })
        .map_err(|e| to_py(py, &e))?;
    Ok(package::Package::new(Arc::new(pkg)))
}

#[pymodule]
fn _cloudloop(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::register(m)?;
    m.add_function(wrap_pyfunction!(bake, m)?)?;
    m.add_function(wrap_pyfunction!(open, m)?)?;
    m.add_class::<package::Package>()?;
    m.add_class::<player::Player>()?;
    m.add_class::<player::Frame>()?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
