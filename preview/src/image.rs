//! Image values: linear to 8-bit sRGB, and the PSNR used to compare renderings.

use crate::RenderError;

/// Linear value to an 8-bit sRGB code (clamped to `[0, 1]` first).
pub fn linear_to_srgb8(v: f32) -> u8 {
    let v = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) };
    let s = if v <= 0.003_130_8 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5) as u8
}

/// Values a PSNR can be computed over, with their peak value.
pub trait PsnrSample: Copy {
    /// The peak signal value (255 for `u8`, 1 for linear `f32`).
    const PEAK: f64;
    /// The value as `f64`.
    fn to_f64(self) -> f64;
}

impl PsnrSample for u8 {
    const PEAK: f64 = 255.0;
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
}

impl PsnrSample for f32 {
    const PEAK: f64 = 1.0;
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
}

/// Peak signal-to-noise ratio `10 log10(peak² / MSE)` in dB (peak 255 for `u8`, 1 for `f32`;
/// `f32` values are clamped to `[0, 1]` first, as a display would). Infinite for identical
/// inputs; an error for different or zero lengths.
pub fn psnr<T: PsnrSample>(a: &[T], b: &[T]) -> Result<f64, RenderError> {
    if a.len() != b.len() || a.is_empty() {
        return Err(RenderError::BufferSize {
            what: "psnr operand",
            expected: a.len(),
            got: b.len(),
        });
    }
    let clamp = |v: f64| {
        if T::PEAK == 1.0 {
            v.clamp(0.0, 1.0)
        } else {
            v
        }
    };
    let se: f64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| {
            let d = clamp(x.to_f64()) - clamp(y.to_f64());
            d * d
        })
        .sum();
    let mse = se / a.len() as f64;
    Ok(if mse == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (T::PEAK * T::PEAK / mse).log10()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn psnr_values() {
        let a = [0u8, 10, 200, 255];
        assert_eq!(psnr(&a, &a).unwrap(), f64::INFINITY);
        let b = [1u8, 10, 200, 255];
        // MSE = 1/4 → 10 log10(255² · 4)
        let want = 10.0 * (255.0f64 * 255.0 * 4.0).log10();
        assert!((psnr(&a, &b).unwrap() - want).abs() < 1e-9);
        let x = [0.5f32, 0.5];
        let y = [0.6f32, 0.4];
        assert!((psnr(&x, &y).unwrap() - 20.0).abs() < 1e-4);
    }

    #[test]
    fn srgb_encoding() {
        assert_eq!(linear_to_srgb8(0.0), 0);
        assert_eq!(linear_to_srgb8(1.0), 255);
        assert_eq!(linear_to_srgb8(2.0), 255);
        assert_eq!(linear_to_srgb8(-1.0), 0);
        assert_eq!(linear_to_srgb8(f32::NAN), 0);
        // 18% grey is about 118 in sRGB.
        assert_eq!(linear_to_srgb8(0.18), 118);
    }
}
