//! `cloudloop.Player` (an endless iterator) and `cloudloop.Frame`.

use std::sync::{Arc, Mutex};

use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;

use cloudloop_format::{ChannelInfo, ChannelKind, Package};
use cloudloop_player::{blend, FrameSpec, Player as RustPlayer};

use crate::arrays::plane_view;
use crate::errors::{error, to_py};

/// An endless, seeded stream of frames (`pkg.player(...)`); iterate it.
#[pyclass(frozen, module = "cloudloop")]
pub(crate) struct Player {
    player: Mutex<RustPlayer>,
    spare: Arc<Spare>,
}

impl Player {
    pub(crate) fn new(p: RustPlayer) -> Player {
        Player {
            player: Mutex::new(p),
            spare: Arc::default(),
        }
    }
}

/// Plane buffers of dropped frames, reused for the copies of later ones and handed to the player
/// in exchange for the blended planes it gives up: a fresh multi-MiB allocation per frame costs
/// its page faults every time (they doubled the per-frame cost of zstd frames at 128^3 in `make
/// bench`).
#[derive(Default)]
struct Spare(Mutex<Vec<Vec<u8>>>);

/// Buffers kept: two planes of a few frames alive at once.
const SPARE_BUFFERS: usize = 8;

impl Spare {
    /// A kept buffer of `len` bytes, or an empty one.
    fn take(&self, len: usize) -> Vec<u8> {
        self.0
            .lock()
            .ok()
            .and_then(|mut v| {
                let i = v.iter().position(|b| b.len() == len)?;
                Some(v.swap_remove(i))
            })
            .unwrap_or_default()
    }
    fn copy_of(&self, bytes: &[u8]) -> Vec<u8> {
        let mut b = self.take(bytes.len());
        if b.len() == bytes.len() {
            b.copy_from_slice(bytes);
        } else {
            b.extend_from_slice(bytes);
        }
        b
    }
    fn give_back(&self, b: Vec<u8>) {
        if let Ok(mut v) = self.0.lock() {
            if v.len() < SPARE_BUFFERS {
                v.push(b);
            }
        }
    }
}

/// Where a frame's quantized plane lives.
enum Plane {
    /// Zero-copy in the package's map: source frame f (a raw package, an unblended frame).
    Map(usize),
    /// The frame's own buffer: a copy of a decoded zstd plane, or a crossfade's blended plane
    /// taken over from the player (`Player::take_blended`, no copy).
    Owned(Vec<u8>),
}

/// A plane of the frame being made, before the player's frame view is released.
enum Pending {
    Map(usize),
    Copy(Vec<u8>),
    /// A blended plane of this many bytes, to take from the player.
    Take(usize),
}

/// One output frame. Its quantized planes are read-only views (`raw_density`,
/// `raw_attenuation`) of the package's map (raw packages, unblended frames: `mapped` is True) or
/// of the frame's own copy; either way they stay valid and unchanged as long as the array lives,
/// whatever the player does next.
#[pyclass(frozen, module = "cloudloop")]
pub(crate) struct Frame {
    spec: FrameSpec,
    pkg: Arc<Package>,
    /// Density, attenuation, skylight (slot 2 only when `sky` is set).
    planes: [Plane; 3],
    channels: [ChannelInfo; 3],
    /// The package channel index of the skylight plane, when the package has one.
    sky: Option<usize>,
    dims: [usize; 3],
    spare: Arc<Spare>,
}

impl Drop for Frame {
    /// The frame's copies go back to its player once nothing views them: the frame is the base
    /// of every array over its planes, so it is dropped only after the last of them.
    fn drop(&mut self) {
        for p in &mut self.planes {
            if let Plane::Owned(b) = std::mem::replace(p, Plane::Map(0)) {
                self.spare.give_back(b);
            }
        }
    }
}

impl Frame {
    fn bytes(&self, py: Python<'_>, c: usize) -> PyResult<&[u8]> {
        let channel = if c == 2 { self.sky.unwrap_or(2) } else { c };
        match &self.planes[c] {
            Plane::Owned(b) => Ok(b),
            Plane::Map(f) => self.pkg.plane_bytes(*f, channel).ok_or_else(|| {
                error(
                    py,
                    format!("{}: frame {f} is not stored raw", self.pkg.path().display()),
                )
            }),
        }
    }

    fn raw<'py>(slf: &Bound<'py, Self>, c: usize) -> PyResult<Bound<'py, PyAny>> {
        let py = slf.py();
        let f = slf.get();
        plane_view(
            slf.clone().into_any(),
            f.bytes(py, c)?,
            f.channels[c].bits,
            f.dims,
        )
    }

    fn dequantized<'py>(&self, py: Python<'py>, c: usize) -> PyResult<Bound<'py, PyAny>> {
        let mut out = vec![0f32; self.dims.iter().product()];
        blend::dequantize(&self.channels[c], self.bytes(py, c)?, &mut out);
        let [x, y, z] = self.dims;
        Ok(PyArray1::from_vec(py, out).reshape([z, y, x])?.into_any())
    }
}

#[pymethods]
impl Frame {
    /// Output frame number l, from 0.
    #[getter]
    fn index(&self) -> u64 {
        self.spec.frame
    }
    /// First source frame shown (weight w).
    #[getter]
    fn a(&self) -> u32 {
        self.spec.a
    }
    /// Second source frame of a crossfade (weight 1 - w), None when unblended.
    #[getter]
    fn b(&self) -> Option<u32> {
        self.spec.b
    }
    /// Weight of `a`: w*V_a + (1-w)*V_b (eq. 2); 1.0 when unblended.
    #[getter]
    fn w(&self) -> f32 {
        self.spec.w
    }
    /// Whether the raw arrays are zero-copy views of the package's memory map.
    #[getter]
    fn mapped(&self) -> bool {
        matches!(self.planes[0], Plane::Map(_))
            && matches!(self.planes[1], Plane::Map(_))
            && (self.sky.is_none() || matches!(self.planes[2], Plane::Map(_)))
    }
    /// Dequantized density, float32 (nz, ny, nx) (a new array per access).
    #[getter]
    fn density<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.dequantized(py, 0)
    }
    /// Dequantized sun attenuation L (eq. 3), float32 (nz, ny, nx).
    #[getter]
    fn attenuation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.dequantized(py, 1)
    }
    /// Dequantized sky visibility S (issue 14), float32 (nz, ny, nx), linearly blended in
    /// crossfades; None for a package without a skylight channel.
    #[getter]
    fn skylight<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.sky.map(|_| self.dequantized(py, 2)).transpose()
    }
    /// Quantized sky visibility as stored, read-only uint8 or uint16 (nz, ny, nx); None
    /// without a skylight channel.
    #[getter]
    fn raw_skylight<'py>(slf: &Bound<'py, Self>) -> PyResult<Option<Bound<'py, PyAny>>> {
        slf.get().sky.map(|_| Frame::raw(slf, 2)).transpose()
    }
    /// Quantized density as stored, read-only uint8 or uint16 (nz, ny, nx), value = q * scale.
    #[getter]
    fn raw_density<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        Frame::raw(slf, 0)
    }
    /// Quantized attenuation as stored, read-only uint8 or uint16 (nz, ny, nx).
    #[getter]
    fn raw_attenuation<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        Frame::raw(slf, 1)
    }
    /// (density scale, attenuation scale): value = stored * scale.
    #[getter]
    fn scales(&self) -> (f32, f32) {
        (self.channels[0].scale, self.channels[1].scale)
    }
    fn __repr__(&self) -> String {
        match self.spec.b {
            Some(b) => format!(
                "<cloudloop.Frame {}: {:.3}*V{} + {:.3}*V{b}>",
                self.spec.frame,
                self.spec.w,
                self.spec.a,
                1.0 - self.spec.w
            ),
            None => format!("<cloudloop.Frame {}: V{}>", self.spec.frame, self.spec.a),
        }
    }
}

#[pymethods]
impl Player {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    /// The next output frame. Raises `cloudloop.Error` for a frame that cannot be produced (a
    /// damaged chunk, the file changed on disk); the stream has moved on, so calling `next`
    /// again tries the next frame.
    fn __next__(&self, py: Python<'_>) -> PyResult<Frame> {
        let mut guard = self
            .player
            .lock()
            .map_err(|_| error(py, "the player failed in another thread"))?;
        let player: &mut RustPlayer = &mut guard;
        let spare = &self.spare;
        let made = py.detach(|| {
            let pkg = player.shared_package().clone();
            let sky = pkg.meta().channel_index(ChannelKind::Skylight);
            let f = player.next_frame()?;
            let blended = f.spec.is_crossfade();
            // A plane in the map is viewed there; a crossfade's blended planes are taken over from
            // the player below, without a copy; a decoded plane is copied.
            let plane = |c: usize, bytes: &[u8]| {
                let in_map = !blended
                    && pkg
                        .plane_bytes(f.spec.a as usize, c)
                        .is_some_and(|m| std::ptr::eq(m.as_ptr(), bytes.as_ptr()));
                if in_map {
                    Pending::Map(f.spec.a as usize)
                } else if blended {
                    Pending::Take(bytes.len())
                } else {
                    Pending::Copy(spare.copy_of(bytes))
                }
            };
            let third = match (sky, f.skylight) {
                (Some(c), Some(bytes)) => plane(c, bytes),
                _ => Pending::Map(0),
            };
            let pending = [plane(0, f.density), plane(1, f.attenuation), third];
            let (spec, dims) = (f.spec, f.dims);
            let channels = [
                f.density_channel,
                f.attenuation_channel,
                f.skylight_channel.unwrap_or(f.attenuation_channel),
            ];
            let mut planes = [Plane::Map(0), Plane::Map(0), Plane::Map(0)];
            for (slot, (p, out)) in pending.into_iter().zip(&mut planes).enumerate() {
                *out = match p {
                    Pending::Map(f) => Plane::Map(f),
                    Pending::Copy(b) => Plane::Owned(b),
                    Pending::Take(len) => {
                        let mut b = spare.take(len);
                        if !player.take_blended(slot, &mut b) {
                            return Err(cloudloop_player::PlayerError::Stopped {
                                path: pkg.path().to_path_buf(),
                                reason: format!("frame {}: blended plane {slot} lost", spec.frame),
                            });
                        }
                        Plane::Owned(b)
                    }
                };
            }
            Ok(Frame {
                spec,
                planes,
                sky,
                channels,
                dims,
                pkg,
                spare: spare.clone(),
            })
        });
        made.map_err(|e| to_py(py, &e))
    }
}
