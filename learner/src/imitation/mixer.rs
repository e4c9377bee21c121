//! Who flies each env of an imitation rollout, step by step: DAgger's β coin, and an optional
//! teacher roll-in at the start of episodes.
//!
//! **Why a roll-in.** Every episode starts in the start cube, at rest, so a DAgger round sees the
//! start of the track in every episode and a later stretch only when the β-mixture survives to
//! it. The students' crashes cluster where the track is entered at speed (the lap change, gate 6
//! into gates 0 and 1: docs/results.md, "Where the second lap ends"), which the students reach
//! in about half of their episodes. With a roll-in, a share of the episodes begin with the teacher
//! flying for a random number of steps; the mixture then takes over wherever the teacher is, with
//! a history window of real flight, so the later stretches are entered as often as the start.
//! The roll-in's own steps are teacher flight, labelled like every step. Measured at 5M on SplitS
//! it did not lower the lap change's crashes (docs/results.md, "A teacher roll-in for DAgger"),
//! so it is off by default.

use serde::{Deserialize, Serialize};
use sim::Rng;

use crate::error::LearnerError;

/// The teacher flies the first L steps of some episodes, then the β-mixture (off by default).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct RollIn {
    /// Share of episodes that begin with a roll-in (0: none).
    pub prob: f64,
    /// Longest roll-in, control steps; a rolled-in episode draws L uniformly in 1..=max_steps.
    pub max_steps: u32,
}

impl RollIn {
    pub fn is_on(&self) -> bool {
        self.prob > 0.0 && self.max_steps > 0
    }

    pub fn validate(&self) -> Result<(), LearnerError> {
        if !(0.0..=1.0).contains(&self.prob) {
            return Err(LearnerError::Config { key: "il.rollin.prob", reason: "must be in [0, 1]".into() });
        }
        Ok(())
    }
}

/// Per env: the steps of roll-in left in its current episode, and the streams that decide.
#[derive(Clone, Debug)]
pub struct Mixer {
    beta: f64,
    rollin: RollIn,
    left: Vec<u32>,
    /// Draws roll-in lengths; separate from the β coin so that with the roll-in off the coin's
    /// stream (and every run made before the roll-in existed) is unchanged.
    rollin_rng: Rng,
}

impl Mixer {
    /// `n` envs at the start of their first episode; `seed` seeds the roll-in draws.
    pub fn new(n: usize, beta: f64, rollin: RollIn, seed: u64) -> Self {
        let mut m = Self { beta, rollin, left: vec![0; n], rollin_rng: Rng::derive(seed, 0x4011_0001) };
        for e in 0..n {
            m.draw(e);
        }
        m
    }

    fn draw(&mut self, e: usize) {
        self.left[e] = if self.rollin.is_on() && self.rollin_rng.bernoulli(self.rollin.prob) {
            1 + self.rollin_rng.below(u64::from(self.rollin.max_steps)) as u32
        } else {
            0
        };
    }

    /// Who acts this step, per env (true: the teacher). One β coin per env per step from `coin`,
    /// drawn whether or not the env is rolling in.
    pub fn choose(&mut self, coin: &mut Rng, teacher_acts: &mut [bool]) {
        for (t, left) in teacher_acts.iter_mut().zip(self.left.iter_mut()) {
            let flip = coin.bernoulli(self.beta);
            *t = *left > 0 || flip;
            *left = left.saturating_sub(1);
        }
    }

    /// After the step: envs whose episode ended start the next one with a fresh draw.
    pub fn end_step(&mut self, terminated: &[bool], truncated: &[bool]) {
        for e in 0..self.left.len() {
            if terminated[e] || truncated[e] {
                self.draw(e);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Off: the mixer is the β coin alone, draw for draw.
    #[test]
    fn without_a_roll_in_it_is_the_beta_coin() {
        let (n, beta) = (8, 0.3);
        let mut m = Mixer::new(n, beta, RollIn::default(), 5);
        let (mut a, mut b) = (Rng::new(1), Rng::new(1));
        let mut acts = vec![false; n];
        for _ in 0..50 {
            m.choose(&mut a, &mut acts);
            let want: Vec<bool> = (0..n).map(|_| b.bernoulli(beta)).collect();
            assert_eq!(acts, want);
            m.end_step(&[true; 8], &[false; 8]);
        }
    }

    /// With β = 0 the teacher acts exactly during the roll-in: a run of L ≤ max_steps steps at
    /// the start of a rolled-in episode, none otherwise, and about `prob` of the episodes roll in.
    #[test]
    fn the_teacher_flies_the_first_steps_of_rolled_in_episodes() {
        let (n, max, len) = (64, 40u32, 50);
        let rollin = RollIn { prob: 0.5, max_steps: max };
        let mut m = Mixer::new(n, 0.0, rollin, 9);
        let mut coin = Rng::new(2);
        let mut acts = vec![false; n];
        let (mut episodes, mut rolled, mut lengths) = (0usize, 0usize, Vec::new());
        for _episode in 0..20 {
            let mut run = vec![0u32; n];
            for t in 0..len {
                m.choose(&mut coin, &mut acts);
                for e in 0..n {
                    if acts[e] {
                        assert_eq!(run[e], t as u32, "env {e}: the teacher's steps are a prefix");
                        run[e] += 1;
                    }
                }
                let done = vec![t == len - 1; n];
                m.end_step(&done, &vec![false; n]);
            }
            for r in run {
                episodes += 1;
                assert!(r <= max);
                if r > 0 {
                    rolled += 1;
                    lengths.push(r);
                }
            }
        }
        // Binomial(1280, 0.5): σ ≈ 0.014; 4σ bounds.
        let share = rolled as f64 / episodes as f64;
        assert!((share - 0.5).abs() < 0.056, "rolled-in share {share}");
        assert!(lengths.contains(&1) && lengths.contains(&max), "L covers 1..=max");
        let mean = lengths.iter().map(|&l| l as f64).sum::<f64>() / lengths.len() as f64;
        assert!((mean - 20.5).abs() < 2.0, "mean roll-in {mean}");
    }

    #[test]
    fn a_share_outside_the_unit_interval_is_refused() {
        let e = RollIn { prob: 1.5, max_steps: 10 }.validate().unwrap_err();
        assert!(e.to_string().contains("il.rollin.prob"), "{e}");
        assert!(RollIn { prob: f64::NAN, max_steps: 10 }.validate().is_err());
    }
}
