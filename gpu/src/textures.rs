//! The volume channels the marcher samples ([`CHANNELS`], one table: adding a channel is a row
//! here, its two textures and its sampling function in `march.wgsl`, and its plane in
//! [`frame_planes`]), and how their 3D textures are made and filled: the format per channel
//! (R8Unorm, R16Unorm, or R16Float where the adapter lacks `TEXTURE_FORMAT_16BIT_NORM`),
//! creation, and writes of x-fastest voxel data.

use cloudloop_format::{ChannelKind, Metadata};
use cloudloop_player::{ChannelInfo, FrameView};

use crate::device::Gpu;

/// A volume channel of the marcher: which package channel fills it, how its texture is
/// addressed, and what stands in where the package lacks it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VolumeChannel {
    /// The package channel ([`Metadata::channel_index`]).
    pub kind: ChannelKind,
    /// Its name in the log (`textures: density R8Unorm, ...`) and the texture labels.
    pub name: &'static str,
    /// The WGSL names of its textures: `{wgsl}_a` (slot 0, frame a) and `{wgsl}_b` (slot 1).
    pub wgsl: &'static str,
    /// One voxel of zeros on every side (voxel v is texel v + 1), so trilinear filtering is
    /// zero outside the grid (the CPU renderer's density); else unpadded, clamped to the edge.
    pub padded: bool,
    /// Where the package lacks the channel: a 1×1×1 texture holding this value; `None`: the
    /// channel is required.
    pub absent: Option<f32>,
}

/// The channels, in binding order: channel `c`'s slot `s` texture is binding
/// [`FIRST_CHANNEL_BINDING`]` + 2c + s` of `march.wgsl` (a unit test checks the WGSL against
/// this table) and its scale is `scales[c / 4][c % 4]` of the uniforms.
pub const CHANNELS: [VolumeChannel; 3] = [
    VolumeChannel {
        kind: ChannelKind::Density,
        name: "density",
        wgsl: "density",
        padded: true,
        absent: None,
    },
    VolumeChannel {
        kind: ChannelKind::Attenuation,
        name: "attenuation",
        wgsl: "atten",
        padded: false,
        absent: None,
    },
    // S = 1 without the channel: unshadowed sky light, as the CPU renderer.
    VolumeChannel {
        kind: ChannelKind::Skylight,
        name: "sky visibility",
        wgsl: "sky",
        padded: false,
        absent: Some(1.0),
    },
];

/// The number of [`CHANNELS`].
pub const CHANNEL_COUNT: usize = CHANNELS.len();

// Every channel has a scale in the uniforms.
const _: () = assert!(CHANNEL_COUNT <= crate::params::MAX_CHANNELS);

/// The binding of channel 0's slot-0 texture (0: the uniforms, 1: the sampler, 2: the bricks,
/// 3: the image).
pub const FIRST_CHANNEL_BINDING: u32 = 4;

/// One value per [`CHANNELS`] entry.
pub type PerChannel<T> = [T; CHANNEL_COUNT];

/// The package's channel (index and description) for each of [`CHANNELS`], `None` where it has
/// none.
pub fn package_channels(meta: &Metadata) -> PerChannel<Option<(usize, ChannelInfo)>> {
    CHANNELS.map(|ch| meta.channel_index(ch.kind).map(|c| (c, meta.channels[c])))
}

/// The quantized planes of a player frame for each of [`CHANNELS`] (`None` where the package
/// lacks the channel).
pub fn frame_planes<'a>(f: &FrameView<'a>) -> PerChannel<Option<&'a [u8]>> {
    [Some(f.density), Some(f.attenuation), f.skylight]
}

/// How a channel's quantized bytes become a texture.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TexFormat {
    pub(crate) format: wgpu::TextureFormat,
    /// Texture value → physical value.
    pub(crate) scale: f32,
    /// Bytes per texel.
    pub(crate) bytes: u32,
    /// 16-bit data stored as R16Float (no `TEXTURE_FORMAT_16BIT_NORM`): converted on upload.
    pub(crate) to_half: bool,
}

impl TexFormat {
    pub(crate) fn for_channel(info: &ChannelInfo, norm16: bool) -> TexFormat {
        let qmax = info.qmax() as f32;
        match (info.bits > 8, norm16) {
            (false, _) => TexFormat {
                format: wgpu::TextureFormat::R8Unorm,
                scale: info.scale * qmax,
                bytes: 1,
                to_half: false,
            },
            (true, true) => TexFormat {
                format: wgpu::TextureFormat::R16Unorm,
                scale: info.scale * qmax,
                bytes: 2,
                to_half: false,
            },
            // Holds q / 65535 in half precision: the R16Unorm value, same scale.
            (true, false) => TexFormat {
                format: wgpu::TextureFormat::R16Float,
                scale: info.scale * qmax,
                bytes: 2,
                to_half: true,
            },
        }
    }

    /// The 1×1×1 stand-in of an absent channel: one R8Unorm texel of 1 (255), scaled to `value`.
    pub(crate) fn constant(value: f32) -> TexFormat {
        TexFormat {
            format: wgpu::TextureFormat::R8Unorm,
            scale: value,
            bytes: 1,
            to_half: false,
        }
    }
}

pub(crate) fn texture(
    gpu: &Gpu,
    label: &str,
    size: [usize; 3],
    format: wgpu::TextureFormat,
) -> wgpu::Texture {
    gpu.device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d {
            width: size[0] as u32,
            height: size[1] as u32,
            depth_or_array_layers: size[2] as u32,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D3,
        format,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    })
}

/// Write `data` (`dims` texels of `bytes` each, x fastest) into `texture` at `origin`.
pub(crate) fn write_3d(
    gpu: &Gpu,
    texture: &wgpu::Texture,
    origin: wgpu::Origin3d,
    data: &[u8],
    dims: [usize; 3],
    bytes: u32,
) {
    gpu.queue.write_texture(
        wgpu::TexelCopyTextureInfo {
            texture,
            mip_level: 0,
            origin,
            aspect: wgpu::TextureAspect::All,
        },
        data,
        wgpu::TexelCopyBufferLayout {
            offset: 0,
            bytes_per_row: Some(dims[0] as u32 * bytes),
            rows_per_image: Some(dims[1] as u32),
        },
        wgpu::Extent3d {
            width: dims[0] as u32,
            height: dims[1] as u32,
            depth_or_array_layers: dims[2] as u32,
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `@group(0) @binding(N) var NAME: texture_3d<f32>;` declarations of `wgsl`.
    fn texture_bindings(wgsl: &str) -> Vec<(u32, String)> {
        wgsl.lines()
            .filter_map(|l| {
                let rest = l.trim().strip_prefix("@group(0) @binding(")?;
                let (n, rest) = rest.split_once(')')?;
                let (name, ty) = rest.trim().strip_prefix("var ")?.split_once(':')?;
                if ty.trim() != "texture_3d<f32>;" {
                    return None;
                }
                Some((n.parse().ok()?, name.trim().to_owned()))
            })
            .collect()
    }

    #[test]
    fn the_shader_declares_the_channel_table() {
        let want: Vec<(u32, String)> = CHANNELS
            .iter()
            .enumerate()
            .flat_map(|(c, ch)| {
                ["a", "b"].into_iter().enumerate().map(move |(s, ab)| {
                    (
                        FIRST_CHANNEL_BINDING + 2 * c as u32 + s as u32,
                        format!("{}_{ab}", ch.wgsl),
                    )
                })
            })
            .collect();
        assert_eq!(texture_bindings(crate::renderer::SHADER), want);
        // The parser sees a planted extra texture (so a channel missing from the table fails).
        let planted = format!(
            "{}\n@group(0) @binding(12) var extra_a: texture_3d<f32>;\n",
            crate::renderer::SHADER
        );
        assert_eq!(texture_bindings(&planted).len(), want.len() + 1);
    }

    #[test]
    fn the_table_has_the_core_channels_first() {
        // The player's frames and the uniforms' meaning of channels 0 and 1.
        assert_eq!(CHANNELS[0].kind, ChannelKind::Density);
        assert_eq!(CHANNELS[1].kind, ChannelKind::Attenuation);
        assert!(CHANNELS[0].padded && CHANNELS[0].absent.is_none());
    }
}
