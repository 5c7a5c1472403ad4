//! `cloudloop.Package`: an open, validated package.

use std::sync::Arc;

use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;

use cloudloop_format::{Inspection, Package as Pkg, TransitionsExport};
use cloudloop_player::{BlendMode, Player as RustPlayer, PlayerOptions};

use crate::errors::{error, to_py};
use crate::json_to_py;
use crate::player::Player;

/// An open, validated package (`cloudloop.open(path)`).
#[pyclass(frozen, module = "cloudloop")]
pub(crate) struct Package {
    pkg: Arc<Pkg>,
}

impl Package {
    pub(crate) fn new(pkg: Arc<Pkg>) -> Package {
        Package { pkg }
    }
}

/// Channel index of "density", "attenuation" or "skylight" in `pkg`.
pub(crate) fn channel_index(py: Python<'_>, pkg: &Pkg, name: &str) -> PyResult<usize> {
    match name {
        "density" => Ok(0),
        "attenuation" => Ok(1),
        "skylight" => pkg
            .meta()
            .channel_index(cloudloop_format::ChannelKind::Skylight)
            .ok_or_else(|| {
                error(
                    py,
                    format!(
                        "{}: the package has no skylight channel (bake it with skylight=N)",
                        pkg.path().display()
                    ),
                )
            }),
        other => Err(error(
            py,
            format!("channel {other:?} is not \"density\", \"attenuation\" or \"skylight\""),
        )),
    }
}

#[pymethods]
impl Package {
    /// The `inspect --json` report as a dict.
    #[getter]
    fn info(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        json_to_py(py, &Inspection::of(&self.pkg))
    }

    /// Source frames n.
    #[getter]
    fn frames(&self) -> usize {
        self.pkg.frames()
    }

    /// Voxels (nx, ny, nz), as `info["dims"]`; frame arrays have shape (nz, ny, nx).
    #[getter]
    fn dims(&self) -> (usize, usize, usize) {
        let [x, y, z] = self.pkg.dims();
        (x, y, z)
    }

    /// The path the package was opened from.
    #[getter]
    fn path(&self) -> String {
        self.pkg.path().display().to_string()
    }

    /// The distance matrix D (eq. 1) as float64 (n, n).
    fn distances<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let n = self.pkg.frames();
        let d = PyArray1::from_vec(py, self.pkg.distances());
        Ok(d.reshape([n, n])?.into_any())
    }

    /// The transition table as `cloudloop-play export --transitions` writes it.
    fn transitions(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        json_to_py(py, &TransitionsExport::of(&self.pkg))
    }

    /// Source frame `i` of `channel` dequantized, float32 (nz, ny, nx).
    #[pyo3(signature = (i, channel="density"))]
    fn frame<'py>(&self, py: Python<'py>, i: usize, channel: &str) -> PyResult<Bound<'py, PyAny>> {
        let c = channel_index(py, &self.pkg, channel)?;
        let n = self.pkg.frames();
        if i >= n {
            return Err(error(
                py,
                format!(
                    "{}: frame {i} does not exist (the package has frames 0..{n})",
                    self.pkg.path().display()
                ),
            ));
        }
        let pkg = &self.pkg;
        let values = py
            .detach(|| cloudloop_player::player::source_plane_f32(pkg, i, c))
            .map_err(|e| to_py(py, &e))?;
        let [x, y, z] = pkg.dims();
        Ok(PyArray1::from_vec(py, values)
            .reshape([z, y, x])?
            .into_any())
    }

    /// Check every checksum and decode every chunk; raises `cloudloop.Error` listing the damage.
    /// Returns {"sections_checked", "chunks_checked", "bytes_checked"} when intact.
    fn verify(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        let pkg = &self.pkg;
        let rep = py.detach(|| pkg.verify()).map_err(|e| to_py(py, &e))?;
        if !rep.is_intact() {
            let lines: Vec<String> = rep
                .damage
                .iter()
                .map(|d| format!("{} (bytes {}..{}): {}", d.what, d.offset, d.end, d.reason))
                .collect();
            return Err(error(
                py,
                format!(
                    "{}: damaged: {} place(s): {}",
                    pkg.path().display(),
                    lines.len(),
                    lines.join("; ")
                ),
            ));
        }
        let summary = serde_json::json!({
            "sections_checked": rep.sections_checked,
            "chunks_checked": rep.chunks_checked,
            "bytes_checked": rep.bytes_checked,
        });
        json_to_py(py, &summary)
    }

    /// An endless, seeded player: iterate it for frames. Same package, seed, start and blend
    /// give the same frames as `cloudloop-play stream`.
    #[pyo3(signature = (seed=0, start=0, blend="linear", threads=0))]
    fn player(
        &self,
        py: Python<'_>,
        seed: u64,
        start: u32,
        blend: &str,
        threads: usize,
    ) -> PyResult<Player> {
        let blend = match blend {
            "linear" => BlendMode::Linear,
            "exact" => BlendMode::Exact,
            other => {
                return Err(error(
                    py,
                    format!("blend {other:?} is not \"linear\" or \"exact\""),
                ))
            }
        };
        let opts = PlayerOptions {
            seed,
            start,
            blend,
            threads,
            ..PlayerOptions::default()
        };
        let p = RustPlayer::from_shared(self.pkg.clone(), opts).map_err(|e| to_py(py, &e))?;
        Ok(Player::new(p))
    }

    fn __repr__(&self) -> String {
        let [x, y, z] = self.pkg.dims();
        format!(
            "<cloudloop.Package {:?}: {} frames of {x}x{y}x{z}>",
            self.path(),
            self.pkg.frames()
        )
    }
}
