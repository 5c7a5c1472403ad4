//! Image values: the tone map, linear to 8-bit sRGB, and the PSNR and SSIM used to compare
//! renderings.

use crate::settings::ToneMap;
use crate::RenderError;

/// Krzysztof Narkowicz's fit of the ACES filmic tone curve ("ACES Filmic Tone Mapping Curve",
/// 2015): `x (2.51 x + 0.03) / (x (2.43 x + 0.59) + 0.14)`, clamped to `[0, 1]`. It maps 0 to
/// 0, has a toe below about 0.1 and a soft shoulder that reaches 1 only at infinity (0.8 at
/// x ≈ 1), so bright sunlit tops keep their shape instead of clipping.
pub fn aces_fitted(x: f32) -> f32 {
    let x = if x.is_nan() { 0.0 } else { x.max(0.0) };
    ((x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14)).clamp(0.0, 1.0)
}

/// A linear value (exposure applied) through the tone map, then to an 8-bit sRGB code.
pub fn display_to_srgb8(v: f32, tone: ToneMap) -> u8 {
    match tone {
        ToneMap::AcesFitted => linear_to_srgb8(aces_fitted(v)),
        ToneMap::Clamp => linear_to_srgb8(v),
    }
}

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

/// The structural similarity index (Wang, Bovik, Sheikh, Simoncelli, *Image Quality
/// Assessment: From Error Visibility to Structural Similarity*, IEEE TIP 2004) of two images of
/// `width × height` pixels with `channels` interleaved channels, values in `[0, peak]`: the
/// paper's 11 × 11 Gaussian window (σ = 1.5), `K1 = 0.01`, `K2 = 0.03`, evaluated at every
/// pixel whose window lies inside the image, per channel, and averaged (the mean SSIM). 1 for
/// identical images. An error for mismatched lengths or an image smaller than the window.
pub fn ssim(
    a: &[f32],
    b: &[f32],
    width: usize,
    height: usize,
    channels: usize,
    peak: f64,
) -> Result<f64, RenderError> {
    const R: usize = 5;
    let n = width * height * channels;
    if a.len() != n || b.len() != n || channels == 0 {
        return Err(RenderError::BufferSize {
            what: "ssim operand",
            expected: n,
            got: if a.len() != n { a.len() } else { b.len() },
        });
    }
    if width < 2 * R + 1 || height < 2 * R + 1 || !(peak.is_finite() && peak > 0.0) {
        return Err(RenderError::InvalidSettings(format!(
            "ssim needs an image of at least 11x11 pixels and a positive peak (got {width}x{height}, peak {peak})"
        )));
    }
    let mut w = [0f64; 2 * R + 1];
    for (i, v) in w.iter_mut().enumerate() {
        let d = i as f64 - R as f64;
        *v = (-d * d / (2.0 * 1.5 * 1.5)).exp();
    }
    let norm: f64 = w.iter().sum();
    w.iter_mut().for_each(|v| *v /= norm);
    let (c1, c2) = ((0.01 * peak).powi(2), (0.03 * peak).powi(2));
    // Separable filtering of the five moments: horizontal pass into rows, then vertical.
    let (ow, oh) = (width - 2 * R, height - 2 * R);
    let mut total = 0f64;
    let mut rows = vec![[0f64; 5]; ow * height];
    for c in 0..channels {
        let px = |img: &[f32], x: usize, y: usize| f64::from(img[(x + width * y) * channels + c]);
        for y in 0..height {
            for x in 0..ow {
                let mut m = [0f64; 5];
                for (k, wk) in w.iter().enumerate() {
                    let (u, v) = (px(a, x + k, y), px(b, x + k, y));
                    m[0] += wk * u;
                    m[1] += wk * v;
                    m[2] += wk * u * u;
                    m[3] += wk * v * v;
                    m[4] += wk * u * v;
                }
                rows[x + ow * y] = m;
            }
        }
        for y in 0..oh {
            for x in 0..ow {
                let mut m = [0f64; 5];
                for (k, wk) in w.iter().enumerate() {
                    let r = rows[x + ow * (y + k)];
                    for j in 0..5 {
                        m[j] += wk * r[j];
                    }
                }
                let (mu_a, mu_b) = (m[0], m[1]);
                let va = m[2] - mu_a * mu_a;
                let vb = m[3] - mu_b * mu_b;
                let cov = m[4] - mu_a * mu_b;
                total += ((2.0 * mu_a * mu_b + c1) * (2.0 * cov + c2))
                    / ((mu_a * mu_a + mu_b * mu_b + c1) * (va + vb + c2));
            }
        }
    }
    Ok(total / (ow * oh * channels) as f64)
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
    fn ssim_values() {
        let (w, h) = (24, 20);
        let img: Vec<f32> = (0..w * h)
            .map(|i| (((i % w) as f32 * 0.7).sin() * ((i / w) as f32 * 0.3).cos()).abs())
            .collect();
        assert!((ssim(&img, &img, w, h, 1, 1.0).unwrap() - 1.0).abs() < 1e-12);
        // Constant images x and y: only the luminance term is left,
        // (2xy + C1) / (x² + y² + C1).
        let (x, y) = (0.3f32, 0.5f32);
        let (a, b) = (vec![x; w * h * 3], vec![y; w * h * 3]);
        let c1 = 0.01f64 * 0.01;
        let (x, y) = (f64::from(x), f64::from(y));
        let want = (2.0 * x * y + c1) / (x * x + y * y + c1);
        assert!((ssim(&a, &b, w, h, 3, 1.0).unwrap() - want).abs() < 1e-6);
        // Noise lowers it, more noise lowers it more; a gain alone changes structure little.
        let noisy = |amp: f32| -> Vec<f32> {
            img.iter()
                .enumerate()
                .map(|(i, v)| v + amp * (((i * 7919) % 13) as f32 / 13.0 - 0.5))
                .collect()
        };
        let s1 = ssim(&img, &noisy(0.05), w, h, 1, 1.0).unwrap();
        let s2 = ssim(&img, &noisy(0.3), w, h, 1, 1.0).unwrap();
        assert!(1.0 > s1 && s1 > s2, "{s1} {s2}");
        assert!(ssim(&img, &img[1..], w, h, 1, 1.0).is_err());
        assert!(ssim(&img[..100], &img[..100], 10, 10, 1, 1.0).is_err());
    }

    #[test]
    fn aces_fitted_curve() {
        assert_eq!(aces_fitted(0.0), 0.0);
        assert_eq!(aces_fitted(f32::NAN), 0.0);
        assert_eq!(aces_fitted(-1.0), 0.0);
        // Narkowicz's curve: 0.8 at 1, monotone, saturating.
        assert!(
            (aces_fitted(1.0) - 0.8037).abs() < 1e-3,
            "{}",
            aces_fitted(1.0)
        );
        let mut prev = 0.0;
        for i in 1..200 {
            let v = aces_fitted(i as f32 * 0.1);
            assert!(v >= prev);
            prev = v;
        }
        assert!(aces_fitted(100.0) > 0.99);
        assert_eq!(display_to_srgb8(2.0, ToneMap::Clamp), 255);
        assert!(display_to_srgb8(2.0, ToneMap::AcesFitted) < 255);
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
