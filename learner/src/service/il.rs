//! Phase II (BC / DAgger) served over gRPC: `imitation::run_imitation_with` — the in-process
//! driver with its rounds, aggregation, `StudentTrainer`, learning-rate schedule, checkpoints and
//! resume — with [`GrpcRounds`] in place of in-process collection. Each round publishes the
//! student with the teacher and β, opens the ledger for exactly the round's samples, and
//! assembles the actors' labelled frames into the round's `FrameDataset`.

use proto::v1::{IterationMetrics, PolicySnapshot};
use proto::{CriticInput, ObsMode, Phase};
use sim::Rng;
use tokio::sync::mpsc;
use transport::ingest::VersionCell;

use crate::error::LearnerError;
use crate::imitation::{
    CollectOutput, CollectSpec, Expert, ImitationConfig, RollIn, RoundSource, StudentTrainer,
};
use crate::metrics::MetricsLine;
use crate::service::hub::PolicyHub;
use crate::service::labelled::RoundAssembler;
use crate::service::ledger::Ledger;
use crate::service::progress::Progress;
use crate::service::sink::{Admission, BatchShape, LearnerSink, Piece};

/// The policy version a DAgger round collects with: one version per round after `base`, and
/// `base + rounds + 1` for the final student.
pub fn round_version(base: u64, round: usize) -> u64 {
    base + 1 + round as u64
}

/// The IL snapshot: the student (who acts with probability 1 − β) with the phase's samples it
/// was trained on, the teacher, β and the teacher's roll-in.
pub fn il_snapshot(
    tag: (u64, u64),
    (obs_mode, frame_dim, history): (ObsMode, usize, usize),
    student: Vec<u8>,
    teacher: Vec<u8>,
    (beta, rollin): (f64, RollIn),
) -> PolicySnapshot {
    let mut s = PolicyHub::snapshot(tag, Phase::Il, obs_mode, (frame_dim, history, 4), student);
    s.teacher_weights = teacher;
    s.teacher_execute_prob = beta;
    s.teacher_rollin_prob = rollin.prob;
    s.teacher_rollin_max_steps = rollin.max_steps;
    s
}

/// Rounds collected by remote actors.
pub struct GrpcRounds {
    pub sink: LearnerSink,
    pub hub: PolicyHub,
    pub version: VersionCell,
    pub progress: Progress,
    pub cfg: ImitationConfig,
    /// Versions of the rounds are `round_version(base, r)`.
    pub base_version: u64,
    /// T of the actors' batches.
    pub rollout_steps: usize,
    pub history: usize,
    /// Corner or embedding frames, `frame_dim` floats each.
    pub obs_mode: ObsMode,
    pub frame_dim: usize,
    pub teacher_bytes: Vec<u8>,
    pub queue: usize,
}

impl GrpcRounds {
    pub fn shape(&self) -> BatchShape {
        BatchShape {
            phase: Phase::Il,
            obs_mode: self.obs_mode,
            obs_dim: self.frame_dim,
            critic_input: CriticInput::None,
            action_dim: 4,
            steps: self.rollout_steps,
            history_len: self.history,
        }
    }
}

impl RoundSource for GrpcRounds {
    fn collect_round(
        &mut self,
        round: usize,
        spec: &CollectSpec<'_>,
        _teacher: &Expert,
        student: &StudentTrainer,
        _mix: &mut Rng,
    ) -> Result<CollectOutput, LearnerError> {
        // `ServicePlan::validate` refuses the auxiliary loss; its labels would not fit.
        debug_assert!(!spec.aux_labels);
        // The actors draw who acts from their own streams; the learner's mixing stream is unused.
        let v = round_version(self.base_version, round);
        let bytes = student.policy()?.to_bytes()?;
        let budget = (spec.num_envs * spec.steps_per_env) as u64;
        // The student has been trained on the rounds before this one.
        let before: u64 = self.cfg.steps_per_env()[..round].iter().map(|&s| (s * spec.num_envs) as u64).sum();
        let snap = il_snapshot(
            (v, before),
            (self.obs_mode, self.frame_dim, self.history),
            bytes,
            self.teacher_bytes.clone(),
            (spec.beta, spec.rollin),
        );
        let (tx, mut rx) = mpsc::channel(self.queue.max(1));
        // Version first: an actor that already has the new snapshot is never "from the future".
        self.version.set(v);
        self.hub.publish(snap);
        let ledger = Ledger::new(budget, 0, spec.num_envs, self.rollout_steps);
        self.sink.switch(self.shape(), ledger, tx, Admission::ExactVersion);
        self.progress.update(|p| {
            p.policy_version = v;
            p.accepted_samples = before;
        });
        let mut asm = RoundAssembler::new(self.frame_dim, 4, self.obs_mode.fill());
        while (asm.len() as u64) < budget {
            match rx.blocking_recv() {
                Some(Piece::Labelled(p)) => asm.add(&p),
                Some(Piece::Rollout(_)) => {
                    return Err(LearnerError::Source("a PPO piece in the imitation phase".into()));
                }
                None => return Err(LearnerError::Source("the ingest service has stopped".into())),
            }
            let got = asm.len() as u64;
            self.progress.update(|p| p.accepted_samples = before + got);
        }
        self.sink.close();
        if asm.unlinked > 0 {
            tracing::info!(round, unlinked = asm.unlinked, "frames whose predecessor batch was not taken");
        }
        let mut m = IterationMetrics {
            iteration: round as u64 + 1,
            global_step: before + budget,
            series: "il_collect".into(),
            ..IterationMetrics::default()
        };
        m.values.insert("il/unlinked_windows".into(), asm.unlinked as f64);
        self.progress.push_metrics(m);
        Ok(asm.finish())
    }
}

/// A metrics line of the in-process driver as a progress record (series = the line's phase).
pub fn to_record(line: &MetricsLine, phase: proto::v1::Phase) -> IterationMetrics {
    IterationMetrics {
        iteration: line.iteration,
        global_step: line.global_step,
        values: line.values.iter().map(|(k, v)| (k.clone(), *v)).collect(),
        phase: phase.into(),
        series: line.phase.clone(),
        ..IterationMetrics::default()
    }
}
