//! The GPU renderer: the frames' planes as 3D textures, the brick pass and the marcher
//! (`march.wgsl`, compute), an RGBA8 image, and its readback.
//!
//! Three channels: density, attenuation and, where the package has it, the sky visibility S
//! (without it, a 1x1x1 texture of 1: S = 1, as the CPU renderer). Two texture slots per channel. Without `--gpu-blend` the player's (CPU-blended) frame goes
//! into slot 0 every frame. With it, each source frame is uploaded once into a slot and stays
//! resident while the crossfade that uses it lasts; the shader blends slot 0 (frame a, weight
//! w) with slot 1 (frame b).

use cloudloop_player::ChannelInfo;
use half::f16;

use crate::gpu::{Gpu, GpuError};
use crate::params::{brick_dims, Params};
use crate::textures::{texture, write_3d, TexFormat};

const SHADER: &str = include_str!("march.wgsl");

/// GPU time of the last frame, when the adapter has timestamp queries.
#[derive(Debug)]
struct Timer {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    read: wgpu::Buffer,
    period_ns: f32,
}

/// The marcher and its resources for one volume size and image size.
#[derive(Debug)]
pub struct Renderer {
    dims: [usize; 3],
    /// Density, attenuation, sky visibility (the constant texture's: scale 1).
    formats: [TexFormat; 3],
    /// Whether the package has a skylight channel (else `skylight` holds S = 1).
    has_skylight: bool,
    /// [slot] density textures (padded by one zero voxel per side).
    density: [wgpu::Texture; 2],
    /// [slot] attenuation textures (unpadded, clamp to edge).
    attenuation: [wgpu::Texture; 2],
    /// [slot] sky visibility textures (unpadded, clamp to edge; 1x1x1 of 1 without the channel).
    skylight: [wgpu::Texture; 2],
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
    /// The texture format of each channel, for the log: `density R8Unorm, attenuation
    /// R16Unorm, sky visibility R8Unorm` (the last only where the package has the channel).
    pub fn texture_formats(&self) -> String {
        let names = ["density", "attenuation", "sky visibility"];
        let n = if self.has_skylight { 3 } else { 2 };
        names[..n]
            .iter()
            .zip(&self.formats)
            .map(|(name, f)| format!("{name} {:?}", f.format))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Resources for a `dims` grid with the package's channels (density, attenuation and the
    /// skylight channel where it has one), rendering `params`' image size. Checks the volume
    /// against the adapter's 3D texture limit.
    pub fn new(
        gpu: &Gpu,
        dims: [usize; 3],
        channels: [ChannelInfo; 2],
        skylight: Option<ChannelInfo>,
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
        let [fd, fa] = channels.map(|c| TexFormat::for_channel(&c, gpu.norm16));
        let fs = match &skylight {
            Some(c) => TexFormat::for_channel(c, gpu.norm16),
            None => TexFormat {
                format: wgpu::TextureFormat::R8Unorm,
                scale: 1.0,
                bytes: 1,
                to_half: false,
            },
        };
        let formats = [fd, fa, fs];
        let padded = dims.map(|n| n + 2);
        let density =
            [0, 1].map(|s| texture(gpu, &format!("density {s}"), padded, formats[0].format));
        let attenuation =
            [0, 1].map(|s| texture(gpu, &format!("attenuation {s}"), dims, formats[1].format));
        let sky_size = if skylight.is_some() { dims } else { [1; 3] };
        let skylight_tex =
            [0, 1].map(|s| texture(gpu, &format!("skylight {s}"), sky_size, formats[2].format));
        if skylight.is_none() {
            for t in &skylight_tex {
                write_3d(gpu, t, wgpu::Origin3d::ZERO, &[255], [1; 3], 1);
            }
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
        let layout = gpu
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("march"),
                entries: &[
                    layout_entry(
                        0,
                        wgpu::BindingType::Buffer {
                            ty: wgpu::BufferBindingType::Uniform,
                            has_dynamic_offset: false,
                            min_binding_size: None,
                        },
                    ),
                    layout_entry(1, tex3),
                    layout_entry(2, tex3),
                    layout_entry(3, tex3),
                    layout_entry(4, tex3),
                    layout_entry(
                        5,
                        wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    ),
                    layout_entry(
                        6,
                        wgpu::BindingType::Buffer {
                            ty: wgpu::BufferBindingType::Storage { read_only: false },
                            has_dynamic_offset: false,
                            min_binding_size: None,
                        },
                    ),
                    layout_entry(
                        7,
                        wgpu::BindingType::StorageTexture {
                            access: wgpu::StorageTextureAccess::WriteOnly,
                            format: wgpu::TextureFormat::Rgba8Unorm,
                            view_dimension: wgpu::TextureViewDimension::D2,
                        },
                    ),
                    layout_entry(8, tex3),
                    layout_entry(9, tex3),
                ],
            });
        let view = |t: &wgpu::Texture| t.create_view(&wgpu::TextureViewDescriptor::default());
        let views = [
            view(&density[0]),
            view(&density[1]),
            view(&attenuation[0]),
            view(&attenuation[1]),
            view(&image),
            view(&skylight_tex[0]),
            view(&skylight_tex[1]),
        ];
        let bind_group = gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("march"),
            layout: &layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: params_buf.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(&views[0]),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: wgpu::BindingResource::TextureView(&views[1]),
                },
                wgpu::BindGroupEntry {
                    binding: 3,
                    resource: wgpu::BindingResource::TextureView(&views[2]),
                },
                wgpu::BindGroupEntry {
                    binding: 4,
                    resource: wgpu::BindingResource::TextureView(&views[3]),
                },
                wgpu::BindGroupEntry {
                    binding: 5,
                    resource: wgpu::BindingResource::Sampler(&sampler),
                },
                wgpu::BindGroupEntry {
                    binding: 6,
                    resource: bricks.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 7,
                    resource: wgpu::BindingResource::TextureView(&views[4]),
                },
                wgpu::BindGroupEntry {
                    binding: 8,
                    resource: wgpu::BindingResource::TextureView(&views[5]),
                },
                wgpu::BindGroupEntry {
                    binding: 9,
                    resource: wgpu::BindingResource::TextureView(&views[6]),
                },
            ],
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
            formats,
            has_skylight: skylight.is_some(),
            density,
            attenuation,
            skylight: skylight_tex,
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

    /// Whether the package's sky visibility is uploaded (else the shader reads S = 1).
    pub fn has_skylight(&self) -> bool {
        self.has_skylight
    }

    /// Upload one frame's quantized planes (density, attenuation and, where the package has the
    /// channel, sky visibility) into `slot`, and remember it as source frame `frame` (or forget
    /// which frame it is, for a CPU-blended frame). A `skylight` plane is required exactly when
    /// [`Renderer::has_skylight`].
    pub fn upload(
        &mut self,
        gpu: &Gpu,
        slot: usize,
        frame: Option<u32>,
        planes: [&[u8]; 2],
        skylight: Option<&[u8]>,
    ) -> Result<(), GpuError> {
        if skylight.is_some() != self.has_skylight {
            return Err(GpuError::Failed(format!(
                "frame upload: the renderer {} a skylight plane but the frame {} one",
                if self.has_skylight {
                    "needs"
                } else {
                    "has no texture for"
                },
                if skylight.is_some() { "has" } else { "lacks" }
            )));
        }
        let d = self.dims;
        let all = [Some(planes[0]), Some(planes[1]), skylight];
        for (c, plane) in all.into_iter().enumerate() {
            let Some(plane) = plane else { continue };
            let f = self.formats[c];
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
            let (texture, origin) = match c {
                0 => (&self.density[slot], wgpu::Origin3d { x: 1, y: 1, z: 1 }),
                1 => (&self.attenuation[slot], wgpu::Origin3d::ZERO),
                _ => (&self.skylight[slot], wgpu::Origin3d::ZERO),
            };
            write_3d(gpu, texture, origin, data, d, f.bytes);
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
        p.density_scale = self.formats[0].scale;
        p.attenuation_scale = self.formats[1].scale;
        p.skylight_scale = self.formats[2].scale;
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
