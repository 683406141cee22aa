//! Environments: the `Env`/`VecEnv` traits, task-name mapping, the pyo3 gymnasium bridge and a
//! pure-Rust fake for tests.
mod fake;
mod gym;
mod replay;
mod tasks;

pub use fake::FakeEnv;
pub use gym::{resolve_task, time_steps, write_video, GymEnv, GymVecEnv};
pub use replay::replay_states;
pub use tasks::Task;

use crate::python::PyEnvError;

/// Builds `n` environments for a task: the pure-Rust point mass for `darl/PointMass-v0`
/// (tests and smoke runs without MuJoCo), gymnasium otherwise.
pub fn make_vec(task: &Task, n: usize) -> Result<Box<dyn VecEnv>, EnvError> {
    if task.env_id == FakeEnv::ENV_ID {
        let steps = task.max_episode_steps.unwrap_or(FakeEnv::DEFAULT_STEPS);
        let envs = (0..n).map(|_| FakeEnv::new(FakeEnv::OBS_DIM, FakeEnv::ACT_DIM, steps)).collect();
        return Ok(Box::new(EnvList::new(envs)));
    }
    Ok(Box::new(GymVecEnv::new(task, n)?))
}

/// A task's spaces and episode length without building its envs: the point mass's own, a
/// gymnasium task's from [`gym::spec_of`].
pub fn spec(task: &Task) -> Result<EnvSpec, EnvError> {
    if task.env_id == FakeEnv::ENV_ID {
        return Ok(make_vec(task, 1)?.spec().clone());
    }
    gym::spec_of(task)
}

#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error(transparent)]
    Python(#[from] PyEnvError),
    #[error(
        "unknown task '{name}': not a darl task name and not registered in the installed gymnasium; known tasks are {known}; any installed gymnasium id with Box spaces (e.g. Swimmer-v4, or module:Env-v0) works too"
    )]
    UnknownTask { name: String, known: String },
    #[error("environment '{env_id}' {detail}")]
    Make { env_id: String, detail: String },
    #[error("environment '{env_id}' raised in {call}: {detail}")]
    Step { env_id: String, call: &'static str, detail: String },
    #[error("action batch has {got} values, expected {expected} ({n} envs × act_dim {act_dim})")]
    ActionShape { got: usize, expected: usize, n: usize, act_dim: usize },
}

/// Static facts about an environment.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EnvSpec {
    pub env_id: String,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub act_low: Vec<f32>,
    pub act_high: Vec<f32>,
    /// The time limit at which gymnasium truncates an episode.
    pub max_episode_steps: usize,
}

impl EnvSpec {
    /// Clips one or many concatenated actions into the action box, in place.
    pub fn clip_actions(&self, actions: &mut [f32]) {
        for (i, a) in actions.iter_mut().enumerate() {
            let j = i % self.act_dim;
            *a = a.clamp(self.act_low[j], self.act_high[j]);
        }
    }
}

/// One transition of a single environment.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub obs: Vec<f32>,
    pub reward: f64,
    /// The MDP ended (bootstrap mask 0).
    pub terminated: bool,
    /// The time limit (or another outside cause) cut the episode; the MDP did not end.
    pub truncated: bool,
}

/// A single environment.
pub trait Env {
    fn spec(&self) -> &EnvSpec;
    fn reset(&mut self, seed: u64) -> Result<Vec<f32>, EnvError>;
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError>;
}

/// A batch of environments stepped together: one crossing into Python per batch step.
pub struct VecStep {
    /// `[n, obs_dim]`, row-major; zeros for envs that were not active.
    pub obs: Vec<f32>,
    pub rewards: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
}

/// n environments stepped together (gymnasium's MuJoCo envs through pyo3, or the pure-Rust
/// point mass): reset each env with its own seed, step the active ones with one
/// `[n, act_dim]` action block, and read back observations, rewards and terminal / truncation
/// flags.
pub trait VecEnv {
    fn spec(&self) -> &EnvSpec;
    fn num_envs(&self) -> usize;
    /// Resets env `i` with `seed`; returns its first observation.
    fn reset_one(&mut self, i: usize, seed: u64) -> Result<Vec<f32>, EnvError>;
    /// Steps every env with `active[i]`; `actions` is `[n, act_dim]` (inactive rows ignored).
    fn step(&mut self, actions: &[f32], active: &[bool]) -> Result<VecStep, EnvError>;
    /// The simulator state `(qpos [n, nq], qvel [n, nv])`, where the env has one.
    fn states(&mut self) -> Result<Option<SimState>, EnvError> {
        Ok(None)
    }
}

/// Row-major `[n, nq]` and `[n, nv]` simulator states.
#[derive(Debug, Clone)]
pub struct SimState {
    pub nq: usize,
    pub nv: usize,
    pub qpos: Vec<f64>,
    pub qvel: Vec<f64>,
}

/// Any `Env` list is a `VecEnv` (used by the fake env; the gymnasium one batches in Python).
pub struct EnvList<E: Env> {
    pub envs: Vec<E>,
    spec: EnvSpec,
}

impl<E: Env> EnvList<E> {
    pub fn new(envs: Vec<E>) -> Self {
        assert!(!envs.is_empty(), "EnvList needs at least one env");
        let spec = envs[0].spec().clone();
        EnvList { envs, spec }
    }
}

impl<E: Env> VecEnv for EnvList<E> {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    fn num_envs(&self) -> usize {
        self.envs.len()
    }
    fn reset_one(&mut self, i: usize, seed: u64) -> Result<Vec<f32>, EnvError> {
        self.envs[i].reset(seed)
    }
    fn step(&mut self, actions: &[f32], active: &[bool]) -> Result<VecStep, EnvError> {
        let (n, od, ad) = (self.envs.len(), self.spec.obs_dim, self.spec.act_dim);
        if actions.len() != n * ad {
            return Err(EnvError::ActionShape { got: actions.len(), expected: n * ad, n, act_dim: ad });
        }
        let mut out = VecStep {
            obs: vec![0.0; n * od],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
        };
        for i in (0..n).filter(|&i| active[i]) {
            let s = self.envs[i].step(&actions[i * ad..(i + 1) * ad])?;
            out.obs[i * od..(i + 1) * od].copy_from_slice(&s.obs);
            out.rewards[i] = s.reward;
            out.terminated[i] = s.terminated;
            out.truncated[i] = s.truncated;
        }
        Ok(out)
    }
}
