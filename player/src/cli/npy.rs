//! `.npy` output (C order, little-endian).

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use anyhow::{Context, Result};
use npyz::WriterBuilder;

/// Write `data` as an array of `shape` (slowest axis first) to `path`.
pub fn write<T>(path: &Path, shape: &[u64], data: &[T]) -> Result<()>
where
    T: npyz::AutoSerialize + npyz::Serialize + Copy,
{
    let ctx = || format!("cannot write {}", path.display());
    let file = File::create(path).with_context(ctx)?;
    let mut w = npyz::WriteOptions::<T>::new()
        .default_dtype()
        .shape(shape)
        .writer(BufWriter::with_capacity(1 << 20, file))
        .begin_nd()
        .with_context(ctx)?;
    w.extend(data.iter().copied()).with_context(ctx)?;
    w.finish().with_context(ctx)
}

/// numpy shape (nz, ny, nx) of a grid with dims [nx, ny, nz].
pub fn zyx(dims: [usize; 3]) -> [u64; 3] {
    [dims[2] as u64, dims[1] as u64, dims[0] as u64]
}
