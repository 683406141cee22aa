//! The run directory: how a run starts ([`prepare`]: fresh, resumed or refused), its lock,
//! checkpoint state and tensors, and the actor of a saved checkpoint.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use tch::{Device, Tensor};

use super::{checkpoint_err, pick_device, Result, TrainError};
use crate::agents;
use crate::checkpoint;
use crate::config::Config;
use crate::runs::CheckpointState;

/// The checkpoint a run continues from: its step, directory and `state.json` (read once, by
/// [`prepare`]).
#[derive(Debug, Clone)]
pub struct Resume {
    pub step: u64,
    pub dir: PathBuf,
    pub state: CheckpointState,
}

/// How a run starts, decided by [`prepare`] before anything is loaded or written.
#[derive(Debug, Clone, Default)]
pub struct RunPlan {
    /// The newest valid checkpoint to continue from, if any.
    pub checkpoint: Option<Resume>,
    /// Remove the old run's files first (`--force` on a fresh start).
    pub wipe: bool,
    /// `--force` accepted a changed config on resume.
    pub config_changed: bool,
    /// Lines to show the user (skipped damaged checkpoints, …).
    pub warnings: Vec<String>,
}

pub fn load_checkpoint_tensors(dir: &Path) -> Result<BTreeMap<String, Tensor>> {
    let p = dir.join("model.pt");
    // libtorch's message carries its C++ backtrace: keep its first line only.
    let v = Tensor::load_multi(&p).map_err(|e| {
        let msg = e.to_string();
        let first = msg.lines().next().unwrap_or("").trim().to_string();
        checkpoint_err(&p, format!("not a readable checkpoint (damaged or not a darl model.pt: {first})"))
    })?;
    Ok(v.into_iter().collect())
}

pub fn load_checkpoint_state(dir: &Path) -> Result<CheckpointState> {
    let p = dir.join("state.json");
    let text = std::fs::read_to_string(&p).map_err(|e| checkpoint_err(&p, format!("cannot read: {e}")))?;
    serde_json::from_str(&text).map_err(|e| checkpoint_err(&p, format!("not a darl checkpoint state: {e}")))
}

/// Decides how a run starts, before any data is loaded: refuses to overwrite an existing run
/// (unless `force`), refuses to resume under a changed config (unless `force`), finds the
/// newest valid checkpoint, and checks that the run directory is writable.
pub fn prepare(cfg: &Config, run_dir: &Path, resume: bool, force: bool) -> Result<RunPlan, TrainError> {
    let not_writable =
        |e: std::io::Error| TrainError::NotWritable { run_dir: run_dir.to_path_buf(), message: e.to_string() };
    std::fs::create_dir_all(run_dir).map_err(not_writable)?;
    let probe = run_dir.join(".darl-write-probe");
    std::fs::write(&probe, b"").map_err(not_writable)?;
    let _ = std::fs::remove_file(&probe);
    let mut plan = RunPlan::default();
    let has_ckpt = !checkpoint::list(run_dir).is_empty();
    let has_metrics = run_dir.join("metrics.csv").exists();
    if !resume {
        if (has_ckpt || has_metrics) && !force {
            let detail = match checkpoint::list(run_dir).first() {
                Some((s, _)) => format!("checkpoints up to step {s}"),
                None => "a metrics.csv".into(),
            };
            return Err(TrainError::Exists { run_dir: run_dir.to_path_buf(), detail });
        }
        plan.wipe = true;
        return Ok(plan);
    }
    let saved = std::fs::read_to_string(run_dir.join("config.yaml")).ok();
    if let Some(saved) = &saved {
        let keys = crate::config::differing_keys(saved, &cfg.to_yaml());
        if !keys.is_empty() {
            if !force {
                return Err(TrainError::ConfigChanged { run_dir: run_dir.to_path_buf(), keys: keys.join(", ") });
            }
            plan.warnings.push(format!("--force: resuming with a changed config ({})", keys.join(", ")));
            plan.config_changed = true;
        }
    }
    // `--resume RUN --force` after a hand edit of RUN/config.yaml: the file and the request
    // agree, but the checkpoint was written under the old config; --force accepts that too.
    plan.config_changed |= force;
    match checkpoint::newest_valid(run_dir) {
        Ok((step, dir, warnings)) => {
            plan.warnings.extend(warnings);
            let st = load_checkpoint_state(&dir)?;
            let cfg_yaml = cfg.to_yaml();
            let keys = match st.config_sha256 == crate::hash::sha256_hex(cfg_yaml.as_bytes()) {
                true => Vec::new(),
                false => crate::config::differing_keys(&st.config_yaml, &cfg_yaml),
            };
            if !keys.is_empty() {
                if !plan.config_changed {
                    return Err(TrainError::ConfigChanged { run_dir: run_dir.to_path_buf(), keys: keys.join(", ") });
                }
                plan.warnings.push(format!(
                    "--force: resuming under a config that differs from its checkpoint's ({})",
                    keys.join(", ")
                ));
            }
            // The check `eval` runs: a checkpoint with NaN or inf weights is refused here,
            // before anything of the run is written (it would train on, diverge and call itself
            // intact).
            check_finite(&load_checkpoint_tensors(&dir)?, &dir.join("model.pt"))?;
            plan.checkpoint = Some(Resume { step, dir, state: st });
        }
        Err(e) => {
            // A run that never started (a sweep's first call) has nothing to warn about.
            if has_ckpt || has_metrics {
                plan.warnings.push(format!("{e}; starting from step 0"));
            }
            plan.wipe = true;
        }
    }
    Ok(plan)
}

/// An exclusive lock on a run directory (`.lock`, flock(2)), held for the life of the
/// process: two processes never train the same run. The kernel drops it when the process dies.
pub struct RunLock {
    _file: std::fs::File,
}

pub fn lock_run(run_dir: &Path) -> Result<RunLock, TrainError> {
    match crate::fsx::try_lock(&run_dir.join(".lock")) {
        Ok(Some(f)) => Ok(RunLock { _file: f }),
        Ok(None) => Err(TrainError::Locked { run_dir: run_dir.to_path_buf() }),
        Err(e) => Err(TrainError::NotWritable { run_dir: run_dir.to_path_buf(), message: e.message }),
    }
}

/// Whether another process holds `run_dir`'s lock.
pub fn lock_held(run_dir: &Path) -> bool {
    let Ok(f) = std::fs::File::open(run_dir.join(".lock")) else { return false };
    use std::os::unix::io::AsRawFd;
    // SAFETY: flock on a descriptor we own; released at once.
    unsafe {
        if libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) != 0 {
            return true;
        }
        libc::flock(f.as_raw_fd(), libc::LOCK_UN);
    }
    false
}

/// The checkpoint a path names: a checkpoint directory, or a run directory's newest valid one
/// (saying on stderr which newer ones were skipped and why). Every form is checked against its
/// seal: a checkpoint directory given directly is verified against its manifest, and a
/// `checkpoints/step-N` directory without one (an interrupted save) is refused; a directory
/// outside `checkpoints/` with no manifest (an old `checkpoint/`, a hand-made copy) loads with
/// a warning that it cannot be verified.
pub fn checkpoint_dir(p: &Path) -> Result<PathBuf> {
    if !p.join("model.pt").exists() && p.join("checkpoints").is_dir() {
        let (_, dir, warnings) = checkpoint::newest_valid(p)?;
        for w in warnings {
            eprintln!("darl: warning: {w}");
        }
        return Ok(dir);
    }
    let dir = checkpoint::resolve(p)?;
    let sealed_kind = dir.parent().and_then(|d| d.file_name()).is_some_and(|n| n == "checkpoints");
    if dir.join("manifest.json").exists() || sealed_kind {
        checkpoint::verify(&dir)?;
    } else {
        eprintln!("darl: warning: {} has no manifest.json: its files cannot be verified", dir.display());
    }
    Ok(dir)
}

/// Refuses tensors with NaN or ±inf entries, naming the first (a damaged or diverged checkpoint
/// would otherwise evaluate to `score NaN` and exit 0).
pub fn check_finite(tensors: &BTreeMap<String, Tensor>, file: &Path) -> Result<()> {
    for (k, t) in tensors {
        let floating = matches!(t.kind(), tch::Kind::Float | tch::Kind::Double | tch::Kind::BFloat16 | tch::Kind::Half);
        if floating && t.isfinite().logical_not().any().int64_value(&[]) != 0 {
            let bad = t.isfinite().logical_not().sum(tch::Kind::Int64).int64_value(&[]);
            return Err(checkpoint_err(
                file,
                format!("tensor {k} has {bad} non-finite value(s) (NaN or inf): the checkpoint is damaged or the run diverged"),
            ));
        }
    }
    Ok(())
}

/// A checkpoint's actor with what it was trained under: the checkpoint directory, the run's
/// config, the checkpoint state (step, dims, state statistics) and the device it sits on.
pub struct LoadedActor {
    pub dir: PathBuf,
    pub cfg: Config,
    pub state: CheckpointState,
    pub actor: agents::Actor,
    pub device: Device,
}

impl LoadedActor {
    /// Loads the actor of a run directory or a `checkpoints/step-N` directory, its seal
    /// verified and its tensors checked finite.
    pub fn load(ck: &Path) -> Result<Self> {
        let dir = checkpoint_dir(ck)?;
        let state = load_checkpoint_state(&dir)?;
        let cfg = Config::from_yaml(&state.config_yaml, &dir.join("state.json"))?;
        let tensors = load_checkpoint_tensors(&dir)?;
        check_finite(&tensors, &dir.join("model.pt"))?;
        let device = pick_device(cfg.device).unwrap_or(Device::Cpu);
        let (obs, act) = (state.obs_dim as i64, state.act_dim as i64);
        let actor = agents::Actor::new(obs, act, &cfg.actor.hidden, state.max_action, device);
        // The evaluation policy where the agent stores one apart from its trained actor (IQL, CQL).
        let prefix = if tensors.keys().any(|k| k.starts_with(&format!("{}.", agents::POLICY_PREFIX))) {
            agents::POLICY_PREFIX
        } else {
            "actor"
        };
        crate::nets::load_named(&actor.vs, prefix, &tensors).map_err(|e| checkpoint_err(&dir.join("model.pt"), e))?;
        Ok(LoadedActor { dir, cfg, state, actor, device })
    }

    /// The actor as an evaluation policy named `label`, states normalised as in training.
    pub fn policy(&self, label: String) -> agents::ActorPolicy<'_> {
        let (mean, std) = self.state.norm.tensors(self.device);
        agents::ActorPolicy { actor: &self.actor, mean, std, obs_dim: self.state.obs_dim, label }
    }

    /// Refuses an environment whose observation or action size is not the checkpoint's.
    pub fn check_env(&self, spec: &crate::env::EnvSpec) -> Result<()> {
        let st = &self.state;
        if spec.obs_dim == st.obs_dim && spec.act_dim == st.act_dim {
            return Ok(());
        }
        let msg = format!(
            "checkpoint is for obs_dim {} / act_dim {}, but {} has {} / {}",
            st.obs_dim, st.act_dim, spec.env_id, spec.obs_dim, spec.act_dim
        );
        Err(checkpoint_err(&self.dir, msg))
    }
}

/// Default run directory: `results/runs/<algo>-<task>-s<seed>/` under the project root.
pub fn default_run_dir(cfg: &Config) -> PathBuf {
    let task = cfg.task.replace('/', "_");
    PathBuf::from(env!("DARL_BUILD_ROOT")).join("results/runs").join(format!(
        "{}-{}-s{}",
        cfg.algo.name(),
        task,
        cfg.seed
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One process trains a run directory at a time: a second lock is refused (flock treats
    /// a second open in this process like another process), `lock_held` sees the first, and
    /// dropping it frees the directory.
    #[test]
    fn a_run_directory_is_locked_while_it_trains() {
        let dir = tempfile::tempdir().unwrap();
        assert!(!lock_held(dir.path()));
        let first = lock_run(dir.path()).unwrap();
        assert!(matches!(lock_run(dir.path()), Err(TrainError::Locked { .. })));
        assert!(lock_held(dir.path()));
        drop(first);
        assert!(!lock_held(dir.path()));
        assert!(lock_run(dir.path()).is_ok());
    }

    fn state(step: u64, wall_s: Option<f64>, wall_from_step: u64) -> CheckpointState {
        CheckpointState {
            step,
            rng_seed: [7; 32],
            rng_stream: 0,
            rng_word_pos: "0".into(),
            norm: crate::data::StateNorm { mean: vec![0.0], std: vec![1.0] },
            config_yaml: String::new(),
            config_sha256: String::new(),
            evals: Vec::new(),
            max_action: 1.0,
            obs_dim: 1,
            act_dim: 1,
            wall_s,
            wall_from_step,
        }
    }

    #[test]
    fn resumed_wall_time_continues_or_says_where_it_starts() {
        // Recorded: the earlier seconds carry over and the count still starts at step 0.
        assert_eq!(state(45_000, Some(1_612.5), 0).wall_so_far(), (1_612.5, 0));
        // Recorded after an earlier resume from an old checkpoint: that start is kept.
        assert_eq!(state(50_000, Some(230.0), 45_000).wall_so_far(), (230.0, 45_000));
        // A checkpoint written before wall times were recorded (no key in state.json): the
        // time before it is unknown, so the count starts at its step.
        let mut v = serde_json::to_value(state(45_000, Some(1.0), 0)).unwrap();
        assert!(v.as_object_mut().unwrap().remove("wall_s").is_some());
        assert!(v.get("wall_from_step").is_none(), "a zero start is not written");
        let old: CheckpointState = serde_json::from_value(v).unwrap();
        assert_eq!(old.wall_so_far(), (0.0, 45_000));
    }
}
