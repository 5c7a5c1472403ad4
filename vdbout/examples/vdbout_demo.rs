//! Writes a small synthetic frame as .vdb and .nvdb (for trying the files in other tools):
//! `cargo run -p cloudloop-vdbout --example vdbout_demo -- DIR`.
use cloudloop_vdbout::{write_nvdb, write_vdb, Frame, VdbCodec, VdbOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).ok_or("usage: vdbout_demo DIR")?);
    let dims = [40usize, 30, 20];
    let n = dims.iter().product::<usize>();
    let mut density = vec![0.0f32; n];
    let mut trans = vec![0.0f32; n];
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                let i = x + dims[0] * (y + dims[1] * z);
                let r2 = ((x as f32 - 20.0).powi(2)
                    + (y as f32 - 15.0).powi(2)
                    + (z as f32 - 10.0).powi(2))
                    / 81.0;
                density[i] = (1.0 - r2).max(0.0);
                trans[i] = 1.0 - 0.5 * (z as f32 / 20.0);
            }
        }
    }
    let mut m = [[0.0; 4]; 4];
    m[0][0] = 0.5;
    m[1][1] = 0.5;
    m[2][2] = 0.5;
    m[3][3] = 1.0;
    m[0][3] = 0.5 * -5.0 + 1.0;
    m[1][3] = 0.5 * 3.0;
    m[2][3] = 0.5 * 100.0 - 2.0;
    let frame = Frame {
        dims,
        index_origin: [-5, 3, 100],
        index_to_world: m,
        density: &density,
        transmittance: &trans,
    };
    for (name, o) in [
        ("zip", VdbOptions::default()),
        (
            "none",
            VdbOptions {
                half: false,
                codec: VdbCodec::None,
            },
        ),
        (
            "half",
            VdbOptions {
                half: true,
                codec: VdbCodec::Zip,
            },
        ),
    ] {
        let w = write_vdb(dir.join(format!("demo_{name}.vdb")), &frame, o)?;
        println!("{name}: {w:?}");
    }
    if let Ok(w) = write_nvdb(dir.join("demo.nvdb"), &frame) {
        println!("nvdb: {w:?}");
    }
    Ok(())
}
