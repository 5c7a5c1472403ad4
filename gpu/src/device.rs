//! The GPU context: instance, adapter, device and queue, with the optional features the
//! renderer uses when the adapter has them (16-bit normalized textures, timestamp queries).

use std::fmt::Write as _;

use thiserror::Error;

/// Errors of the GPU renderer.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum GpuError {
    /// No adapter of the enabled backends exists (or none fits the request).
    #[error(
        "no GPU adapter found (backends tried: {backends}): no Vulkan/GL adapter: install \
         mesa-vulkan-drivers for the CPU implementation (lavapipe), or a GPU driver{detail}"
    )]
    NoAdapter {
        /// The backends that were enabled.
        backends: String,
        /// What wgpu said, with a leading separator, or empty.
        detail: String,
    },
    /// The adapter exists but refused a device.
    #[error("the GPU adapter {adapter} refused a device: {source}")]
    Device {
        /// Adapter name.
        adapter: String,
        /// The cause.
        source: wgpu::RequestDeviceError,
    },
    /// The adapter cannot hold the volume or the image.
    #[error("{0}")]
    Limits(String),
    /// An environment variable of the viewer has a value it does not take.
    #[error("{0}")]
    Env(String),
    /// A GPU operation failed (device lost, out of memory, readback failed).
    #[error("GPU error: {0}")]
    Failed(String),
}

/// An open GPU: everything the renderer needs to create resources and submit work.
#[derive(Debug)]
pub struct Gpu {
    pub instance: wgpu::Instance,
    pub adapter: wgpu::Adapter,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    /// Whether `TEXTURE_FORMAT_16BIT_NORM` is on (R16Unorm textures; else R16Float).
    pub norm16: bool,
    /// Whether `TIMESTAMP_QUERY` is on (GPU ms per frame; else wall time).
    pub timestamps: bool,
}

/// Set to `1` to open the device without `TEXTURE_FORMAT_16BIT_NORM`, so 16-bit channels go into
/// R16Float textures as on adapters that lack the feature (`0` or unset: use it where offered).
/// For testing that path on any adapter.
pub const NO_NORM16: &str = "CLOUDLOOP_VIEW_NO_NORM16";

/// Whether [`NO_NORM16`] asks for R16Float; a value other than `0` or `1` is an error naming it.
fn norm16_refused() -> Result<bool, GpuError> {
    match std::env::var_os(NO_NORM16) {
        None => Ok(false),
        Some(v) if v == "0" => Ok(false),
        Some(v) if v == "1" => Ok(true),
        Some(v) => Err(GpuError::Env(format!(
            "{NO_NORM16}={v:?}: want 0 or 1 (1: 16-bit channels in R16Float textures)"
        ))),
    }
}

/// The backends to try, in order: `WGPU_BACKEND` alone when set (e.g. `vulkan`, `gl`), else the
/// primary ones (Vulkan, Metal, DX12) and then GL, so a machine with Vulkan never probes GL.
pub fn backend_choices() -> Vec<wgpu::Backends> {
    match wgpu::Backends::from_env() {
        Some(b) => vec![b],
        None => vec![wgpu::Backends::PRIMARY, wgpu::Backends::SECONDARY],
    }
}

/// An instance of `backends`, the other options from wgpu's environment variables.
pub fn instance(backends: wgpu::Backends) -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    desc.backends = backends;
    wgpu::Instance::new(desc)
}

/// wgpu's variable naming the adapter to use: the first whose name contains it (ignoring
/// case). wgpu's `request_adapter` does not read it; [`Gpu::open`] does (e.g. `llvmpipe` picks
/// Mesa's CPU driver on a machine with a GPU, as the golden-image tests do).
pub const ADAPTER_NAME: &str = "WGPU_ADAPTER_NAME";

/// The adapter of `instance` named like `name` ([`ADAPTER_NAME`]) compatible with `surface`.
fn named_adapter(
    instance: &wgpu::Instance,
    backends: wgpu::Backends,
    surface: Option<&wgpu::Surface<'_>>,
    name: &str,
) -> Result<wgpu::Adapter, GpuError> {
    let want = name.to_lowercase();
    let mut seen = Vec::new();
    for adapter in pollster::block_on(instance.enumerate_adapters(backends)) {
        let info = adapter.get_info();
        if surface.is_some_and(|s| !adapter.is_surface_supported(s)) {
            continue;
        }
        if info.name.to_lowercase().contains(&want) {
            return Ok(adapter);
        }
        seen.push(info.name);
    }
    Err(GpuError::NoAdapter {
        backends: backend_names(backends),
        detail: format!(
            " (none named like {ADAPTER_NAME}={name:?}; found: {})",
            if seen.is_empty() {
                "none".into()
            } else {
                seen.join(", ")
            }
        ),
    })
}

impl Gpu {
    /// Open the first adapter of `instance` (preferring a high-performance one, or the one
    /// named by [`ADAPTER_NAME`] when set) compatible with `surface` when given, and a device
    /// with the optional features it offers.
    pub fn open(
        instance: wgpu::Instance,
        backends: wgpu::Backends,
        surface: Option<&wgpu::Surface<'_>>,
    ) -> Result<Gpu, GpuError> {
        // Checked before the (slow) adapter request, so a bad value fails at once.
        let no_norm16 = norm16_refused()?;
        let adapter = match std::env::var(ADAPTER_NAME) {
            Ok(name) if !name.is_empty() => named_adapter(&instance, backends, surface, &name)?,
            _ => pollster::block_on(
                instance.request_adapter(&wgpu::RequestAdapterOptions {
                    power_preference: wgpu::PowerPreference::from_env()
                        .unwrap_or(wgpu::PowerPreference::HighPerformance),
                    force_fallback_adapter: false,
                    compatible_surface: surface,
                    apply_limit_buckets: false,
                }),
            )
            .map_err(|e| GpuError::NoAdapter {
                backends: backend_names(backends),
                detail: format!(" ({e})"),
            })?,
        };
        let available = adapter.features();
        let mut wanted = wgpu::Features::TIMESTAMP_QUERY;
        if !no_norm16 {
            wanted |= wgpu::Features::TEXTURE_FORMAT_16BIT_NORM;
        }
        let features = available & wanted;
        let info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("cloudloop-gpu"),
            required_features: features,
            required_limits: adapter.limits(),
            ..Default::default()
        }))
        .map_err(|source| GpuError::Device {
            adapter: info.name.clone(),
            source,
        })?;
        Ok(Gpu {
            instance,
            adapter,
            device,
            queue,
            norm16: features.contains(wgpu::Features::TEXTURE_FORMAT_16BIT_NORM),
            timestamps: features.contains(wgpu::Features::TIMESTAMP_QUERY),
        })
    }

    /// Open a GPU through the first of [`backend_choices`] that has an adapter; `surface`
    /// makes the surface (of a window) the adapter must be able to present to, per instance.
    /// The error of the last choice when none has one.
    pub fn open_first<S>(
        mut surface: impl FnMut(&wgpu::Instance) -> Result<S, GpuError>,
    ) -> Result<(Gpu, S), GpuError>
    where
        S: AsSurface,
    {
        let mut last = None;
        for backends in backend_choices() {
            let inst = instance(backends);
            let s = surface(&inst)?;
            match Gpu::open(inst, backends, s.surface()) {
                Ok(gpu) => return Ok((gpu, s)),
                Err(e @ GpuError::NoAdapter { .. }) => last = Some(e),
                Err(e) => return Err(e),
            }
        }
        Err(last.unwrap_or_else(|| GpuError::NoAdapter {
            backends: "none".into(),
            detail: String::new(),
        }))
    }

    /// Open a GPU for offscreen rendering ([`Gpu::open_first`], no surface).
    pub fn headless() -> Result<Gpu, GpuError> {
        Gpu::open_first(|_| Ok(())).map(|(gpu, ())| gpu)
    }

    /// "name (backend, driver info)" of the adapter.
    pub fn adapter_name(&self) -> String {
        let i = self.adapter.get_info();
        let mut s = format!("{} ({:?}", i.name, i.backend);
        if !i.driver.is_empty() {
            let _ = write!(s, ", {}", i.driver);
        }
        if !i.driver_info.is_empty() {
            let _ = write!(s, " {}", i.driver_info);
        }
        s.push(')');
        s
    }

    /// Wait for all submitted work.
    pub fn wait(&self) -> Result<(), GpuError> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| GpuError::Failed(format!("waiting for the GPU: {e}")))
    }
}

/// What [`Gpu::open_first`] may create per instance: a window's surface, or nothing.
pub trait AsSurface {
    /// The surface the adapter must present to, if any.
    fn surface(&self) -> Option<&wgpu::Surface<'static>>;
}

impl AsSurface for () {
    fn surface(&self) -> Option<&wgpu::Surface<'static>> {
        None
    }
}

impl AsSurface for wgpu::Surface<'static> {
    fn surface(&self) -> Option<&wgpu::Surface<'static>> {
        Some(self)
    }
}

fn backend_names(b: wgpu::Backends) -> String {
    let names: Vec<&str> = [
        (wgpu::Backends::VULKAN, "Vulkan"),
        (wgpu::Backends::GL, "GL"),
        (wgpu::Backends::METAL, "Metal"),
        (wgpu::Backends::DX12, "DX12"),
        (wgpu::Backends::BROWSER_WEBGPU, "WebGPU"),
    ]
    .into_iter()
    .filter(|(f, _)| b.contains(*f))
    .map(|(_, n)| n)
    .collect();
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}
