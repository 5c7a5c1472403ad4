//! What an open package knows of its file on disk, and which raw chunks it has checked.
//!
//! [`Stamp`] is the file's length, modification time and status-change time from the `fstat` at
//! open; [`crate::Package::check_unchanged`] compares a fresh `fstat` against it. Any write to
//! the file (`write`, `truncate`, a shared writable map flushed to it) updates mtime and ctime,
//! and anything that resets mtime afterwards (`touch -d`, `utimensat`) updates ctime, which no
//! unprivileged call can set back. A new length or mtime is an error (the file was written);
//! a new ctime alone is also what harmless operations leave (a rename, `chmod`, a hard link, the
//! path replaced by a new bake, which unlinks the open inode), so it is not an error: it makes
//! the package forget its remembered checks, and the rewritten chunks of a writer that set the
//! mtime back fail their checksum when next used. So with an unchanged stamp the bytes under
//! the map are the bytes that were checked, up to the timestamps' granularity.
//!
//! [`Checked`] remembers which raw chunks passed their CRC-32 ([`crate::Package::check_chunk`]),
//! so a player checks each chunk of a raw package once instead of at every showing (issue 15).
//! Remembering is sound only when a later rewrite is guaranteed a different stamp, i.e. when
//! the stamp is older than the timestamp granularity: a file written, opened, checked and
//! rewritten within the same clock tick keeps its mtime and ctime (git's "racily clean"
//! problem). Until the newest of the two times is [`RACY_FINE`] in the past (or [`RACY_COARSE`]
//! for whole-second timestamps, as FAT, ext3 and some network file systems keep), every check
//! is computed and nothing is remembered. Bytes read into memory ([`crate::ReadMode::Read`],
//! [`crate::Package::from_bytes`]) cannot change, so their checks are remembered at once.

use std::fs::Metadata;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::RwLock;
use std::time::{Duration, SystemTime};

/// How long after its newest timestamp a file with sub-second timestamps is trusted to get a
/// new timestamp on any further write: Linux stamps files from its coarse clock, one tick (at
/// most 10 ms at HZ = 100) of granularity; 100 ms leaves room.
pub const RACY_FINE: Duration = Duration::from_millis(100);
/// The same for a file whose mtime and ctime both fall on whole seconds (FAT keeps 2 s).
pub const RACY_COARSE: Duration = Duration::from_secs(3);

/// Length, mtime and ctime of a file, `(seconds, nanoseconds)` since the epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Stamp {
    len: u64,
    mtime: (i64, i64),
    pub(super) ctime: (i64, i64),
}

impl Stamp {
    pub(super) fn of(md: &Metadata) -> Stamp {
        #[cfg(unix)]
        let (mtime, ctime) = {
            use std::os::unix::fs::MetadataExt;
            ((md.mtime(), md.mtime_nsec()), (md.ctime(), md.ctime_nsec()))
        };
        #[cfg(not(unix))]
        let (mtime, ctime) = {
            let t = md
                .modified()
                .ok()
                .and_then(|t| t.duration_since(SystemTime::UNIX_EPOCH).ok())
                .map_or((0, 0), |d| {
                    (d.as_secs() as i64, i64::from(d.subsec_nanos()))
                });
            (t, t)
        };
        Stamp {
            len: md.len(),
            mtime,
            ctime,
        }
    }

    /// The length at open differs from `now`'s: touching the map past the new end would fault.
    pub(super) fn length_change(&self, now: &Stamp) -> Option<String> {
        (now.len != self.len).then(|| format!("length {} is now {}", self.len, now.len))
    }

    /// A length or modification-time change, for [`crate::Error::Changed`]; `None` if neither.
    pub(super) fn content_change(&self, now: &Stamp) -> Option<String> {
        let show = |(s, ns): (i64, i64)| format!("{s}.{ns:09}");
        self.length_change(now).or_else(|| {
            (now.mtime != self.mtime).then(|| {
                format!(
                    "rewritten in place: modification time {} is now {}",
                    show(self.mtime),
                    show(now.mtime)
                )
            })
        })
    }

    /// When a further write is sure to change mtime or ctime, if the last status change was at
    /// `ctime`.
    fn settled_at(&self, ctime: (i64, i64)) -> SystemTime {
        let newest = self.mtime.max(ctime);
        let coarse = self.mtime.1 == 0 && ctime.1 == 0;
        let at = u64::try_from(newest.0).map_or(SystemTime::UNIX_EPOCH, |s| {
            SystemTime::UNIX_EPOCH + Duration::new(s, newest.1.clamp(0, 999_999_999) as u32)
        });
        at + if coarse { RACY_COARSE } else { RACY_FINE }
    }
}

/// Raw chunks whose CRC-32 passed, one bit per chunk record, and how many checks ran.
#[derive(Debug)]
pub(super) struct Checked {
    bits: Box<[AtomicU64]>,
    /// The file at open (`None`: bytes in memory, which cannot change).
    stamp: Option<Stamp>,
    /// The ctime last seen, and the generation of the remembered checks; a write lock to forget
    /// them, a read lock to add one, so a check that raced a change is not remembered.
    seen: RwLock<Seen>,
    settled: AtomicBool,
    computed: AtomicU64,
}

#[derive(Debug, Clone, Copy)]
struct Seen {
    ctime: (i64, i64),
    generation: u64,
}

impl Checked {
    pub(super) fn new(records: usize, stamp: Option<&Stamp>) -> Checked {
        Checked {
            bits: (0..records.div_ceil(64))
                .map(|_| AtomicU64::new(0))
                .collect(),
            stamp: stamp.copied(),
            seen: RwLock::new(Seen {
                ctime: stamp.map_or((0, 0), |s| s.ctime),
                generation: 0,
            }),
            settled: AtomicBool::new(stamp.is_none()),
            computed: AtomicU64::new(0),
        }
    }

    /// The file's stamp at open (`None`: bytes in memory).
    pub(super) fn stamp(&self) -> Option<&Stamp> {
        self.stamp.as_ref()
    }

    fn seen(&self) -> Seen {
        *self.seen.read().unwrap_or_else(|p| p.into_inner())
    }

    pub(super) fn is_checked(&self, record: usize) -> bool {
        self.bits[record / 64].load(Ordering::Acquire) & (1 << (record % 64)) != 0
    }

    /// The generation a check starts in (pass it to [`Checked::passed`]).
    pub(super) fn generation(&self) -> u64 {
        self.seen().generation
    }

    /// Count one computed check that passed, and remember it if the file has settled and
    /// nothing was forgotten since the check began.
    pub(super) fn passed(&self, record: usize, generation: u64) {
        self.computed.fetch_add(1, Ordering::Relaxed);
        let seen = self.seen.read().unwrap_or_else(|p| p.into_inner());
        if seen.generation == generation && self.is_settled(seen.ctime) {
            self.bits[record / 64].fetch_or(1 << (record % 64), Ordering::AcqRel);
        }
    }

    pub(super) fn failed(&self) {
        self.computed.fetch_add(1, Ordering::Relaxed);
    }

    pub(super) fn computed(&self) -> u64 {
        self.computed.load(Ordering::Relaxed)
    }

    /// The file's ctime is now `ctime`: if that is news (a rename, `chmod`, a hard link made or
    /// removed, the path replaced by a new bake — or a rewrite whose writer set the mtime
    /// back), forget every remembered check, so each chunk is hashed again when next used.
    pub(super) fn status_changed(&self, ctime: (i64, i64)) {
        if self.seen().ctime == ctime {
            return;
        }
        let mut seen = self.seen.write().unwrap_or_else(|p| p.into_inner());
        if seen.ctime != ctime {
            seen.ctime = ctime;
            seen.generation += 1;
            self.settled.store(false, Ordering::Relaxed);
            for b in self.bits.iter() {
                b.store(0, Ordering::Release);
            }
        }
    }

    fn is_settled(&self, ctime: (i64, i64)) -> bool {
        if self.settled.load(Ordering::Relaxed) {
            return true;
        }
        let settled = self
            .stamp
            .is_none_or(|s| SystemTime::now() >= s.settled_at(ctime));
        if settled {
            self.settled.store(true, Ordering::Relaxed);
        }
        settled
    }
}
