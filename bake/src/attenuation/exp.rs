//! The vectorisable exponential of [`super::attenuation`].

/// `e^(-x)` for `f32`, vectorisable (no libm call). With `z = -x` clamped to [-87.3, 88]:
/// `n = round(z·log₂e)`, `r = z - n·ln2` (ln 2 split in two parts, Cody-Waite, so `r` is accurate),
/// `e^r` by its degree-7 Taylor polynomial (|r| ≤ 0.35), times `2^n` built from the exponent bits.
/// Relative error < 5e-7; exactly 1 at `x = 0`; about 1e-38 instead of 0 beyond x ≈ 87.
/// The same operations on every ISA (no FMA: Rust never contracts), so bit-identical results;
/// the sweep applies it to each voxel row inside its per-ISA kernel.
#[inline(always)]
pub(crate) fn exp_neg(x: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5·2^23: adding it rounds to an integer
    const LN2_HI: f32 = 0.693_145_75; // 0.693145751953125, few mantissa bits: n·LN2_HI exact
    const LN2_LO: f32 = 1.428_606_8e-6;
    let z = (-x).clamp(-87.3, 88.0);
    let shifted = z * std::f32::consts::LOG2_E + MAGIC;
    let n = shifted - MAGIC;
    let r = (z - n * LN2_HI) - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (1.0 / 2.0
                + r * (1.0 / 6.0
                    + r * (1.0 / 24.0
                        + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    let int = shifted.to_bits() as i32 - MAGIC.to_bits() as i32;
    p * f32::from_bits(((int + 127) << 23) as u32)
}
