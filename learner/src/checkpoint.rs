//! Saving and restoring a [`PpoLearner`]: weights, normalisers, optimiser state, schedule state
//! and RNG, so a resumed run continues where it stopped.
//!
//! A checkpoint is a directory:
//! - `policy.bin` — the actor as a [`Policy`] (config, observation statistics, weights);
//! - `critic.bin`, `critic_norm.bin` — critic weights (burnpack) and its input statistics;
//! - `optim_actor.bpk`, `optim_critic.bpk` — Adam moments (burn's optimiser record);
//! - `learner.json` — version, run-time hyper-parameters, RNG, reward normaliser, configs.
//!
//! It is written to a sibling temp directory and renamed into place, so a crash mid-write leaves
//! the previous checkpoint intact.

use std::fs;
use std::path::{Path, PathBuf};

use burn::tensor::{Bytes, Device};
use policy::burn;
use policy::{Critic, CriticConfig, Policy, RunningNorm, module_from_bytes, module_to_bytes};
use serde::{Deserialize, Serialize};
use sim::Rng;

use crate::error::LearnerError;
use crate::ppo::{PpoConfig, PpoHyper, PpoLearner};
use crate::reward_norm::RewardNormState;

#[derive(Serialize, Deserialize)]
struct LearnerState {
    version: u64,
    hyper: PpoHyper,
    rng: [u64; 4],
    reward_norm: Option<RewardNormState>,
    ppo: PpoConfig,
    critic: CriticConfig,
    n_envs: usize,
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), LearnerError> {
    fs::write(path, bytes).map_err(|e| LearnerError::io(path, e))
}

fn read(path: &Path) -> Result<Vec<u8>, LearnerError> {
    fs::read(path).map_err(|e| LearnerError::io(path, e))
}

fn bad(path: &Path, reason: impl ToString) -> LearnerError {
    LearnerError::Checkpoint { path: path.display().to_string(), reason: reason.to_string() }
}

/// Write one file atomically (a sibling `.tmp` + rename), creating its directory.
pub fn write_file_atomic(path: &Path, bytes: &[u8]) -> Result<(), LearnerError> {
    if let Some(p) = path.parent() {
        fs::create_dir_all(p).map_err(|e| LearnerError::io(p, e))?;
    }
    let tmp = path.with_extension("tmp");
    write(&tmp, bytes)?;
    fs::rename(&tmp, path).map_err(|e| LearnerError::io(path, e))
}

/// Write `files` into `dir` atomically (temp dir + rename). Replacing an existing `dir` takes two
/// renames, `dir → .dir.old` then `.dir.tmp → dir`; a kill between them leaves no `dir`, which
/// [`recover_interrupted`] puts back.
pub fn write_dir_atomic(dir: &Path, files: &[(&str, Vec<u8>)]) -> Result<(), LearnerError> {
    let name = dir
        .file_name()
        .ok_or_else(|| bad(dir, "checkpoint path has no file name"))?
        .to_string_lossy()
        .into_owned();
    let parent = dir.parent().map(Path::to_path_buf).unwrap_or_default();
    if !parent.as_os_str().is_empty() {
        fs::create_dir_all(&parent).map_err(|e| LearnerError::io(&parent, e))?;
    }
    let tmp: PathBuf = parent.join(format!(".{name}.tmp"));
    let old: PathBuf = parent.join(format!(".{name}.old"));
    if tmp.exists() {
        fs::remove_dir_all(&tmp).map_err(|e| LearnerError::io(&tmp, e))?;
    }
    fs::create_dir_all(&tmp).map_err(|e| LearnerError::io(&tmp, e))?;
    for (file, bytes) in files {
        write(&tmp.join(file), bytes)?;
    }
    if old.exists() {
        fs::remove_dir_all(&old).map_err(|e| LearnerError::io(&old, e))?;
    }
    if dir.exists() {
        fs::rename(dir, &old).map_err(|e| LearnerError::io(dir, e))?;
    }
    fs::rename(&tmp, dir).map_err(|e| LearnerError::io(dir, e))?;
    if old.exists() {
        fs::remove_dir_all(&old).map_err(|e| LearnerError::io(&old, e))?;
    }
    Ok(())
}

/// Puts back every directory under `root` (and `root` itself) that a kill inside
/// [`write_dir_atomic`] left only as its `.NAME.old` copy, so that a resumed run finds a
/// checkpoint instead of starting afresh. It restores the previous checkpoint, not the one the
/// killed write had finished in `.NAME.tmp`: one checkpoint's worth of updates is redone. Every
/// resuming entry point calls it first. Returns how many it restored.
pub fn recover_interrupted(root: &Path) -> Result<usize, LearnerError> {
    let mut restored = 0;
    if let (Some(parent), Some(name)) = (root.parent(), root.file_name())
        && !root.exists()
    {
        let old = parent.join(format!(".{}.old", name.to_string_lossy()));
        if old.is_dir() {
            fs::rename(&old, root).map_err(|e| LearnerError::io(root, e))?;
            restored += 1;
        }
    }
    let Ok(entries) = fs::read_dir(root) else { return Ok(restored) };
    let mut subdirs = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| LearnerError::io(root, e))?;
        if !entry.file_type().map_err(|e| LearnerError::io(&entry.path(), e))?.is_dir() {
            continue; // files, and symlinks, which are not followed
        }
        let name = entry.file_name().to_string_lossy().into_owned();
        match name.strip_prefix('.').and_then(|n| n.strip_suffix(".old")) {
            Some(target) => {
                let dir = root.join(target);
                if !dir.exists() {
                    fs::rename(entry.path(), &dir).map_err(|e| LearnerError::io(&dir, e))?;
                    restored += 1;
                    subdirs.push(dir);
                }
            }
            None if !name.starts_with('.') => subdirs.push(entry.path()),
            None => {}
        }
    }
    for d in subdirs {
        restored += recover_interrupted(&d)?;
    }
    Ok(restored)
}

impl PpoLearner {
    /// The checkpoint files of this learner (plus any `extra` files the caller adds).
    pub fn checkpoint_files(&self) -> Result<Vec<(&'static str, Vec<u8>)>, LearnerError> {
        let mut critic_norm = Vec::new();
        self.critic_norm.write_bytes(&mut critic_norm);
        let state = LearnerState {
            version: self.version,
            hyper: self.hyper.clone(),
            rng: self.rng.state(),
            reward_norm: self.reward_norm.as_ref().map(|r| r.state()),
            ppo: self.config().clone(),
            critic: self.critic_config().clone(),
            n_envs: self.n_envs(),
        };
        let opt = |o: &burn::optim::ModuleOptimizer| {
            o.into_bytes()
                .map(|b| b.to_vec())
                .map_err(|e| LearnerError::Checkpoint { path: "optimizer".into(), reason: e.to_string() })
        };
        Ok(vec![
            ("policy.bin", self.policy()?.to_bytes()?),
            ("critic.bin", module_to_bytes(&self.critic)?),
            ("critic_norm.bin", critic_norm),
            ("optim_actor.bpk", opt(&self.opt_actor)?),
            ("optim_critic.bpk", opt(&self.opt_critic)?),
            (
                "learner.json",
                serde_json::to_vec_pretty(&state).map_err(|e| bad(Path::new("learner.json"), e))?,
            ),
        ])
    }

    /// Save to `dir` (replacing what is there, atomically).
    pub fn save(&self, dir: &Path) -> Result<(), LearnerError> {
        write_dir_atomic(dir, &self.checkpoint_files()?)
    }

    /// Restore a learner saved with [`save`](Self::save); `device` is the plain device.
    pub fn load(dir: &Path, device: &Device) -> Result<Self, LearnerError> {
        let state_path = dir.join("learner.json");
        let state: LearnerState =
            serde_json::from_slice(&read(&state_path)?).map_err(|e| bad(&state_path, e))?;
        let policy = Policy::from_bytes(&read(&dir.join("policy.bin"))?, device)?;
        let critic_path = dir.join("critic.bin");
        let skeleton = Critic::new(&state.critic, &mut Rng::new(0), device)?;
        let critic = module_from_bytes(skeleton, &read(&critic_path)?)?;
        let (critic_norm, _) = RunningNorm::read_bytes(&read(&dir.join("critic_norm.bin"))?)?;
        let mut learner = PpoLearner::from_policy(
            state.ppo.clone(),
            &policy,
            state.critic.clone(),
            critic,
            state.n_envs,
            0,
            device,
        )?;
        *learner.critic_norm_mut() = critic_norm;
        let load_opt = |name: &str, o: burn::optim::ModuleOptimizer| {
            let p = dir.join(name);
            let bytes = read(&p)?;
            o.from_bytes(Bytes::from_bytes_vec(bytes)).map_err(|e| bad(&p, e))
        };
        learner.opt_actor = load_opt("optim_actor.bpk", learner.opt_actor.clone())?;
        learner.opt_critic = load_opt("optim_critic.bpk", learner.opt_critic.clone())?;
        learner.version = state.version;
        learner.hyper = state.hyper;
        learner.rng = Rng::from_state(state.rng);
        match (&mut learner.reward_norm, &state.reward_norm) {
            (Some(rn), Some(s)) => rn.restore(s)?,
            (None, None) => {}
            _ => return Err(bad(&state_path, "reward normalisation setting changed")),
        }
        Ok(learner)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_kill_between_the_two_renames_loses_no_checkpoint() {
        let root = std::env::temp_dir().join(format!("bootfly-recover-{}", std::process::id()));
        let _ = fs::remove_dir_all(&root);
        let ckpt = root.join("rl/checkpoint");
        write_dir_atomic(&ckpt, &[("state.json", b"first".to_vec())]).unwrap();
        write_dir_atomic(&ckpt, &[("state.json", b"second".to_vec())]).unwrap();
        assert_eq!(recover_interrupted(&root).unwrap(), 0, "nothing to put back");
        assert!(!root.join("rl/.checkpoint.old").exists(), "a finished write leaves no copy");

        // The third write, killed after its first rename: its files sit in the temp dir (whole,
        // but the recovery does not rely on that).
        let (old, tmp) = (root.join("rl/.checkpoint.old"), root.join("rl/.checkpoint.tmp"));
        fs::create_dir_all(&tmp).unwrap();
        fs::write(tmp.join("state.json"), b"third").unwrap();
        fs::rename(&ckpt, &old).unwrap();
        assert_eq!(recover_interrupted(&root).unwrap(), 1);
        assert_eq!(fs::read(ckpt.join("state.json")).unwrap(), b"second");
        // The next write replaces it as usual.
        write_dir_atomic(&ckpt, &[("state.json", b"fourth".to_vec())]).unwrap();
        assert_eq!(fs::read(ckpt.join("state.json")).unwrap(), b"fourth");
        assert!(!old.exists() && !tmp.exists());

        // The root itself, and an `.old` whose directory exists (left alone).
        fs::rename(&ckpt, &old).unwrap();
        fs::create_dir_all(&ckpt).unwrap();
        assert_eq!(recover_interrupted(&root).unwrap(), 0);
        assert!(old.is_dir(), "a present checkpoint is never overwritten by its old copy");
        let top = root.join("teacher");
        write_dir_atomic(&top, &[("policy.bin", b"p".to_vec())]).unwrap();
        fs::rename(&top, root.join(".teacher.old")).unwrap();
        assert_eq!(recover_interrupted(&top).unwrap(), 1);
        assert_eq!(fs::read(top.join("policy.bin")).unwrap(), b"p");
        let _ = fs::remove_dir_all(&root);
    }
}
