//! How the renderer's 3D textures are made and filled: the format per channel (R8Unorm,
//! R16Unorm, or R16Float where the adapter lacks `TEXTURE_FORMAT_16BIT_NORM`), creation, and
//! writes of x-fastest voxel data.

use cloudloop_player::ChannelInfo;

use crate::gpu::Gpu;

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
