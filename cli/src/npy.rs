//! `.npy` output through npyz (C order, little-endian, the type's default dtype), atomic.

use std::path::Path;

use anyhow::{Context, Result};
use npyz::WriterBuilder;

use crate::output::OutputFile;

/// Writes `data` as an array of `shape` (slowest axis first) to `path`, atomically.
pub fn write_npy<T>(path: impl AsRef<Path>, shape: &[u64], data: &[T]) -> Result<()>
where
    T: npyz::AutoSerialize + npyz::Serialize + Copy,
{
    let path = path.as_ref();
    let ctx = || format!("cannot write {}", path.display());
    let mut file = OutputFile::create(path)?;
    {
        let mut w = npyz::WriteOptions::<T>::new()
            .default_dtype()
            .shape(shape)
            .writer(&mut file)
            .begin_nd()
            .with_context(ctx)?;
        w.extend(data.iter().copied()).with_context(ctx)?;
        w.finish().with_context(ctx)?;
    }
    file.commit()?;
    Ok(())
}

/// numpy shape `(nz, ny, nx)` of a grid with dims `[nx, ny, nz]` (x fastest).
pub fn zyx(dims: [usize; 3]) -> [u64; 3] {
    [dims[2] as u64, dims[1] as u64, dims[0] as u64]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zyx_c_order_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("frame_0000.npy");
        let dims = [4, 3, 2];
        let data: Vec<f32> = (0..24).map(|i| i as f32 * 0.5).collect();
        write_npy(&path, &zyx(dims), &data).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
        assert_eq!(npy.shape(), &[2, 3, 4]);
        assert_eq!(npy.order(), npyz::Order::C);
        assert_eq!(npy.dtype(), npyz::DType::Plain("<f4".parse().unwrap()));
        let back: Vec<f32> = npy.into_vec().unwrap();
        assert_eq!(back, data);
        let d = [1.0f64, 2.0, 3.0, 4.0];
        write_npy(dir.path().join("d.npy"), &[2, 2], &d).unwrap();
        let bytes = std::fs::read(dir.path().join("d.npy")).unwrap();
        let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
        assert_eq!(npy.dtype(), npyz::DType::Plain("<f8".parse().unwrap()));
        // A shape that does not match the data: an error naming the file, no file left.
        let bad = dir.path().join("bad.npy");
        let err = write_npy(&bad, &[5], &data[..3]).unwrap_err();
        assert!(crate::message(&err).contains("bad.npy"));
        assert!(!bad.exists());
    }
}
