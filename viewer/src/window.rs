//! The interactive window (winit): the marcher's image scaled onto the window's surface, an
//! orbit camera (drag with the left mouse button, wheel to zoom), space to pause, → to step one
//! frame, +/− for the playback speed; the frame rate and the current (a, b, w) in the title.
//! `--exit-after SECONDS` closes it after that long and reports the frames rendered.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context, Result};
use cloudloop_cli::note;
use cloudloop_gpu::{Blit, Frames, Gpu, GpuError, Params, Renderer};
use cloudloop_player::{BlendMode, FrameSpec};
use cloudloop_preview::{Camera, RenderSettings};
use glam::Vec3;
use winit::application::ApplicationHandler;
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, EventLoop};
use winit::keyboard::{Key, NamedKey};
use winit::window::{Window, WindowId};

/// Everything the window needs.
#[derive(Debug)]
pub struct WindowOptions {
    pub frames: Frames,
    pub camera: Camera,
    pub settings: RenderSettings,
    pub voxel_size: [f64; 3],
    pub blend: BlendMode,
    pub exit_after: Option<f64>,
    /// Output frames per second at speed 1.
    pub fps: f64,
}

#[derive(Debug)]
struct Orbit {
    target: Vec3,
    distance: f32,
    azimuth: f32,
    elevation: f32,
}

impl Orbit {
    fn of(c: &Camera) -> Orbit {
        let target = Vec3::from_array(c.target);
        let d = Vec3::from_array(c.eye) - target;
        let distance = d.length().max(1e-3);
        Orbit {
            target,
            distance,
            azimuth: d.y.atan2(d.x),
            elevation: (d.z / distance).clamp(-1.0, 1.0).asin(),
        }
    }
    fn eye(&self) -> [f32; 3] {
        let (a, e) = (self.azimuth, self.elevation);
        let dir = Vec3::new(e.cos() * a.cos(), e.cos() * a.sin(), e.sin());
        (self.target + dir * self.distance).to_array()
    }
}

struct State {
    window: Arc<Window>,
    surface: wgpu::Surface<'static>,
    config: wgpu::SurfaceConfiguration,
    gpu: Gpu,
    renderer: Renderer,
    blit: Blit,
}

struct App {
    opts: WindowOptions,
    state: Option<State>,
    error: Option<anyhow::Error>,
    orbit: Orbit,
    dragging: Option<(f64, f64)>,
    cursor: (f64, f64),
    paused: bool,
    step_once: bool,
    speed: f64,
    due: f64,
    spec: Option<FrameSpec>,
    weight: f32,
    started: Instant,
    last: Instant,
    rendered: u64,
    fps_window: (Instant, u64),
    fps_shown: f64,
}

impl App {
    fn fail(&mut self, el: &ActiveEventLoop, e: anyhow::Error) {
        self.error.get_or_insert(e);
        el.exit();
    }

    fn init(&mut self, el: &ActiveEventLoop) -> Result<State> {
        let (w, h) = (self.opts.settings.width, self.opts.settings.height);
        let attrs = Window::default_attributes()
            .with_title("cloudloop-view")
            .with_inner_size(winit::dpi::PhysicalSize::new(w as u32, h as u32));
        let window = Arc::new(el.create_window(attrs).context("cannot open a window")?);
        let (gpu, surface) = Gpu::open_first(|instance| {
            instance.create_surface(window.clone()).map_err(|e| {
                GpuError::Failed(format!("cannot create a GPU surface for the window: {e}"))
            })
        })?;
        let size = window.inner_size();
        let caps = surface.get_capabilities(&gpu.adapter);
        let format = caps
            .formats
            .iter()
            .copied()
            .find(|f| !f.is_srgb())
            .or_else(|| caps.formats.first().copied())
            .ok_or_else(|| {
                anyhow!(
                    "the window surface offers no format on {}",
                    gpu.adapter_name()
                )
            })?;
        let mut config = surface
            .get_default_config(&gpu.adapter, size.width.max(1), size.height.max(1))
            .ok_or_else(|| {
                anyhow!(
                    "the window surface is not supported by {}",
                    gpu.adapter_name()
                )
            })?;
        config.format = format;
        config.present_mode = wgpu::PresentMode::AutoNoVsync;
        surface.configure(&gpu.device, &config);
        let o = &self.opts;
        let params = Params::new(
            o.frames.dims(),
            o.voxel_size,
            &o.camera,
            &o.settings,
            o.blend,
        )?;
        let renderer = Renderer::new(&gpu, o.frames.dims(), o.frames.channels(), params)?;
        let blit = Blit::new(&gpu, &renderer, format);
        note!("adapter: {}", gpu.adapter_name());
        note!("textures: {}", renderer.texture_formats());
        Ok(State {
            window,
            surface,
            config,
            gpu,
            renderer,
            blit,
        })
    }

    fn redraw(&mut self) -> Result<()> {
        let now = Instant::now();
        let dt = now.duration_since(self.last).as_secs_f64();
        self.last = now;
        if !self.paused {
            self.due = (self.due + dt * self.opts.fps * self.speed).min(2.0);
        }
        let Some(st) = self.state.as_mut() else {
            return Ok(());
        };
        if self.spec.is_none() || self.due >= 1.0 || self.step_once {
            let (spec, w, _) = self.opts.frames.next(&st.gpu, &mut st.renderer)?;
            self.spec = Some(spec);
            self.weight = w;
            self.due = (self.due - 1.0).max(0.0);
            self.step_once = false;
        }
        let mut camera = self.opts.camera;
        camera.eye = self.orbit.eye();
        let params = Params::new(
            self.opts.frames.dims(),
            self.opts.voxel_size,
            &camera,
            &self.opts.settings,
            self.opts.blend,
        )?;
        st.renderer.set_view(params);
        st.renderer.render(&st.gpu, self.weight, false);
        let frame = match st.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(f)
            | wgpu::CurrentSurfaceTexture::Suboptimal(f) => f,
            wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
                st.surface.configure(&st.gpu.device, &st.config);
                return Ok(());
            }
            _ => return Ok(()),
        };
        let view = frame
            .texture
            .create_view(&wgpu::TextureViewDescriptor::default());
        st.blit.draw(&st.gpu, &view);
        st.window.pre_present_notify();
        st.gpu.queue.present(frame);
        self.rendered += 1;
        let (t0, n0) = self.fps_window;
        let span = now.duration_since(t0);
        if span >= Duration::from_millis(500) {
            self.fps_shown = (self.rendered - n0) as f64 / span.as_secs_f64();
            self.fps_window = (now, self.rendered);
        }
        if let Some(s) = self.spec {
            let b = s.b.map_or("-".to_string(), |b| b.to_string());
            st.window.set_title(&format!(
                "cloudloop-view | {:.1} fps | frame {} a={} b={} w={:.3} | speed {:.2}{}",
                self.fps_shown,
                s.frame,
                s.a,
                b,
                s.w,
                self.speed,
                if self.paused { " | paused" } else { "" }
            ));
        }
        Ok(())
    }
}

impl ApplicationHandler for App {
    fn resumed(&mut self, el: &ActiveEventLoop) {
        if self.state.is_some() {
            return;
        }
        match self.init(el) {
            Ok(s) => {
                s.window.request_redraw();
                self.state = Some(s);
                self.started = Instant::now();
                self.last = self.started;
                self.fps_window = (self.started, 0);
            }
            Err(e) => self.fail(el, e),
        }
    }

    fn window_event(&mut self, el: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        match event {
            WindowEvent::CloseRequested => el.exit(),
            WindowEvent::Resized(size) => {
                if let Some(st) = self.state.as_mut() {
                    st.config.width = size.width.max(1);
                    st.config.height = size.height.max(1);
                    st.surface.configure(&st.gpu.device, &st.config);
                }
            }
            WindowEvent::RedrawRequested => {
                if let Err(e) = self.redraw() {
                    self.fail(el, e);
                }
            }
            WindowEvent::MouseInput {
                state,
                button: MouseButton::Left,
                ..
            } => {
                self.dragging = (state == ElementState::Pressed).then_some(self.cursor);
            }
            WindowEvent::CursorMoved { position, .. } => {
                self.cursor = (position.x, position.y);
                if let Some((x, y)) = self.dragging {
                    let o = &mut self.orbit;
                    o.azimuth -= ((position.x - x) * 0.01) as f32;
                    o.elevation = (o.elevation + ((position.y - y) * 0.01) as f32).clamp(-1.5, 1.5);
                    self.dragging = Some(self.cursor);
                }
            }
            WindowEvent::MouseWheel { delta, .. } => {
                let lines = match delta {
                    MouseScrollDelta::LineDelta(_, y) => y,
                    MouseScrollDelta::PixelDelta(p) => (p.y / 40.0) as f32,
                };
                self.orbit.distance = (self.orbit.distance * 0.9f32.powf(lines)).max(1e-2);
            }
            WindowEvent::KeyboardInput { event, .. } if event.state == ElementState::Pressed => {
                match event.logical_key.as_ref() {
                    Key::Named(NamedKey::Space) => self.paused = !self.paused,
                    Key::Named(NamedKey::ArrowRight) => self.step_once = true,
                    Key::Named(NamedKey::Escape) => el.exit(),
                    Key::Character("+") | Key::Character("=") => {
                        self.speed = (self.speed * 1.25).min(64.0)
                    }
                    Key::Character("-") => self.speed = (self.speed / 1.25).max(1.0 / 64.0),
                    _ => {}
                }
            }
            _ => {}
        }
    }

    fn about_to_wait(&mut self, el: &ActiveEventLoop) {
        if let Some(limit) = self.opts.exit_after {
            if self.state.is_some() && self.started.elapsed().as_secs_f64() >= limit {
                el.exit();
                return;
            }
        }
        if let Some(st) = &self.state {
            st.window.request_redraw();
        }
    }
}

/// Open the window and play until it is closed (or `--exit-after`); reports the frames
/// rendered and the mean frame rate on stderr.
pub fn run(opts: WindowOptions) -> Result<std::process::ExitCode> {
    let event_loop = EventLoop::new().map_err(|e| {
        anyhow!("cannot open a window: {e} (is there an X11 or Wayland display? use --headless)")
    })?;
    let now = Instant::now();
    let mut app = App {
        orbit: Orbit::of(&opts.camera),
        opts,
        state: None,
        error: None,
        dragging: None,
        cursor: (0.0, 0.0),
        paused: false,
        step_once: false,
        speed: 1.0,
        due: 0.0,
        spec: None,
        weight: 1.0,
        started: now,
        last: now,
        rendered: 0,
        fps_window: (now, 0),
        fps_shown: 0.0,
    };
    event_loop
        .run_app(&mut app)
        .map_err(|e| anyhow!("window event loop failed: {e}"))?;
    if let Some(e) = app.error {
        return Err(e);
    }
    let secs = app.started.elapsed().as_secs_f64();
    note!(
        "window: {} frames rendered in {secs:.2} s ({:.1} fps)",
        app.rendered,
        app.rendered as f64 / secs.max(1e-9)
    );
    Ok(std::process::ExitCode::SUCCESS)
}
