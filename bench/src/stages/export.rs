//! Frame export: one output frame of the workload package (density + sun transmittance, f32)
//! written as OpenVDB and NanoVDB (`cloudloop-vdbout`), as a ratio to writing the same voxels as
//! two `.npy` files (what `stream --format npy` writes). Every write is a complete atomic file
//! (temporary file, fsync, rename), as the CLI does it.

use std::time::Duration;

use anyhow::{bail, Context};
use cloudloop_player::Player;
use cloudloop_vdbout::{write_nvdb, write_vdb, Frame, VdbCodec, VdbOptions};

use crate::limits::best_of;
use crate::report::{mib, secs, Report};

use super::Ctx;

impl Ctx {
    pub fn export(&mut self, r: &mut Report) -> anyhow::Result<()> {
        let Some(pkg) = self.pkg_zstd.clone() else {
            bail!("the workload package was not baked");
        };
        let side = self.cfg.side;
        r.section(&format!(
            "export: one {side}^3 output frame to .vdb / .nvdb vs .npy ({} threads)",
            rayon::current_num_threads()
        ));
        let mut player = Player::open(&pkg)?;
        let meta = player.package().meta().clone();
        let f = player.next_frame()?;
        let n = f.voxels();
        let dims = f.dims;
        let (mut density, mut trans) = (vec![0f32; n], vec![0f32; n]);
        f.density_f32(&mut density)?;
        f.attenuation_f32(&mut trans)?;
        let active = density.iter().filter(|&&v| v > 0.0).count();
        r.row(
            "frame",
            format!(
                "{side}^3, {active} active voxels ({:.1}%)",
                100.0 * active as f64 / n as f64
            ),
        );
        let frame = Frame {
            dims,
            index_origin: meta.index_origin,
            index_to_world: meta.index_to_world,
            density: &density,
            transmittance: &trans,
            sky_visibility: None,
        };
        let dir = self.tmp.join("export");
        std::fs::create_dir_all(&dir).with_context(|| dir.display().to_string())?;
        let shape = cloudloop_cli::npy::zyx(dims);
        let (npy_d, npy_a) = (dir.join("density.npy"), dir.join("attenuation.npy"));
        let mut failed = None;
        let t_npy = best_of(5, Duration::from_millis(500), || {
            let res = cloudloop_cli::npy::write_npy(&npy_d, &shape, &density)
                .and_then(|()| cloudloop_cli::npy::write_npy(&npy_a, &shape, &trans));
            if let Err(e) = res {
                failed.get_or_insert(e);
            }
        });
        if let Some(e) = failed {
            return Err(e);
        }
        let npy_bytes = std::fs::metadata(&npy_d)?.len() + std::fs::metadata(&npy_a)?.len();
        r.row(
            ".npy density + attenuation (f32, dense)",
            format!("{:>9}  {}", secs(t_npy), mib(npy_bytes as f64)),
        );
        let vdb = dir.join("frame.vdb");
        for (label, opts) in [
            (".vdb float32, zip (default)", VdbOptions::default()),
            (
                ".vdb float32, no compression",
                VdbOptions {
                    half: false,
                    codec: VdbCodec::None,
                },
            ),
            (
                ".vdb half, zip",
                VdbOptions {
                    half: true,
                    codec: VdbCodec::Zip,
                },
            ),
        ] {
            let mut err = None;
            let t = best_of(5, Duration::from_millis(500), || {
                if let Err(e) = write_vdb(&vdb, &frame, opts) {
                    err.get_or_insert(e);
                }
            });
            if let Some(e) = err {
                return Err(e.into());
            }
            let bytes = std::fs::metadata(&vdb)?.len();
            r.row(
                label,
                format!(
                    "{:>9}  {}  = {:.2}x the .npy time",
                    secs(t),
                    mib(bytes as f64),
                    t / t_npy
                ),
            );
        }
        let nvdb = dir.join("frame.nvdb");
        let mut err = None;
        let t = best_of(5, Duration::from_millis(500), || {
            if let Err(e) = write_nvdb(&nvdb, &frame) {
                err.get_or_insert(e);
            }
        });
        if let Some(e) = err {
            return Err(e.into());
        }
        let bytes = std::fs::metadata(&nvdb)?.len();
        r.row(
            ".nvdb 32.4 float, uncompressed, full checksum",
            format!(
                "{:>9}  {}  = {:.2}x the .npy time",
                secs(t),
                mib(bytes as f64),
                t / t_npy
            ),
        );
        Ok(())
    }
}
