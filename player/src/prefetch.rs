//! Background production: a [`Player`] on its own thread, `depth` frames ahead of the consumer.
//!
//! Frames travel as [`OwnedFrame`]s through a bounded queue; the consumer hands each one back
//! with [`Prefetcher::recycle`] and the producer refills it, so in steady state nothing is
//! allocated. `depth + 3` frames are allocated up front: enough that the producer always finds
//! a free one while the consumer holds one frame at a time. A consumer that keeps more frames
//! (or never recycles) makes the producer allocate replacements instead of stalling.
//!
//! The queues are a mutex, two condition variables and preallocated `VecDeque`/`Vec`s rather
//! than `std::sync::mpsc`: a std channel allocates its waiter list the first time a side
//! actually blocks, which happens at a timing-dependent moment (measured: a 96-byte allocation
//! the first time the frame channel filled up, sometimes long after warm-up).

use std::collections::VecDeque;
use std::path::Path;
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;

use cloudloop_format::ChannelInfo;

use crate::error::PlayerError;
use crate::player::{FrameView, Player};
use crate::schedule::FrameSpec;

/// A frame the consumer owns (a copy of a [`FrameView`]).
#[derive(Debug, Clone)]
pub struct OwnedFrame {
    pub spec: FrameSpec,
    pub density: Vec<u8>,
    pub attenuation: Vec<u8>,
    pub density_channel: ChannelInfo,
    pub attenuation_channel: ChannelInfo,
    /// Sky visibility (empty when the package has no skylight channel).
    pub skylight: Vec<u8>,
    pub skylight_channel: Option<ChannelInfo>,
    pub dims: [usize; 3],
    path: Arc<Path>,
}

impl OwnedFrame {
    fn empty(player: &Player, path: Arc<Path>) -> OwnedFrame {
        let [dc, ac] = player.channels();
        let voxels: usize = player.dims().iter().product();
        OwnedFrame {
            spec: FrameSpec {
                frame: 0,
                a: 0,
                b: None,
                w: 1.0,
            },
            density: Vec::with_capacity(voxels * dc.bytes_per_voxel()),
            attenuation: Vec::with_capacity(voxels * ac.bytes_per_voxel()),
            density_channel: dc,
            attenuation_channel: ac,
            skylight: Vec::with_capacity(
                player
                    .skylight_channel()
                    .map_or(0, |c| voxels * c.bytes_per_voxel()),
            ),
            skylight_channel: player.skylight_channel(),
            dims: player.dims(),
            path,
        }
    }

    fn fill(&mut self, v: &FrameView<'_>) {
        self.spec = v.spec;
        self.density.clear();
        self.density.extend_from_slice(v.density);
        self.attenuation.clear();
        self.attenuation.extend_from_slice(v.attenuation);
        self.density_channel = v.density_channel;
        self.attenuation_channel = v.attenuation_channel;
        self.skylight.clear();
        self.skylight
            .extend_from_slice(v.skylight.unwrap_or_default());
        self.skylight_channel = v.skylight_channel;
        self.dims = v.dims;
    }

    /// The frame as a borrowed view (for [`FrameView::density_f32`] and friends).
    pub fn view(&self) -> FrameView<'_> {
        FrameView::new(
            self.spec,
            [&self.density, &self.attenuation],
            [self.density_channel, self.attenuation_channel],
            self.skylight_channel.map(|c| (&self.skylight[..], c)),
            self.dims,
            &self.path,
        )
    }
}

/// A player running ahead on its own thread.
#[derive(Debug)]
pub struct Prefetcher {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    path: Arc<Path>,
}

#[derive(Debug)]
struct Queues {
    /// Produced frames (or the producer's error), at most `depth`.
    full: VecDeque<Result<OwnedFrame, PlayerError>>,
    depth: usize,
    /// Recycled frames, at most its preallocated capacity.
    free: Vec<OwnedFrame>,
    /// The consumer is gone.
    closed: bool,
    /// The producer is gone.
    done: bool,
}

#[derive(Debug)]
struct Shared {
    q: Mutex<Queues>,
    /// Signalled when a frame is queued or the producer ends.
    ready: Condvar,
    /// Signalled when a frame is taken or the consumer ends.
    space: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Queues> {
        self.q.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// Marks the producer as ended however its thread ends (a panic included).
struct Done<'a>(&'a Shared);

impl Drop for Done<'_> {
    fn drop(&mut self) {
        self.0.lock().done = true;
        self.0.ready.notify_all();
    }
}

fn produce(shared: &Shared, mut player: Player, path: Arc<Path>) {
    let _done = Done(shared);
    loop {
        let recycled = shared.lock().free.pop();
        let mut frame = recycled.unwrap_or_else(|| OwnedFrame::empty(&player, path.clone()));
        let msg = match player.next_frame() {
            Ok(v) => {
                frame.fill(&v);
                Ok(frame)
            }
            Err(e) => Err(e),
        };
        let stop = msg.is_err();
        let mut g = shared.lock();
        while g.full.len() >= g.depth && !g.closed {
            g = shared.space.wait(g).unwrap_or_else(PoisonError::into_inner);
        }
        if g.closed {
            return;
        }
        g.full.push_back(msg);
        shared.ready.notify_one();
        if stop {
            return;
        }
    }
}

impl Prefetcher {
    /// Start `player` on a thread that stays up to `depth` (at least 1) frames ahead.
    pub fn spawn(player: Player, depth: usize) -> Result<Prefetcher, PlayerError> {
        let depth = depth.max(1);
        let path: Arc<Path> = Arc::from(player.package().path());
        let mut free = Vec::with_capacity(depth + 3);
        for _ in 0..depth + 3 {
            free.push(OwnedFrame::empty(&player, path.clone()));
        }
        let shared = Arc::new(Shared {
            q: Mutex::new(Queues {
                full: VecDeque::with_capacity(depth),
                depth,
                free,
                closed: false,
                done: false,
            }),
            ready: Condvar::new(),
            space: Condvar::new(),
        });
        let (sh, p) = (shared.clone(), path.clone());
        let thread = std::thread::Builder::new()
            .name("cloudloop-prefetch".into())
            .spawn(move || produce(&sh, player, p))
            .map_err(|source| PlayerError::Resource {
                path: path.to_path_buf(),
                action: "cannot start the prefetch thread",
                source,
            })?;
        Ok(Prefetcher {
            shared,
            thread: Some(thread),
            path,
        })
    }

    fn stopped(&self) -> PlayerError {
        PlayerError::Stopped {
            path: self.path.to_path_buf(),
            reason: "the prefetch thread ended".into(),
        }
    }

    /// The next frame, waiting for it if the producer is behind. After a producer error the
    /// error is returned once; later calls report that the producer stopped.
    pub fn recv(&self) -> Result<OwnedFrame, PlayerError> {
        let mut g = self.shared.lock();
        loop {
            if let Some(m) = g.full.pop_front() {
                self.shared.space.notify_one();
                return m;
            }
            if g.done {
                return Err(self.stopped());
            }
            g = self
                .shared
                .ready
                .wait(g)
                .unwrap_or_else(PoisonError::into_inner);
        }
    }

    /// The next frame if one is ready, without waiting (a real-time consumer's call).
    pub fn try_recv(&self) -> Option<Result<OwnedFrame, PlayerError>> {
        let mut g = self.shared.lock();
        match g.full.pop_front() {
            Some(m) => {
                self.shared.space.notify_one();
                Some(m)
            }
            None if g.done => Some(Err(self.stopped())),
            None => None,
        }
    }

    /// Hand a frame's buffers back for reuse.
    pub fn recycle(&self, frame: OwnedFrame) {
        let mut g = self.shared.lock();
        // Beyond the preallocated list (the consumer returned more than it took): drop it.
        if g.free.len() < g.free.capacity() {
            g.free.push(frame);
        }
    }
}

impl Drop for Prefetcher {
    fn drop(&mut self) {
        self.shared.lock().closed = true;
        self.shared.space.notify_all();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
