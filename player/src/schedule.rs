//! The endless, seeded walk over the transition table, as a stream of [`FrameSpec`]s (which
//! sources each output frame blends, and with which weight). Pure: no I/O, no frame data, no
//! allocation after construction.
//!
//! # The walk
//!
//! What a choice means (legal choices, the frames it shows, the crossfade of eq. 2 before a
//! leap, the next decision node) is the playback contract, [`cloudloop_format::playback`]; this
//! module follows it, blending with [`crate::blend::crossfade`]. The choice for output frame `l`
//! is drawn when output frame `l - m` is produced (the frame that shows the previous landing), so
//! the blends before `l` already know their second source.
//!
//! # Start
//!
//! Output frame 0 shows source `start`. The first decision node is the smallest in-component node
//! `d >= start + m` (so the first `m` frames are plain). If there is none, it is the smallest
//! in-component node `d >= start`; then the first decision lies less than `m` frames after the
//! start, its blends are cut at output frame 0, and when `d == start` output frame 0 already shows
//! the first choice. If there is no in-component node `>= start` either, `start` lies past the
//! region endless playback can reach: the schedule *snaps* to the smallest in-component node and
//! plays from there ([`Schedule::start`], [`Schedule::start_adjusted`]).
//!
//! # Randomness (a stable contract)
//!
//! One [`ChaCha8Rng`] seeded with `seed.to_le_bytes()` followed by 24 zero bytes. Exactly one
//! draw per decision, single-choice rows included, in decision order:
//! `u = (next_u64() >> 11) · 2^-53`, and the choice is the first target whose cumulative
//! probability (the row's `f32` probabilities summed in `f64`, in target order) exceeds `u`, or
//! the last target when rounding leaves `u` at or above the sum. No `rand` distribution is used,
//! so the stream is the same on every platform and version of this crate's dependencies that
//! keep ChaCha8 as specified.

use cloudloop_format::playback::{self, TableError};
use cloudloop_format::{Package, TransitionTable};
use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// What one output frame shows: `w·V_a + (1-w)·V_b`, or `V_a` alone when `b` is `None` (then
/// `w == 1`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FrameSpec {
    /// Output frame number l, from 0.
    pub frame: u64,
    /// First source frame (the natural continuation in a crossfade).
    pub a: u32,
    /// Second source frame of a crossfade (the leap target's predecessor), if any.
    pub b: Option<u32>,
    /// Weight of `a`, in (0, 1]; exactly 1 when nothing is blended.
    pub w: f32,
}

impl FrameSpec {
    /// Whether the frame blends two sources.
    pub fn is_crossfade(&self) -> bool {
        self.b.is_some()
    }
}

/// A decision already drawn but not yet reached by the output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decision {
    /// The output frame `l` the decision is for.
    pub frame: u64,
    /// The decision node `i` (the source frame output frame `l` would show).
    pub node: u32,
    /// The chosen target `j` (`j == node`: no leap).
    pub choice: u32,
}

/// Why a schedule cannot be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ScheduleError {
    /// The table breaks the playback contract ([`playback::check_table`]).
    #[error("transition table: {0}")]
    Table(#[from] TableError),
    #[error("start frame {start} is outside 0..{frames}")]
    StartOutOfRange { start: u32, frames: u32 },
    /// A schedule built for another frame count or interval than the package's.
    #[error(
        "the schedule is for {frames} frames with interval {interval}, the package has \
         {package_frames} frames with interval {package_interval}"
    )]
    Mismatch {
        frames: u32,
        interval: u32,
        package_frames: u32,
        package_interval: u32,
    },
}

/// The endless output schedule: an infinite [`Iterator`] of [`FrameSpec`]s.
///
/// Construction copies what it needs from the table (in-component rows as flat target and
/// cumulative-probability arrays). The table satisfies the playback contract
/// ([`playback::check_table`]: checked by [`Schedule::new`], and by [`Package::open`] for
/// [`Schedule::for_package`]), so the walk can never index outside `0..n` or leave the
/// component. After that, [`Schedule::next_spec`] does no allocation and cannot fail.
#[derive(Debug, Clone)]
pub struct Schedule {
    n: u32,
    m: u32,
    seed: u64,
    requested_start: u32,
    start: u32,
    adjusted: bool,
    /// Row `i` of the flat arrays is `offsets[i]..offsets[i + 1]` (empty outside the component).
    offsets: Vec<u32>,
    targets: Vec<u32>,
    cumulative: Vec<f64>,
    rng: ChaCha8Rng,
    /// Next output frame to produce.
    frame: u64,
    /// Output frame `seg_frame` shows `seg_src` (start of the current plain run).
    seg_frame: u64,
    seg_src: u32,
    pending: Decision,
    first: Decision,
    /// A scripted schedule ([`Schedule::looped`]): the choices of the loop's decisions, in
    /// order, replayed cyclically instead of drawing; empty for the random walk.
    script: Vec<u32>,
    /// Index in `script` of the next choice.
    script_pos: usize,
}

impl Schedule {
    /// Build the schedule for `table` (n = `frames` rows), interval `m`, `seed`, `start`; the
    /// table is checked against the playback contract first.
    pub fn new(
        table: &TransitionTable,
        frames: u32,
        interval: u32,
        seed: u64,
        start: u32,
    ) -> Result<Schedule, ScheduleError> {
        playback::check_table(table, frames as usize, interval as usize)?;
        Schedule::checked(table, frames, interval, seed, start)
    }

    /// The schedule of `pkg`'s own transition table (checked when the package was opened).
    pub fn for_package(pkg: &Package, seed: u64, start: u32) -> Result<Schedule, ScheduleError> {
        let meta = pkg.meta();
        Schedule::checked(pkg.transitions(), meta.frames, meta.interval, seed, start)
    }

    /// [`Schedule::new`] for a table that satisfies [`playback::check_table`].
    fn checked(
        table: &TransitionTable,
        frames: u32,
        interval: u32,
        seed: u64,
        start: u32,
    ) -> Result<Schedule, ScheduleError> {
        let (n, m) = (frames, interval);
        if start >= n {
            return Err(ScheduleError::StartOutOfRange { start, frames: n });
        }
        let comp = &table.in_component;
        let smallest_from = |from: u64| (from..n as u64).find(|&d| comp[d as usize]);
        // check_table guarantees a component node.
        let first_node = smallest_from(0).unwrap_or(0) as u32;

        let mut offsets = Vec::with_capacity(n as usize + 1);
        let mut targets = Vec::new();
        let mut cumulative = Vec::new();
        offsets.push(0u32);
        for (row, &inside) in table.rows.iter().zip(comp) {
            if inside {
                let mut sum = 0f64;
                for (&j, &p) in row.targets.iter().zip(&row.probs) {
                    sum += p as f64;
                    targets.push(j);
                    cumulative.push(sum);
                }
            }
            offsets.push(targets.len() as u32);
        }

        let (eff_start, adjusted) = match smallest_from(start as u64) {
            Some(_) => (start, false),
            None => (first_node, true),
        };
        // Smallest in-component d >= start + m, else >= start (exists by construction).
        let d = smallest_from(eff_start as u64 + m as u64)
            .or_else(|| smallest_from(eff_start as u64))
            .unwrap_or(first_node as u64) as u32;

        let mut seed_bytes = [0u8; 32];
        seed_bytes[..8].copy_from_slice(&seed.to_le_bytes());
        let mut s = Schedule {
            n,
            m,
            seed,
            requested_start: start,
            start: eff_start,
            adjusted,
            offsets,
            targets,
            cumulative,
            rng: ChaCha8Rng::from_seed(seed_bytes),
            frame: 0,
            seg_frame: 0,
            seg_src: eff_start,
            pending: Decision {
                frame: 0,
                node: 0,
                choice: 0,
            },
            first: Decision {
                frame: 0,
                node: 0,
                choice: 0,
            },
            script: Vec::new(),
            script_pos: 0,
        };
        let choice = s.draw(d);
        s.pending = Decision {
            frame: (d - eff_start) as u64,
            node: d,
            choice,
        };
        s.first = s.pending;
        Ok(s)
    }

    /// The schedule that plays a closed walk of `decisions` (`(node, choice)` pairs, each
    /// choice legal at its node and `choice + m` the next decision's node, the last one leading
    /// back to the first) forever: output frame `t·m` shows the landing `V_choice` of decision
    /// `t mod K`, and the crossfade before each leap follows the playback contract, across the
    /// wrap too. Built by [`crate::Loop::schedule`], which guarantees that shape; `None` when
    /// `decisions` is empty, `m == 0`, or a pair breaks the shape.
    pub(crate) fn looped(frames: u32, interval: u32, decisions: &[(u32, u32)]) -> Option<Schedule> {
        let (n, m) = (frames, interval);
        let k = decisions.len();
        let closed = (0..k).all(|t| {
            let (v, c) = decisions[t];
            playback::is_legal_choice(v as usize, c as usize, n as usize, m as usize)
                && decisions[(t + 1) % k].0 == c + m
        });
        if k == 0 || m == 0 || !closed {
            return None;
        }
        let (node, choice) = decisions[0];
        let first = Decision {
            frame: 0,
            node,
            choice,
        };
        Some(Schedule {
            n,
            m,
            seed: 0,
            requested_start: choice,
            start: choice,
            adjusted: false,
            offsets: Vec::new(),
            targets: Vec::new(),
            cumulative: Vec::new(),
            rng: ChaCha8Rng::from_seed([0; 32]),
            frame: 0,
            seg_frame: 0,
            seg_src: choice,
            pending: first,
            first,
            script: decisions.iter().map(|d| d.1).collect(),
            script_pos: 1 % k,
        })
    }

    /// The loop length in output frames of a `Schedule::looped` schedule (it repeats with this
    /// period); `None` for the random walk.
    pub fn loop_length(&self) -> Option<u64> {
        (!self.script.is_empty()).then(|| self.script.len() as u64 * self.m as u64)
    }

    /// One uniform draw and the row's choice (see the module docs: a stable contract). A
    /// looped schedule takes its next scripted choice instead (no draw).
    fn draw(&mut self, node: u32) -> u32 {
        if let Some(&c) = self.script.get(self.script_pos) {
            self.script_pos = (self.script_pos + 1) % self.script.len();
            return c;
        }
        let lo = self.offsets[node as usize] as usize;
        let hi = self.offsets[node as usize + 1] as usize;
        let u = (self.rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
        let row = &self.cumulative[lo..hi];
        let k = row.iter().position(|&c| c > u).unwrap_or(row.len() - 1);
        self.targets[lo + k]
    }

    /// The next output frame (the walk is endless: this never fails).
    pub fn next_spec(&mut self) -> FrameSpec {
        let f = self.frame;
        self.frame += 1;
        let d = self.pending;
        if f == d.frame {
            // Landing: show V_j, then draw the decision m frames ahead (node j + m).
            self.seg_frame = f;
            self.seg_src = d.choice;
            let node = d.choice + self.m;
            let choice = self.draw(node);
            self.pending = Decision {
                frame: f + self.m as u64,
                node,
                choice,
            };
            return FrameSpec {
                frame: f,
                a: d.choice,
                b: None,
                w: 1.0,
            };
        }
        let k = d.frame - f; // 1 ..= m (or more before the first decision)
        if d.choice != d.node && k < self.m as u64 {
            let k = k as u32;
            FrameSpec {
                frame: f,
                a: d.node - k,
                b: Some(d.choice - k),
                w: playback::leap_weight(k, self.m),
            }
        } else {
            FrameSpec {
                frame: f,
                a: self.seg_src + (f - self.seg_frame) as u32,
                b: None,
                w: 1.0,
            }
        }
    }

    /// The effective start: the requested one, or the node it was snapped to.
    pub fn start(&self) -> u32 {
        self.start
    }
    /// The start frame that was asked for.
    pub fn requested_start(&self) -> u32 {
        self.requested_start
    }
    /// Whether the requested start lay past the reachable region and was snapped.
    pub fn start_adjusted(&self) -> bool {
        self.adjusted
    }
    pub fn seed(&self) -> u64 {
        self.seed
    }
    /// Leap interval m.
    pub fn interval(&self) -> u32 {
        self.m
    }
    /// Source frame count n.
    pub fn frames(&self) -> u32 {
        self.n
    }
    /// The next output frame number.
    pub fn position(&self) -> u64 {
        self.frame
    }
    /// The first decision of the walk (node, output frame, choice).
    pub fn first_decision(&self) -> Decision {
        self.first
    }
    /// The decision drawn for the next decision frame not yet produced.
    pub fn pending_decision(&self) -> Decision {
        self.pending
    }
}

impl Iterator for Schedule {
    type Item = FrameSpec;
    fn next(&mut self) -> Option<FrameSpec> {
        Some(self.next_spec())
    }
    fn size_hint(&self) -> (usize, Option<usize>) {
        (usize::MAX, None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cloudloop_format::TransitionRow;

    fn row(targets: &[u32], probs: &[f32]) -> TransitionRow {
        TransitionRow {
            targets: targets.to_vec(),
            probs: probs.to_vec(),
        }
    }

    /// n = 12, m = 2, component 4..=11: rows with two choices.
    fn table() -> TransitionTable {
        let n = 12u32;
        let rows = (0..n)
            .map(|i| match i {
                0..=3 => row(&[0], &[1.0]), // outside: never used (would be invalid as a leap)
                4..=7 => row(&[2, i], &[0.5, 0.5]),
                _ => row(&[3, 6], &[0.25, 0.75]),
            })
            .collect();
        TransitionTable {
            rows,
            in_component: (0..n).map(|i| i >= 4).collect(),
            reachable_frames: 10,
        }
    }

    #[test]
    fn draws_follow_the_documented_rule() {
        let t = table();
        let seed = 42u64;
        let mut s = Schedule::new(&t, 12, 2, seed, 0).unwrap();
        // Independent replay of the draw rule.
        let mut bytes = [0u8; 32];
        bytes[..8].copy_from_slice(&seed.to_le_bytes());
        let mut rng = ChaCha8Rng::from_seed(bytes);
        let pick = |rng: &mut ChaCha8Rng, node: u32| {
            let r = &t.rows[node as usize];
            let u = (rng.next_u64() >> 11) as f64 / 9007199254740992.0;
            let mut c = 0f64;
            for (&j, &p) in r.targets.iter().zip(&r.probs) {
                c += p as f64;
                if c > u {
                    return j;
                }
            }
            *r.targets.last().unwrap()
        };
        let mut node = 4; // smallest in-component >= 0 + 2
        for _ in 0..500 {
            let d = s.pending_decision();
            assert_eq!(d.node, node);
            assert_eq!(d.choice, pick(&mut rng, node));
            while s.position() <= d.frame {
                s.next_spec();
            }
            node = d.choice + 2;
        }
    }

    #[test]
    fn rejects_unplayable_tables() {
        let t = table();
        assert_eq!(
            Schedule::new(&t, 12, 0, 0, 0).unwrap_err(),
            ScheduleError::Table(TableError::ZeroInterval)
        );
        assert!(matches!(
            Schedule::new(&t, 12, 2, 0, 12),
            Err(ScheduleError::StartOutOfRange { start: 12, .. })
        ));
        assert!(matches!(
            Schedule::new(&t, 13, 2, 0, 0),
            Err(ScheduleError::Table(TableError::TableSize { .. }))
        ));
        let mut none = t.clone();
        none.in_component = vec![false; 12];
        assert_eq!(
            Schedule::new(&none, 12, 2, 0, 0).unwrap_err(),
            ScheduleError::Table(TableError::NoComponent)
        );
        // A leap whose next node leaves the component.
        let mut out = t.clone();
        out.rows[9] = row(&[1, 6], &[0.5, 0.5]);
        assert!(matches!(
            Schedule::new(&out, 12, 2, 0, 0),
            Err(ScheduleError::Table(TableError::BadTarget {
                row: 9,
                target: 1,
                ..
            }))
        ));
        // "No leap" too close to the end.
        let mut end = t.clone();
        end.rows[10] = row(&[10], &[1.0]);
        assert!(matches!(
            Schedule::new(&end, 12, 2, 0, 0),
            Err(ScheduleError::Table(TableError::BadTarget { row: 10, .. }))
        ));
        let mut empty = t;
        empty.rows[5] = row(&[], &[]);
        assert_eq!(
            Schedule::new(&empty, 12, 2, 0, 0).unwrap_err(),
            ScheduleError::Table(TableError::EmptyRow { row: 5 })
        );
    }

    #[test]
    fn start_rules() {
        let t = table();
        // Plain start: first decision at the smallest node >= start + m.
        let s = Schedule::new(&t, 12, 2, 7, 3).unwrap();
        assert_eq!((s.start(), s.start_adjusted()), (3, false));
        assert_eq!((s.first_decision().node, s.first_decision().frame), (5, 2));
        // Near the end: no node >= start + m, so the smallest >= start (= start itself here).
        let mut s = Schedule::new(&t, 12, 2, 7, 11).unwrap();
        assert_eq!(s.first_decision().node, 11);
        assert_eq!(s.first_decision().frame, 0);
        let f0 = s.next_spec();
        assert_eq!(f0.a, s.first_decision().choice);
        // Outside the reachable region: snapped to the smallest in-component node.
        let mut c = t.clone();
        c.in_component[11] = false;
        c.in_component[10] = false;
        for r in &mut c.rows[4..10] {
            *r = row(&[2, 3], &[0.5, 0.5]);
        }
        let mut s = Schedule::new(&c, 12, 2, 7, 10).unwrap();
        assert_eq!(
            (s.start(), s.requested_start(), s.start_adjusted()),
            (4, 10, true)
        );
        assert_eq!(s.next_spec().a, 4);
    }
}
