//! Quantization of the frame channels (density, attenuation, skylight) for the package.
//!
//! `value = q * scale`, q an unsigned 8- or 16-bit integer (little-endian), rounded to nearest.
//! Density uses one scale for the whole sequence (max density / qmax), so that blending two
//! quantized frames is blending the densities; attenuation L ∈ [0, 1] and sky visibility
//! S ∈ [0, 1] use scale 1 / qmax.

use cloudloop_format::{ChannelInfo, ChannelKind};

/// Channel description for density with the sequence's maximum density.
pub fn density_channel(bits: u8, max_density: f32) -> ChannelInfo {
    let qmax = ((1u32 << bits) - 1) as f32;
    let mut scale = if max_density > 0.0 && max_density.is_finite() {
        max_density / qmax
    } else {
        1.0 / qmax
    };
    // Rounding up near f32::MAX could make the top code decode to infinity (which the format
    // refuses): step down to the largest scale whose top code is finite.
    while !(scale * qmax).is_finite() {
        scale = f32::from_bits(scale.to_bits() - 1);
    }
    ChannelInfo {
        kind: ChannelKind::Density,
        bits,
        scale,
    }
}

/// Channel description for attenuation L ∈ [0, 1].
pub fn attenuation_channel(bits: u8) -> ChannelInfo {
    ChannelInfo {
        kind: ChannelKind::Attenuation,
        bits,
        scale: 1.0 / ((1u32 << bits) - 1) as f32,
    }
}

/// Channel description for sky visibility S ∈ [0, 1] (quantized like the attenuation).
pub fn skylight_channel(bits: u8) -> ChannelInfo {
    ChannelInfo {
        kind: ChannelKind::Skylight,
        ..attenuation_channel(bits)
    }
}

/// Quantize `values` into `out` (`values.len() * bytes_per_voxel` bytes).
pub fn quantize_into(values: &[f32], ch: &ChannelInfo, out: &mut [u8]) {
    let inv = 1.0 / ch.scale;
    let qmax = ch.qmax() as f32;
    let q = |v: f32| (v * inv + 0.5).clamp(0.0, qmax) as u32;
    match ch.bytes_per_voxel() {
        1 => {
            assert_eq!(out.len(), values.len(), "quantize_into: output length");
            for (o, &v) in out.iter_mut().zip(values) {
                *o = q(v) as u8;
            }
        }
        _ => {
            assert_eq!(out.len(), values.len() * 2, "quantize_into: output length");
            for (o, &v) in out.chunks_exact_mut(2).zip(values) {
                o.copy_from_slice(&(q(v) as u16).to_le_bytes());
            }
        }
    }
}

/// Inverse of [`quantize_into`].
pub fn dequantize_into(bytes: &[u8], ch: &ChannelInfo, out: &mut [f32]) {
    match ch.bytes_per_voxel() {
        1 => {
            for (o, &b) in out.iter_mut().zip(bytes) {
                *o = b as f32 * ch.scale;
            }
        }
        _ => {
            for (o, b) in out.iter_mut().zip(bytes.chunks_exact(2)) {
                *o = u16::from_le_bytes([b[0], b[1]]) as f32 * ch.scale;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn density_scale_top_code_stays_finite() {
        for bits in [8, 16] {
            for max in [f32::MAX, 3e38, 1.0] {
                let c = density_channel(bits, max);
                let top = c.scale * ((1u32 << bits) - 1) as f32;
                assert!(
                    top.is_finite() && top <= max * 1.000001,
                    "{bits} {max}: {top}"
                );
            }
        }
    }

    #[test]
    fn round_trip_error_is_at_most_half_a_step() {
        for bits in [8u8, 16] {
            let ch = density_channel(bits, 3.0);
            let vals: Vec<f32> = (0..1000).map(|i| i as f32 * 0.003).collect();
            let mut q = vec![0u8; vals.len() * ch.bytes_per_voxel()];
            quantize_into(&vals, &ch, &mut q);
            let mut back = vec![0f32; vals.len()];
            dequantize_into(&q, &ch, &mut back);
            for (a, b) in vals.iter().zip(&back) {
                assert!(
                    (a - b).abs() <= ch.scale * 0.5 + 1e-6,
                    "{bits} bits: {a} -> {b}"
                );
            }
            assert_eq!(back[0], 0.0);
        }
        let l = attenuation_channel(8);
        let mut q = [0u8; 3];
        quantize_into(&[0.0, 1.0, 2.0], &l, &mut q);
        assert_eq!(q, [0, 255, 255], "clamped to qmax");
    }
}
