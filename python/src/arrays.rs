//! Read-only numpy views of quantized planes owned by Rust objects (this crate's only `unsafe`).

use numpy::ndarray::ArrayView1;
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A read-only array of shape (nz, ny, nx) over `bytes`: uint8, or little-endian uint16 when
/// `bits` is 16. `owner` owns `bytes` (directly, or through the `Arc` of the package whose map
/// they lie in) and never changes or frees them while it lives; the array holds `owner` as its
/// numpy base, so the view stays valid as long as the array does.
pub(crate) fn plane_view<'py>(
    owner: Bound<'py, PyAny>,
    bytes: &[u8],
    bits: u8,
    dims: [usize; 3],
) -> PyResult<Bound<'py, PyAny>> {
    let py = owner.py();
    let view = ArrayView1::from(bytes);
    // SAFETY: `bytes` belongs to `owner`, is immutable for `owner`'s whole life and is never
    // reallocated (a frame's own boxed copy, or a memory map kept open by the package `Arc` the
    // frame holds); `owner` becomes the array's base, so it outlives the array. The array is made
    // read-only below before anyone sees it.
    let arr = unsafe { PyArray1::<u8>::borrow_from_array(&view, owner) };
    let kw = PyDict::new(py);
    kw.set_item("write", false)?;
    arr.call_method("setflags", (), Some(&kw))?;
    let arr = if bits == 16 {
        arr.call_method1("view", ("<u2",))?
    } else {
        arr.into_any()
    };
    arr.call_method1("reshape", ((dims[2], dims[1], dims[0]),))
}
