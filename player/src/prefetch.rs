//! Background production: a [`Player`] on its own thread, `depth` frames ahead of the consumer.
//!
//! Frames travel as [`OwnedFrame`]s through a bounded channel; the consumer hands each one back
//! with [`Prefetcher::recycle`] and the producer refills it, so in steady state nothing is
//! allocated. `depth + 3` frames are allocated up front: enough that the producer always finds
//! a free one while the consumer holds one frame at a time. A consumer that keeps more frames
//! (or never recycles) makes the producer allocate replacements instead of stalling.

use std::path::Path;
use std::sync::mpsc::{self, Receiver, SyncSender, TryRecvError};
use std::sync::Arc;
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
        self.dims = v.dims;
    }

    /// The frame as a borrowed view (for [`FrameView::density_f32`] and friends).
    pub fn view(&self) -> FrameView<'_> {
        FrameView::new(
            self.spec,
            [&self.density, &self.attenuation],
            [self.density_channel, self.attenuation_channel],
            self.dims,
            &self.path,
        )
    }
}

/// A player running ahead on its own thread.
#[derive(Debug)]
pub struct Prefetcher {
    full: Option<Receiver<Result<OwnedFrame, PlayerError>>>,
    free: SyncSender<OwnedFrame>,
    thread: Option<JoinHandle<()>>,
    path: Arc<Path>,
}

impl Prefetcher {
    /// Start `player` on a thread that stays up to `depth` (at least 1) frames ahead.
    pub fn spawn(mut player: Player, depth: usize) -> Result<Prefetcher, PlayerError> {
        let depth = depth.max(1);
        let path: Arc<Path> = Arc::from(player.package().path());
        let (full_tx, full_rx) = mpsc::sync_channel(depth);
        let (free_tx, free_rx) = mpsc::sync_channel::<OwnedFrame>(depth + 3);
        for _ in 0..depth + 3 {
            // Cannot fail: the channel has room and its receiver is alive.
            let _ = free_tx.try_send(OwnedFrame::empty(&player, path.clone()));
        }
        let p = path.clone();
        let thread = std::thread::Builder::new()
            .name("cloudloop-prefetch".into())
            .spawn(move || loop {
                let mut frame = match free_rx.try_recv() {
                    Ok(f) => f,
                    Err(TryRecvError::Empty) => OwnedFrame::empty(&player, p.clone()),
                    Err(TryRecvError::Disconnected) => return,
                };
                let msg = match player.next_frame() {
                    Ok(v) => {
                        frame.fill(&v);
                        Ok(frame)
                    }
                    Err(e) => Err(e),
                };
                let stop = msg.is_err();
                if full_tx.send(msg).is_err() || stop {
                    return;
                }
            })
            .map_err(|source| PlayerError::Resource {
                path: path.to_path_buf(),
                action: "cannot start the prefetch thread",
                source,
            })?;
        Ok(Prefetcher {
            full: Some(full_rx),
            free: free_tx,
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
        match self.full.as_ref().map(|r| r.recv()) {
            Some(Ok(m)) => m,
            _ => Err(self.stopped()),
        }
    }

    /// The next frame if one is ready, without waiting (a real-time consumer's call).
    pub fn try_recv(&self) -> Option<Result<OwnedFrame, PlayerError>> {
        match self.full.as_ref()?.try_recv() {
            Ok(m) => Some(m),
            Err(TryRecvError::Empty) => None,
            Err(TryRecvError::Disconnected) => Some(Err(self.stopped())),
        }
    }

    /// Hand a frame's buffers back for reuse.
    pub fn recycle(&self, frame: OwnedFrame) {
        // A full free list (the consumer returned more than it took) just drops the frame.
        let _ = self.free.try_send(frame);
    }
}

impl Drop for Prefetcher {
    fn drop(&mut self) {
        // Closing the frame channel makes the producer's next send fail, which ends it.
        drop(self.full.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
