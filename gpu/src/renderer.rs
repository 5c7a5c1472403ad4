//! The GPU renderer: the frames' planes as 3D textures, the brick pass and the marcher
//! (`march.wgsl`, compute), an RGBA8 image, and its readback.
//!
//! One pair of texture slots per volume channel of [`CHANNELS`] (density, attenuation and the
//! sky visibility S; a channel the package lacks is a 1x1x1 constant texture, S = 1 as the CPU
//! renderer). Without `--gpu-blend` the player's (CPU-blended) frame goes into slot 0 every
//! frame. With it, each source frame is uploaded once into a slot and stays resident while the
//! crossfade that uses it lasts; the shader blends slot 0 (frame a, weight w) with slot 1
//! (frame b).

use cloudloop_player::ChannelInfo;
use half::f16;

use crate::device::{Gpu, GpuError};
use crate::params::{brick_dims, Params};
use crate::textures::{
    texture, write_3d, PerChannel, TexFormat, CHANNELS, CHANNEL_COUNT, FIRST_CHANNEL_BINDING,
};

pub(crate) const SHADER: &str = include_str!("march.wgsl");

/// GPU time of the last frame, when the adapter has timestamp queries.
#[derive(Debug)]
struct Timer {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    read: wgpu::Buffer,
    period_ns: f32,
}

/// The textures of one volume channel.
#[derive(Debug)]
struct ChannelTextures {
    format: TexFormat,
    /// Whether the package has the channel (else both slots hold the 1x1x1 constant).
    present: bool,
    /// [slot]: frame a, frame b.
    slots: [wgpu::Texture; 2],
}

/// The marcher and its resources for one volume size and image size.
#[derive(Debug)]
pub struct Renderer {
    dims: [usize; 3],
    /// Per channel of [`CHANNELS`].
    channels: Vec<ChannelTextures>,
    /// Source frame held by each slot (`--gpu-blend`), `None` when unknown.
    resident: [Option<u32>; 2],
    params: Params,
    params_buf: wgpu::Buffer,
    image: wgpu::Texture,
    readback: wgpu::Buffer,
    padded_row: u32,
    bind_group: wgpu::BindGroup,
    bricks_pipeline: wgpu::ComputePipeline,
    march_pipeline: wgpu::ComputePipeline,
    timer: Option<Timer>,
    half: Vec<u8>,
}

fn layout_entry(binding: u32, ty: wgpu::BindingType) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty,
        count: None,
    }
}

impl Renderer {
    /// The texture format of each channel the package has, for the log: `density R8Unorm,
    /// attenuation R16Unorm, sky visibility R8Unorm`.
    pub fn texture_formats(&self) -> String {
        CHANNELS
            .iter()
            .zip(&self.channels)
            .filter(|(_, t)| t.present)
            .map(|(ch, t)| format!("{} {:?}", ch.name, t.format.format))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Resources for a `dims` grid with the package's channels (`channels[c]`: its description
    /// of [`CHANNELS`]`[c]`, `None` where it lacks it; [`crate::package_channels`]), rendering
    /// `params`' image size. Checks the volume against the adapter's 3D texture limit.
    pub fn new(
        gpu: &Gpu,
        dims: [usize; 3],
        channels: PerChannel<Option<ChannelInfo>>,
        params: Params,
    ) -> Result<Renderer, GpuError> {
        let limits = gpu.device.limits();
        let max3 = limits.max_texture_dimension_3d as usize;
        if dims.iter().any(|&n| n + 2 > max3) {
            return Err(GpuError::Limits(format!(
                "the volume {}x{}x{} exceeds the adapter's 3D texture limit of {max3} per side \
                 (with one voxel of padding)",
                dims[0], dims[1], dims[2]
            )));
        }
        let [width, height] = params.size;
        let max2 = limits.max_texture_dimension_2d;
        if width > max2 || height > max2 {
            return Err(GpuError::Limits(format!(
                "the image {width}x{height} exceeds the adapter's 2D texture limit of {max2}"
            )));
        }
        let mut textures = Vec::with_capacity(CHANNEL_COUNT);
        for (ch, info) in CHANNELS.iter().zip(&channels) {
            let (format, size) = match (info, ch.absent) {
                (Some(info), _) => (
                    TexFormat::for_channel(info, gpu.norm16),
                    if ch.padded { dims.map(|n| n + 2) } else { dims },
                ),
                (None, Some(value)) => (TexFormat::constant(value), [1; 3]),
                (None, None) => {
                    return Err(GpuError::Failed(format!(
                        "the package has no {} channel",
                        ch.name
                    )))
                }
            };
            let slots =
                [0, 1].map(|s| texture(gpu, &format!("{} {s}", ch.name), size, format.format));
            if info.is_none() {
                for t in &slots {
                    write_3d(gpu, t, wgpu::Origin3d::ZERO, &[255], [1; 3], 1);
                }
            }
            textures.push(ChannelTextures {
                format,
                present: info.is_some(),
                slots,
            });
        }
        let bd = brick_dims(dims);
        let bricks = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("bricks"),
            size: (bd.iter().product::<usize>() * 4) as u64,
            usage: wgpu::BufferUsages::STORAGE,
            mapped_at_creation: false,
        });
        let params_buf = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("params"),
            size: std::mem::size_of::<Params>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let image = gpu.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("image"),
            size: wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba8Unorm,
            usage: wgpu::TextureUsages::STORAGE_BINDING
                | wgpu::TextureUsages::COPY_SRC
                | wgpu::TextureUsages::TEXTURE_BINDING,
            view_formats: &[],
        });
        let padded_row = (width * 4).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
            * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let readback = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: u64::from(padded_row) * u64::from(height),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let sampler = gpu.device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("trilinear"),
            address_mode_u: wgpu::AddressMode::ClampToEdge,
            address_mode_v: wgpu::AddressMode::ClampToEdge,
            address_mode_w: wgpu::AddressMode::ClampToEdge,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            mipmap_filter: wgpu::MipmapFilterMode::Nearest,
            ..Default::default()
        });
        let tex3 = wgpu::BindingType::Texture {
            sample_type: wgpu::TextureSampleType::Float { filterable: true },
            view_dimension: wgpu::TextureViewDimension::D3,
            multisampled: false,
        };
        // 0 uniforms, 1 sampler, 2 bricks, 3 image, then two textures per channel.
        let mut entries = vec![
            layout_entry(
                0,
                wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
            ),
            layout_entry(
                1,
                wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
            ),
            layout_entry(
                2,
                wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage { read_only: false },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
            ),
            layout_entry(
                3,
                wgpu::BindingType::StorageTexture {
                    access: wgpu::StorageTextureAccess::WriteOnly,
                    format: wgpu::TextureFormat::Rgba8Unorm,
                    view_dimension: wgpu::TextureViewDimension::D2,
                },
            ),
        ];
        let channel_binding = |c: usize, slot: usize| FIRST_CHANNEL_BINDING + (2 * c + slot) as u32;
        for c in 0..CHANNEL_COUNT {
            for slot in 0..2 {
                entries.push(layout_entry(channel_binding(c, slot), tex3));
            }
        }
        let layout = gpu
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("march"),
                entries: &entries,
            });
        let view = |t: &wgpu::Texture| t.create_view(&wgpu::TextureViewDescriptor::default());
        let image_view = view(&image);
        let channel_views: Vec<[wgpu::TextureView; 2]> = textures
            .iter()
            .map(|t| [view(&t.slots[0]), view(&t.slots[1])])
            .collect();
        let mut group = vec![
            wgpu::BindGroupEntry {
                binding: 0,
                resource: params_buf.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: wgpu::BindingResource::Sampler(&sampler),
            },
            wgpu::BindGroupEntry {
                binding: 2,
                resource: bricks.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 3,
                resource: wgpu::BindingResource::TextureView(&image_view),
            },
        ];
        for (c, views) in channel_views.iter().enumerate() {
            for (slot, v) in views.iter().enumerate() {
                group.push(wgpu::BindGroupEntry {
                    binding: channel_binding(c, slot),
                    resource: wgpu::BindingResource::TextureView(v),
                });
            }
        }
        let bind_group = gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("march"),
            layout: &layout,
            entries: &group,
        });
        let module = gpu
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("march.wgsl"),
                source: wgpu::ShaderSource::Wgsl(SHADER.into()),
            });
        let pipeline_layout = gpu
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("march"),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
        let pipeline = |entry: &str| {
            gpu.device
                .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(entry),
                    layout: Some(&pipeline_layout),
                    module: &module,
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    cache: None,
                })
        };
        let bricks_pipeline = pipeline("build_bricks");
        let march_pipeline = pipeline("march");
        let timer = gpu.timestamps.then(|| Timer {
            set: gpu.device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("frame time"),
                ty: wgpu::QueryType::Timestamp,
                count: 2,
            }),
            resolve: gpu.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamps"),
                size: 16,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            }),
            read: gpu.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamps read"),
                size: 16,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            period_ns: gpu.queue.get_timestamp_period(),
        });
        Ok(Renderer {
            dims,
            channels: textures,
            resident: [None; 2],
            params,
            params_buf,
            image,
            readback,
            padded_row,
            bind_group,
            bricks_pipeline,
            march_pipeline,
            timer,
            half: Vec::new(),
        })
    }

    /// The RGBA8 image the marcher writes (linear-filterable, for a window's blit).
    pub fn image(&self) -> &wgpu::Texture {
        &self.image
    }

    /// Image size `[width, height]`.
    pub fn size(&self) -> [u32; 2] {
        self.params.size
    }

    /// Change the camera and lighting (same volume and image size).
    pub fn set_view(&mut self, params: Params) {
        let (w, exact) = (self.params.w, self.params.exact_blend);
        self.params = Params {
            w,
            exact_blend: exact,
            ..params
        };
    }

    /// Source frame held by `slot`, if known.
    pub fn resident(&self, slot: usize) -> Option<u32> {
        self.resident[slot]
    }

    /// Whether the package has channel `c` of [`CHANNELS`] (else the shader reads its
    /// constant).
    pub fn has_channel(&self, c: usize) -> bool {
        self.channels.get(c).is_some_and(|t| t.present)
    }

    /// Upload one frame's quantized planes (`planes[c]`: channel `c` of [`CHANNELS`], x
    /// fastest; [`crate::frame_planes`]) into `slot`, and remember it as source frame `frame`
    /// (or forget which frame it is, for a CPU-blended frame). A plane is required exactly for
    /// the channels the package has ([`Renderer::has_channel`]).
    pub fn upload(
        &mut self,
        gpu: &Gpu,
        slot: usize,
        frame: Option<u32>,
        planes: PerChannel<Option<&[u8]>>,
    ) -> Result<(), GpuError> {
        for ((ch, t), plane) in CHANNELS.iter().zip(&self.channels).zip(&planes) {
            if plane.is_some() != t.present {
                return Err(GpuError::Failed(format!(
                    "frame upload: the renderer {} a {} plane but the frame {} one",
                    if t.present {
                        "needs"
                    } else {
                        "has no texture for"
                    },
                    ch.name,
                    if plane.is_some() { "has" } else { "lacks" }
                )));
            }
        }
        let d = self.dims;
        for ((ch, t), plane) in CHANNELS.iter().zip(&self.channels).zip(planes) {
            let Some(plane) = plane else { continue };
            let f = t.format;
            let data: &[u8] = if f.to_half {
                self.half.clear();
                self.half.extend(plane.chunks_exact(2).flat_map(|q| {
                    f16::from_f32(f32::from(u16::from_le_bytes([q[0], q[1]])) / 65535.0)
                        .to_le_bytes()
                }));
                &self.half
            } else {
                plane
            };
            let origin = if ch.padded {
                wgpu::Origin3d { x: 1, y: 1, z: 1 }
            } else {
                wgpu::Origin3d::ZERO
            };
            write_3d(gpu, &t.slots[slot], origin, data, d, f.bytes);
        }
        self.resident[slot] = frame;
        Ok(())
    }

    /// Render slot 0 alone (`w = 1`) or slot 0 blended with slot 1 at weight `w` of slot 0,
    /// into [`Renderer::image`], and submit. With `readback`, the image is also
    /// copied for [`Renderer::read_rgb`].
    pub fn render(&mut self, gpu: &Gpu, w: f32, readback: bool) {
        let mut p = self.params;
        p.w = w;
        for (c, t) in self.channels.iter().enumerate() {
            p.scales[c / 4][c % 4] = t.format.scale;
        }
        self.params = p;
        gpu.queue
            .write_buffer(&self.params_buf, 0, bytemuck::bytes_of(&self.params));
        let mut enc = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("frame"),
            });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("bricks + march"),
                timestamp_writes: self
                    .timer
                    .as_ref()
                    .map(|t| wgpu::ComputePassTimestampWrites {
                        query_set: &t.set,
                        beginning_of_pass_write_index: Some(0),
                        end_of_pass_write_index: Some(1),
                    }),
            });
            pass.set_bind_group(0, &self.bind_group, &[]);
            let bd = p.bdims;
            pass.set_pipeline(&self.bricks_pipeline);
            pass.dispatch_workgroups(bd[0].div_ceil(4), bd[1].div_ceil(4), bd[2].div_ceil(4));
            pass.set_pipeline(&self.march_pipeline);
            pass.dispatch_workgroups(p.size[0].div_ceil(8), p.size[1].div_ceil(8), 1);
        }
        if let Some(t) = &self.timer {
            enc.resolve_query_set(&t.set, 0..2, &t.resolve, 0);
            enc.copy_buffer_to_buffer(&t.resolve, 0, &t.read, 0, 16);
        }
        if readback {
            enc.copy_texture_to_buffer(
                self.image.as_image_copy(),
                wgpu::TexelCopyBufferInfo {
                    buffer: &self.readback,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(self.padded_row),
                        rows_per_image: Some(p.size[1]),
                    },
                },
                wgpu::Extent3d {
                    width: p.size[0],
                    height: p.size[1],
                    depth_or_array_layers: 1,
                },
            );
        }
        gpu.queue.submit([enc.finish()]);
    }

    /// Wait for the last [`Renderer::render`] with `readback` and copy its image as RGB8 rows
    /// (top to bottom) into `rgb` (resized to `width * height * 3`).
    pub fn read_rgb(&self, gpu: &Gpu, rgb: &mut Vec<u8>) -> Result<(), GpuError> {
        let [w, h] = self.params.size;
        let slice = self.readback.slice(..);
        slice.map_async(wgpu::MapMode::Read, |_| {});
        gpu.wait()?;
        {
            let view = slice
                .get_mapped_range()
                .map_err(|e| GpuError::Failed(format!("cannot read the image back: {e}")))?;
            rgb.clear();
            rgb.reserve(w as usize * h as usize * 3);
            for row in view.chunks_exact(self.padded_row as usize) {
                for px in row[..w as usize * 4].chunks_exact(4) {
                    rgb.extend_from_slice(&px[..3]);
                }
            }
        }
        self.readback.unmap();
        Ok(())
    }

    /// GPU milliseconds of the last rendered frame (bricks + march), from timestamp queries;
    /// `None` without them. Waits for the frame.
    pub fn gpu_ms(&self, gpu: &Gpu) -> Result<Option<f64>, GpuError> {
        let Some(t) = &self.timer else {
            return Ok(None);
        };
        let slice = t.read.slice(..);
        slice.map_async(wgpu::MapMode::Read, |_| {});
        gpu.wait()?;
        let ticks = {
            let view = slice
                .get_mapped_range()
                .map_err(|e| GpuError::Failed(format!("cannot read the timestamps: {e}")))?;
            let a = u64::from_le_bytes(view[0..8].try_into().unwrap_or([0; 8]));
            let b = u64::from_le_bytes(view[8..16].try_into().unwrap_or([0; 8]));
            b.saturating_sub(a)
        };
        t.read.unmap();
        Ok(Some(ticks as f64 * f64::from(t.period_ns) * 1e-6))
    }
}
