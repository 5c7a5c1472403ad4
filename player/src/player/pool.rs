//! Where frame production runs: inline on the calling thread (`threads == 1`), or as one
//! long-lived service job on a rayon pool the player owns, handed its reusable state through a
//! mutex and two condition variables. Rayon allocates when a job is injected from outside its
//! pool, so the steady state never injects one: each frame is a request to the job already
//! running on worker 0 (see the module docs of [`super`], "No allocation in steady state").

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};

use super::produce::{Place, Work, SLOTS};
use crate::error::PlayerError;
use crate::schedule::FrameSpec;

/// Inline (serial) or pool-backed frame production.
#[derive(Debug)]
pub(super) enum Engine {
    Inline(Box<Work>),
    Pool(Pool),
}

impl Engine {
    pub(super) fn produce(&mut self, spec: FrameSpec) -> Result<[Place; SLOTS], PlayerError> {
        match self {
            Engine::Inline(w) => w.produce(&spec),
            Engine::Pool(p) => p.produce(spec),
        }
    }
    pub(super) fn work(&self) -> Option<&Work> {
        match self {
            Engine::Inline(w) => Some(w),
            Engine::Pool(p) => p.work.as_deref(),
        }
    }
    pub(super) fn work_mut(&mut self) -> Option<&mut Work> {
        match self {
            Engine::Inline(w) => Some(w),
            Engine::Pool(p) => p.work.as_deref_mut(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    Idle,
    Request,
    Done,
    Shutdown,
}

#[derive(Debug)]
struct Slot {
    state: State,
    spec: FrameSpec,
    work: Option<Box<Work>>,
    result: Option<Result<[Place; SLOTS], PlayerError>>,
}

#[derive(Debug)]
struct Shared {
    slot: Mutex<Slot>,
    request: Condvar,
    done: Condvar,
}

fn lock(m: &Mutex<Slot>) -> MutexGuard<'_, Slot> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// A dedicated rayon pool whose worker 0 runs [`serve`] for the player's lifetime.
#[derive(Debug)]
pub(super) struct Pool {
    shared: Arc<Shared>,
    work: Option<Box<Work>>,
    path: PathBuf,
    threads: Option<rayon::ThreadPool>,
    handles: Vec<std::thread::JoinHandle<()>>,
}

impl Pool {
    pub(super) fn start(work: Box<Work>, threads: usize) -> Result<Pool, PlayerError> {
        let path = work.pkg.path().to_path_buf();
        // Our own threads, so that dropping the player can join them: nothing of a dropped
        // player keeps running (or allocating) afterwards.
        let mut handles = Vec::with_capacity(threads);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .spawn_handler(|t| {
                let h = std::thread::Builder::new()
                    .name(format!("cloudloop-play-{}", t.index()))
                    .spawn(|| t.run())?;
                handles.push(h);
                Ok(())
            })
            .build()
            .map_err(|e| PlayerError::Resource {
                path: path.clone(),
                action: "cannot start decode threads",
                source: std::io::Error::other(e.to_string()),
            })?;
        // Wait until every worker has started and run a job. A new worker allocates when it
        // first runs (std: a copy of its name for the stack-overflow handler; rayon: the first
        // block of its FIFO queue; crossbeam-epoch: its registration, at its first steal).
        // `build` does not wait for that, and on a loaded machine a worker can first be
        // scheduled hundreds of frames later, inside the steady state (`tests/alloc.rs` then
        // counted 1 to 3 allocations). Must come before `serve` is spawned: the worker running
        // `serve` never takes another job, so a later broadcast would never finish.
        pool.broadcast(|_| ());
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot {
                state: State::Idle,
                spec: FrameSpec {
                    frame: 0,
                    a: 0,
                    b: None,
                    w: 1.0,
                },
                work: None,
                result: None,
            }),
            request: Condvar::new(),
            done: Condvar::new(),
        });
        let s = shared.clone();
        pool.spawn(move || serve(&s));
        Ok(Pool {
            shared,
            work: Some(work),
            path,
            threads: Some(pool),
            handles,
        })
    }

    fn produce(&mut self, spec: FrameSpec) -> Result<[Place; SLOTS], PlayerError> {
        // A frame with nothing to decode, check or blend is answered here, without waking the
        // pool (see `Work::places_if_mapped`).
        if let Some(places) = self.work.as_ref().and_then(|w| w.places_if_mapped(&spec)) {
            return Ok(places);
        }
        let sh = &*self.shared;
        let mut g = lock(&sh.slot);
        g.work = self.work.take();
        g.spec = spec;
        g.result = None;
        g.state = State::Request;
        sh.request.notify_one();
        while g.state != State::Done {
            g = sh.done.wait(g).unwrap_or_else(PoisonError::into_inner);
        }
        g.state = State::Idle;
        self.work = g.work.take();
        match g.result.take() {
            Some(r) => r,
            None => Err(PlayerError::Stopped {
                path: self.path.clone(),
                reason: "no result".into(),
            }),
        }
    }
}

impl Drop for Pool {
    /// Stop the service job, terminate the pool and join its threads.
    fn drop(&mut self) {
        lock(&self.shared.slot).state = State::Shutdown;
        self.shared.request.notify_one();
        drop(self.threads.take());
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}

/// The service loop on a pool worker: produce frames on request until shutdown. Parallel work
/// it starts is split onto this worker's deque (no allocation), and the other workers steal it.
fn serve(sh: &Shared) {
    loop {
        let mut g = lock(&sh.slot);
        loop {
            match g.state {
                State::Request => break,
                State::Shutdown => return,
                State::Idle | State::Done => {
                    g = sh.request.wait(g).unwrap_or_else(PoisonError::into_inner)
                }
            }
        }
        let spec = g.spec;
        let mut work = g.work.take();
        drop(g);
        let result = match work.as_mut() {
            None => None,
            Some(w) => Some(match catch_unwind(AssertUnwindSafe(|| w.produce(&spec))) {
                Ok(r) => r,
                Err(p) => Err(PlayerError::Stopped {
                    path: w.pkg.path().to_path_buf(),
                    reason: format!(
                        "panic while producing frame {}: {}",
                        spec.frame,
                        panic_text(&p)
                    ),
                }),
            }),
        };
        let mut g = lock(&sh.slot);
        g.work = work;
        g.result = result;
        if g.state == State::Request {
            g.state = State::Done;
        }
        sh.done.notify_one();
    }
}

fn panic_text(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}
