//! The stage bookkeeping both bake paths share (in memory and bounded): the stage clock that
//! times each stage for the summary and tells the observer, and the transitions stage.

use std::time::Instant;

use crate::pipeline::{BakeError, BakeOptions, Observer, Stage, StageTime};
use crate::transition;

/// The transitions stage of both paths: the model from D, its warnings told and kept.
pub(crate) fn transitions_stage(
    d: &[f64],
    n: usize,
    opts: &BakeOptions,
    obs: &dyn Observer,
    clock: &mut StageClock,
    warnings: &mut Vec<String>,
) -> Result<transition::TransitionModel, BakeError> {
    let t = clock.start(Stage::Transitions, 1);
    let model = transition::build_transitions(d, n, &opts.transition)?;
    for w in &model.warnings {
        obs.warn(w);
    }
    warnings.extend(model.warnings.iter().cloned());
    obs.advance(1);
    clock.end(Stage::Transitions, t);
    Ok(model)
}

/// Times the stages for the summary and tells the observer.
pub(crate) struct StageClock<'a> {
    obs: &'a dyn Observer,
    pub stages: Vec<StageTime>,
}

impl<'a> StageClock<'a> {
    pub fn new(obs: &'a dyn Observer) -> Self {
        StageClock {
            obs,
            stages: Vec::new(),
        }
    }
    /// Start `stage` with `total` steps; returns its start time for [`StageClock::end`].
    pub fn start(&self, stage: Stage, total: u64) -> Instant {
        self.obs.stage_start(stage, total);
        Instant::now()
    }
    pub fn end(&mut self, stage: Stage, t: Instant) {
        let s = t.elapsed().as_secs_f64();
        self.obs.stage_end(stage, s);
        self.stages.push(StageTime {
            stage: stage.name(),
            seconds: s,
        });
    }
}
