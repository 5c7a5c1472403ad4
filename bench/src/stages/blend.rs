//! The attenuation blend in crossfades: accuracy of eq. 6 (linear) against eq. 5 (exact) on real
//! frames, and the speed of each kernel.

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use anyhow::{bail, Context};
use cloudloop_bake::attenuation;
use cloudloop_format::{ChannelInfo, ChannelKind};
use cloudloop_player::blend::{self, ExactTable};
use cloudloop_player::{BlendMode, Player, PlayerOptions};

use crate::limits::best_of;
use crate::report::{secs, Report};

use super::Ctx;

impl Ctx {
    pub fn blend(&mut self, r: &mut Report) -> anyhow::Result<()> {
        r.section("cheap attenuation blend: linear (eq. 6 read linearly) vs exact (eq. 5)");
        if let Some(steady) = self.pkg_steady.clone() {
            blend_accuracy(r, &steady)?;
        } else {
            r.row("accuracy on real frames", "skipped: samples/ not found");
        }
        let zstd = self.pkg_zstd.clone().context("workload package missing")?;
        blend_speed(r, &zstd)?;
        Ok(())
    }
}

fn blend_accuracy(r: &mut Report, pkg: &Path) -> anyhow::Result<()> {
    let base = PlayerOptions {
        seed: 7,
        ..PlayerOptions::default()
    };
    let mut lin = Player::open_with(pkg, base)?;
    let mut exa = Player::open_with(
        pkg,
        PlayerOptions {
            blend: BlendMode::Exact,
            ..base
        },
    )?;
    let meta = lin.package().meta().clone();
    let dims = lin.dims();
    let nv: usize = dims.iter().product();
    let (mut la, mut le, mut lt, mut rho) = (
        vec![0f32; nv],
        vec![0f32; nv],
        vec![0f32; nv],
        vec![0f32; nv],
    );
    #[derive(Default)]
    struct Err {
        max: f64,
        sum: f64,
    }
    impl Err {
        fn add(&mut self, a: &[f32], b: &[f32]) {
            for (&x, &y) in a.iter().zip(b) {
                let d = (x - y).abs() as f64;
                self.max = self.max.max(d);
                self.sum += d;
            }
        }
    }
    let (mut lin_exa, mut exa_true, mut lin_true) =
        (Err::default(), Err::default(), Err::default());
    let (mut crossfades, mut voxels) = (0u64, 0u64);
    for _ in 0..2000 {
        let fl = lin.next_frame()?;
        let spec = fl.spec;
        if spec.b.is_none() {
            exa.next_frame()?;
            continue;
        }
        fl.attenuation_f32(&mut la)?;
        fl.density_f32(&mut rho)?;
        let fe = exa.next_frame()?;
        if fe.spec != spec {
            bail!("linear and exact players diverged at frame {}", spec.frame);
        }
        fe.attenuation_f32(&mut le)?;
        // The attenuation the crossfaded (quantized) density actually casts.
        attenuation::attenuation(&rho, dims, meta.sun_direction, meta.extinction, &mut lt);
        lin_exa.add(&la, &le);
        exa_true.add(&le, &lt);
        lin_true.add(&la, &lt);
        crossfades += 1;
        voxels += nv as u64;
    }
    if crossfades == 0 {
        r.row("accuracy on real frames", "no crossfade in 2000 frames");
        return Ok(());
    }
    let v = voxels as f64;
    r.row(
        "samples/mantaflow-steady, crossfade frames",
        format!("{crossfades} of 2000 output frames (seed 7), 8-bit attenuation"),
    );
    r.row(
        "|linear - exact| (player outputs)",
        format!("max {:.4}, mean {:.2e}", lin_exa.max, lin_exa.sum / v),
    );
    r.row(
        "|exact - L of the blended density| (re-lit)",
        format!("max {:.4}, mean {:.2e}", exa_true.max, exa_true.sum / v),
    );
    r.row(
        "|linear - L of the blended density| (re-lit)",
        format!("max {:.4}, mean {:.2e}", lin_true.max, lin_true.sum / v),
    );
    Ok(())
}

fn blend_speed(r: &mut Report, pkg: &Path) -> anyhow::Result<()> {
    let mut p = Player::open_with(
        pkg,
        PlayerOptions {
            threads: 1,
            ..PlayerOptions::default()
        },
    )?;
    let info8 = p.channels()[1];
    let mut planes: Vec<(u32, Vec<u8>)> = Vec::new();
    for _ in 0..10_000 {
        let f = p.next_frame()?;
        if f.spec.b.is_none()
            && planes
                .iter()
                .all(|(a, _)| (*a as i64 - f.spec.a as i64).abs() > 3)
        {
            planes.push((f.spec.a, f.attenuation.to_vec()));
            if planes.len() == 2 {
                break;
            }
        }
    }
    if planes.len() < 2 || info8.bits != 8 {
        r.row("blend kernels", "skipped: could not pick two 8-bit planes");
        return Ok(());
    }
    let (a, b) = (&planes[0].1, &planes[1].1);
    let nv = a.len();
    let w = 0.4f32;
    let mut out = vec![0u8; nv];
    let mt = Duration::from_millis(300);
    let t_lin = best_of(5, mt, || blend::lerp_q8(w, black_box(a), b, &mut out));
    let t_build = best_of(3, mt, || {
        black_box(ExactTable::new(w, &info8));
    });
    let table = ExactTable::new(w, &info8);
    let t_tab = best_of(5, mt, || table.apply(black_box(a), b, &mut out));
    // The naive exact blend: dequantize, L_a^w L_b^(1-w) per voxel (log2/exp2), requantize.
    let s = info8.scale;
    let t_pow = best_of(3, mt, || {
        for ((o, &x), &y) in out.iter_mut().zip(black_box(a)).zip(b) {
            let l = blend::attenuation_exact(w, x as f32 * s, y as f32 * s);
            *o = (l / s).round().clamp(0.0, 255.0) as u8;
        }
    });
    let a16: Vec<u8> = a
        .iter()
        .flat_map(|&q| (q as u16 * 257).to_le_bytes())
        .collect();
    let b16: Vec<u8> = b
        .iter()
        .flat_map(|&q| (q as u16 * 257).to_le_bytes())
        .collect();
    let info16 = ChannelInfo {
        kind: ChannelKind::Attenuation,
        bits: 16,
        scale: 1.0 / 65535.0,
    };
    let mut out16 = vec![0u8; 2 * nv];
    let t_lin16 = best_of(5, mt, || {
        blend::lerp_q16(w, black_box(&a16), &b16, &mut out16)
    });
    let t_ex16 = best_of(3, mt, || {
        blend::exact_q16(&info16, w, black_box(&a16), &b16, &mut out16)
    });
    let ns = |t: f64| t * 1e9 / nv as f64;
    r.row(
        &format!("kernels on one workload plane ({nv} voxels), 1 thread"),
        format!("w = {w}"),
    );
    r.row(
        "8-bit linear (lerp_q8, fixed point)",
        format!("{:>9}  {:.3} ns/voxel", secs(t_lin), ns(t_lin)),
    );
    r.row(
        "8-bit exact via 256x256 table (ExactTable::apply)",
        format!(
            "{:>9}  {:.3} ns/voxel = {:.1}x linear (+ {} per table, once per weight)",
            secs(t_tab),
            ns(t_tab),
            t_tab / t_lin,
            secs(t_build)
        ),
    );
    r.row(
        "8-bit exact per voxel (log2/exp2, naive)",
        format!(
            "{:>9}  {:.3} ns/voxel = {:.1}x linear",
            secs(t_pow),
            ns(t_pow),
            t_pow / t_lin
        ),
    );
    r.row(
        "16-bit linear (lerp_q16)",
        format!("{:>9}  {:.3} ns/voxel", secs(t_lin16), ns(t_lin16)),
    );
    r.row(
        "16-bit exact per voxel (exact_q16)",
        format!(
            "{:>9}  {:.3} ns/voxel = {:.1}x linear",
            secs(t_ex16),
            ns(t_ex16),
            t_ex16 / t_lin16
        ),
    );
    Ok(())
}
