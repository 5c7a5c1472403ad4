//! Crossfade arithmetic: the paper's equations as scalar functions, and the quantized plane
//! kernels the player runs on them.
//!
//! * Density: eq. 2, [`crossfade`] — `w·V_a + (1-w)·V_b`.
//! * Attenuation, [`BlendMode::Linear`] (default): eq. 6 read as the linear blend,
//!   [`attenuation_linear`] — `w·L_a + (1-w)·L_b`.
//! * Attenuation, [`BlendMode::Exact`]: eq. 5, [`attenuation_exact`] — `L_a^w · L_b^(1-w)`, the
//!   attenuation the blended density actually casts (optical depth is linear in density, so
//!   `exp(-(w·τ_a + (1-w)·τ_b)) = L_a^w · L_b^(1-w)`).
//!
//! # Why eq. 6 is read as a linear blend
//!
//! Eq. 6 as printed multiplies the two weighted terms, `(w·L_a)·((1-w)·L_b)`. Taken literally that
//! is not a blend at all: at `w = 1/2` it gives `L_a·L_b/4`, so a fully lit voxel (`L_a = L_b = 1`)
//! would drop to 1/4 in the middle of every crossfade, and at the ends (`w → 0` or `1`) the product
//! goes to 0 instead of to `L_b` or `L_a`: every leap would flash dark. The paper presents eq. 6 as
//! the cheap approximation of eq. 5 that avoids the per-voxel powers, and the only cheap
//! approximation that agrees with eq. 5 at both ends and for `L_a = L_b` is the linear
//! interpolation `w·L_a + (1-w)·L_b` — the same arithmetic as eq. 2. That is what we implement.
//! Linear is never darker than exact (weighted AM ≥ GM); the unit tests measure the gap.
//!
//! # Quantized kernels
//!
//! Channels are stored quantized (`value = q·scale`, 8- or 16-bit little-endian). The linear
//! kernels blend the integers directly, `round(w·qa + (1-w)·qb)`, in fixed point (16 fractional
//! bits for 8-bit data, 32 for 16-bit), which is the quantization of eq. 2 / eq. 6 up to ties.
//! The exact kernel dequantizes, applies [`attenuation_exact`] and requantizes: for 8-bit
//! channels through a 256×256 lookup table per weight ([`ExactTable`], built once per `w = k/m`),
//! for 16-bit channels per voxel.

use cloudloop_format::ChannelInfo;

/// How the attenuation channel is blended in a crossfade (density always uses eq. 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum BlendMode {
    /// eq. 6 read as `w·L_a + (1-w)·L_b` ([`attenuation_linear`]): one multiply-add per voxel.
    #[default]
    Linear,
    /// eq. 5, `L_a^w · L_b^(1-w)` ([`attenuation_exact`]).
    Exact,
}

impl std::str::FromStr for BlendMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "linear" => Ok(BlendMode::Linear),
            "exact" => Ok(BlendMode::Exact),
            other => Err(format!("unknown blend mode {other:?} (linear or exact)")),
        }
    }
}

/// eq. 2: the crossfaded density `w·V_a + (1-w)·V_b` of one voxel.
#[inline]
pub fn crossfade(w: f32, va: f32, vb: f32) -> f32 {
    w * va + (1.0 - w) * vb
}

/// eq. 6, the paper's cheap attenuation blend, read as the linear interpolation
/// `w·L_a + (1-w)·L_b` (the printed product `(w·L_a)·((1-w)·L_b)` would darken the crossfade to
/// `L_a·L_b/4` at `w = 1/2`; see the module docs).
#[inline]
pub fn attenuation_linear(w: f32, la: f32, lb: f32) -> f32 {
    w * la + (1.0 - w) * lb
}

/// eq. 5: the exact attenuation of the blended density, `L_a^w · L_b^(1-w)`, computed as
/// `exp2(w·log2 L_a + (1-w)·log2 L_b)`; `L = 0` on either side gives 0 for `0 < w < 1`.
#[inline]
pub fn attenuation_exact(w: f32, la: f32, lb: f32) -> f32 {
    if w >= 1.0 {
        return la;
    }
    if w <= 0.0 {
        return lb;
    }
    (w * la.log2() + (1.0 - w) * lb.log2()).exp2()
}

/// Fixed-point `round(w·qa + (1-w)·qb)` over 8-bit voxels (the quantized form of eq. 2 / eq. 6),
/// compiled for the run-time ISA ([`cloudloop_isa::dispatch`]; integer arithmetic, the same
/// bytes on every path).
pub fn lerp_q8(w: f32, a: &[u8], b: &[u8], out: &mut [u8]) {
    let wa = (w.clamp(0.0, 1.0) * 65536.0).round() as u32;
    cloudloop_isa::dispatch(LerpQ8 { wa, a, b, out });
}

struct LerpQ8<'a> {
    wa: u32,
    a: &'a [u8],
    b: &'a [u8],
    out: &'a mut [u8],
}

impl cloudloop_isa::Kernel for LerpQ8<'_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        let (wa, wb) = (self.wa, 65536 - self.wa);
        // Cannot overflow (wa + wb = 2^16, x, y <= 255); wrapping ops keep the loop free of
        // overflow checks (debug assertions are on in the dev profile) so it vectorises.
        for ((o, &x), &y) in self.out.iter_mut().zip(self.a).zip(self.b) {
            let v = wa
                .wrapping_mul(x as u32)
                .wrapping_add(wb.wrapping_mul(y as u32))
                .wrapping_add(32768);
            *o = (v >> 16) as u8;
        }
    }
}

/// Fixed-point `round(w·qa + (1-w)·qb)` over little-endian 16-bit voxels (byte slices), compiled
/// for the run-time ISA like [`lerp_q8`].
pub fn lerp_q16(w: f32, a: &[u8], b: &[u8], out: &mut [u8]) {
    let wa = (w.clamp(0.0, 1.0) as f64 * 4294967296.0).round() as u64;
    cloudloop_isa::dispatch(LerpQ16 { wa, a, b, out });
}

struct LerpQ16<'a> {
    wa: u64,
    a: &'a [u8],
    b: &'a [u8],
    out: &'a mut [u8],
}

impl cloudloop_isa::Kernel for LerpQ16<'_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        let (wa, wb) = (self.wa, (1u64 << 32) - self.wa);
        for ((o, x), y) in self
            .out
            .chunks_exact_mut(2)
            .zip(self.a.chunks_exact(2))
            .zip(self.b.chunks_exact(2))
        {
            let x = u16::from_le_bytes([x[0], x[1]]) as u64;
            let y = u16::from_le_bytes([y[0], y[1]]) as u64;
            // < 2^48: no overflow; wrapping ops avoid overflow checks in the hot loop.
            let v = (wa
                .wrapping_mul(x)
                .wrapping_add(wb.wrapping_mul(y))
                .wrapping_add(1 << 31)
                >> 32) as u16;
            o.copy_from_slice(&v.to_le_bytes());
        }
    }
}

/// Linear blend of a quantized plane of `info`'s bit depth (eq. 2 for density, eq. 6 for
/// attenuation).
pub fn lerp_quantized(info: &ChannelInfo, w: f32, a: &[u8], b: &[u8], out: &mut [u8]) {
    if info.bits > 8 {
        lerp_q16(w, a, b, out)
    } else {
        lerp_q8(w, a, b, out)
    }
}

/// Requantize an attenuation value: `round(l / scale)` clamped to `0..=qmax`.
#[inline]
fn quantize(l: f32, scale: f32, qmax: u32) -> u32 {
    let q = (l / scale).round();
    if q.is_nan() || q <= 0.0 {
        0
    } else if q >= qmax as f32 {
        qmax
    } else {
        q as u32
    }
}

/// eq. 5 for every pair of 8-bit quantized attenuations at one weight: entry `qa·256 + qb` is
/// `round(attenuation_exact(w, qa·s, qb·s) / s)`.
#[derive(Clone)]
pub struct ExactTable {
    w: f32,
    lut: Box<[u8]>,
}

impl std::fmt::Debug for ExactTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ExactTable {{ w: {} }}", self.w)
    }
}

impl ExactTable {
    /// Build the 256×256 table for weight `w` and the channel's scale (8-bit channels).
    pub fn new(w: f32, info: &ChannelInfo) -> ExactTable {
        let qmax = info.qmax().min(255);
        let s = info.scale;
        let mut lut = vec![0u8; 65536].into_boxed_slice();
        for (qa, row) in lut.chunks_exact_mut(256).enumerate() {
            let la = qa as f32 * s;
            for (qb, e) in row.iter_mut().enumerate() {
                *e = quantize(attenuation_exact(w, la, qb as f32 * s), s, qmax) as u8;
            }
        }
        ExactTable { w, lut }
    }
    pub fn weight(&self) -> f32 {
        self.w
    }
    /// Blend 8-bit planes through the table (a gather: compiled for the run-time ISA too, but a
    /// table lookup per voxel gains little from wider vectors).
    pub fn apply(&self, a: &[u8], b: &[u8], out: &mut [u8]) {
        let lut: &[u8; 65536] = self.lut[..].try_into().expect("65536 entries");
        cloudloop_isa::dispatch(Lookup { lut, a, b, out });
    }
}

struct Lookup<'a> {
    lut: &'a [u8; 65536],
    a: &'a [u8],
    b: &'a [u8],
    out: &'a mut [u8],
}

impl cloudloop_isa::Kernel for Lookup<'_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        for ((o, &x), &y) in self.out.iter_mut().zip(self.a).zip(self.b) {
            *o = self.lut[(x as usize) << 8 | y as usize];
        }
    }
}

/// eq. 5 over little-endian 16-bit quantized attenuations, per voxel.
pub fn exact_q16(info: &ChannelInfo, w: f32, a: &[u8], b: &[u8], out: &mut [u8]) {
    let (s, qmax) = (info.scale, info.qmax());
    for ((o, x), y) in out
        .chunks_exact_mut(2)
        .zip(a.chunks_exact(2))
        .zip(b.chunks_exact(2))
    {
        let la = u16::from_le_bytes([x[0], x[1]]) as f32 * s;
        let lb = u16::from_le_bytes([y[0], y[1]]) as f32 * s;
        let q = quantize(attenuation_exact(w, la, lb), s, qmax) as u16;
        o.copy_from_slice(&q.to_le_bytes());
    }
}

/// Dequantize a plane: `out[v] = q[v] · scale`. `bytes` holds `out.len()` voxels. Compiled for
/// the run-time ISA ([`cloudloop_isa::dispatch`]; one exact int→float and one multiply per voxel,
/// the same bits on every path).
pub fn dequantize(info: &ChannelInfo, bytes: &[u8], out: &mut [f32]) {
    cloudloop_isa::dispatch(Dequantize {
        scale: info.scale,
        wide: info.bits > 8,
        bytes,
        out,
    });
}

struct Dequantize<'a> {
    scale: f32,
    wide: bool,
    bytes: &'a [u8],
    out: &'a mut [f32],
}

impl cloudloop_isa::Kernel for Dequantize<'_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        let s = self.scale;
        if self.wide {
            for (o, q) in self.out.iter_mut().zip(self.bytes.chunks_exact(2)) {
                *o = u16::from_le_bytes([q[0], q[1]]) as f32 * s;
            }
        } else {
            for (o, &q) in self.out.iter_mut().zip(self.bytes) {
                *o = q as f32 * s;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cloudloop_format::ChannelKind;

    fn info(bits: u8) -> ChannelInfo {
        ChannelInfo {
            kind: ChannelKind::Attenuation,
            bits,
            scale: 1.0 / ((1u32 << bits) - 1) as f32,
        }
    }

    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }
        fn unit(&mut self) -> f64 {
            (self.next() >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn linear_vs_exact_at_half() {
        // Uniform random L pairs in [0, 1]: E[(a+b)/2 - sqrt(ab)] = 1/2 - 4/9 = 1/18.
        let mut r = Rng(0x1234_5678);
        let (mut max, mut sum, mut max_near, mut sum_near) = (0f64, 0f64, 0f64, 0f64);
        let count = 200_000;
        for _ in 0..count {
            let (la, lb) = (r.unit() as f32, r.unit() as f32);
            let d = (attenuation_linear(0.5, la, lb) - attenuation_exact(0.5, la, lb)) as f64;
            assert!(d >= -1e-6, "linear below exact at {la}, {lb}");
            max = max.max(d.abs());
            sum += d.abs();
            // Neighbouring-frame pairs: |L_a - L_b| <= 0.1.
            let lb2 = (la + (r.unit() as f32 - 0.5) * 0.2).clamp(0.0, 1.0);
            let d2 = (attenuation_linear(0.5, la, lb2) - attenuation_exact(0.5, la, lb2)).abs();
            max_near = max_near.max(d2 as f64);
            sum_near += d2 as f64;
        }
        let mean = sum / count as f64;
        let mean_near = sum_near / count as f64;
        eprintln!(
            "|linear - exact| at w = 1/2: uniform pairs max {max:.4} mean {mean:.4}; \
             |La-Lb| <= 0.1: max {max_near:.4} mean {mean_near:.5}"
        );
        assert!((mean - 1.0 / 18.0).abs() < 0.002, "mean {mean}");
        assert!(max <= 0.5 + 1e-6 && max > 0.4, "max {max}");
        // Close pairs: (d^2)/(8·min) bound; small in practice.
        assert!(
            mean_near < 0.01 && max_near < 0.06,
            "{mean_near} {max_near}"
        );
    }

    #[test]
    fn exact_handles_the_ends_and_zero() {
        assert_eq!(attenuation_exact(1.0, 0.3, 0.0), 0.3);
        assert_eq!(attenuation_exact(0.0, 0.0, 0.7), 0.7);
        assert_eq!(attenuation_exact(0.5, 0.0, 0.7), 0.0);
        assert!((attenuation_exact(0.5, 0.25, 1.0) - 0.5).abs() < 1e-6);
        assert!((attenuation_exact(0.25, 0.5, 0.5) - 0.5).abs() < 1e-6);
    }

    #[test]
    fn lerp_kernels_round_the_equation() {
        for (k, m) in [(1u32, 3u32), (2, 3), (1, 2), (3, 4), (5, 7)] {
            let w = k as f32 / m as f32;
            let a: Vec<u8> = (0..65536u32).map(|v| (v >> 8) as u8).collect();
            let b: Vec<u8> = (0..65536u32).map(|v| v as u8).collect();
            let mut out = vec![0u8; 65536];
            lerp_q8(w, &a, &b, &mut out);
            for v in 0..65536 {
                let exact = crossfade(k as f32 / m as f32, a[v] as f32, b[v] as f32) as f64;
                let r = (k as f64 * a[v] as f64 + (m - k) as f64 * b[v] as f64) / m as f64;
                assert!((out[v] as f64 - exact).abs() <= 0.5 + 1e-3);
                if (r - r.floor() - 0.5).abs() > 1e-3 {
                    assert_eq!(out[v] as f64, r.round(), "k {k} m {m} v {v}");
                }
            }
            // 16-bit, random pairs.
            let mut r16 = Rng(99 + k as u64);
            let a: Vec<u8> = (0..20000).map(|_| r16.next() as u8).collect();
            let b: Vec<u8> = (0..20000).map(|_| r16.next() as u8).collect();
            let mut out = vec![0u8; 20000];
            lerp_q16(w, &a, &b, &mut out);
            for v in 0..10000 {
                let q = |s: &[u8]| u16::from_le_bytes([s[2 * v], s[2 * v + 1]]) as f64;
                let r = (k as f64 * q(&a) + (m - k) as f64 * q(&b)) / m as f64;
                assert!((q(&out) - r).abs() <= 0.5 + 1e-6, "{} vs {r}", q(&out));
            }
        }
    }

    #[test]
    fn every_isa_gives_the_same_bytes() {
        let mut r = Rng(0xC0FFEE);
        let a: Vec<u8> = (0..40_006).map(|_| r.next() as u8).collect();
        let b: Vec<u8> = (0..40_006).map(|_| r.next() as u8).collect();
        let table = ExactTable::new(0.3, &info(8));
        let run = |isa| {
            cloudloop_isa::with_isa(isa, || {
                let mut outs = Vec::new();
                for w in [0.0f32, 0.3, 0.5, 2.0 / 3.0, 1.0] {
                    let mut o = vec![0u8; a.len()];
                    lerp_q8(w, &a, &b, &mut o);
                    outs.push(o);
                    let mut o = vec![0u8; a.len()];
                    lerp_q16(w, &a, &b, &mut o);
                    outs.push(o);
                }
                let mut o = vec![0u8; a.len()];
                table.apply(&a, &b, &mut o);
                outs.push(o);
                for bits in [8, 16] {
                    let n = a.len() / if bits > 8 { 2 } else { 1 };
                    let mut f = vec![0f32; n];
                    dequantize(&info(bits), &a, &mut f);
                    outs.push(f.iter().flat_map(|v| v.to_le_bytes()).collect());
                }
                outs
            })
        };
        let want = run(cloudloop_isa::Isa::Baseline);
        for isa in cloudloop_isa::Isa::available() {
            assert!(
                run(isa) == want,
                "{isa}: blended bytes differ from the baseline's"
            );
        }
    }

    #[test]
    fn exact_table_and_q16_match_eq5() {
        let i8 = info(8);
        for w in [1.0 / 3.0, 0.5, 2.0 / 3.0] {
            let t = ExactTable::new(w, &i8);
            let a: Vec<u8> = (0..65536u32).map(|v| (v >> 8) as u8).collect();
            let b: Vec<u8> = (0..65536u32).map(|v| v as u8).collect();
            let mut out = vec![0u8; 65536];
            t.apply(&a, &b, &mut out);
            for v in 0..65536 {
                let (la, lb) = (a[v] as f64 / 255.0, b[v] as f64 / 255.0);
                let want = la.powf(w as f64) * lb.powf(1.0 - w as f64) * 255.0;
                assert!(
                    (out[v] as f64 - want).abs() <= 0.5 + 1e-3,
                    "{v}: {} {want}",
                    out[v]
                );
            }
        }
        let i16 = info(16);
        let mut r = Rng(7);
        let a: Vec<u8> = (0..20000).map(|_| r.next() as u8).collect();
        let b: Vec<u8> = (0..20000).map(|_| r.next() as u8).collect();
        let mut out = vec![0u8; 20000];
        exact_q16(&i16, 0.25, &a, &b, &mut out);
        for v in 0..10000 {
            let q = |s: &[u8]| u16::from_le_bytes([s[2 * v], s[2 * v + 1]]) as f64;
            let want = (q(&a) / 65535.0).powf(0.25) * (q(&b) / 65535.0).powf(0.75) * 65535.0;
            // f32 log/exp: a few LSB of 16 bits at most.
            assert!((q(&out) - want).abs() <= 4.0, "{} vs {want}", q(&out));
        }
    }
}
