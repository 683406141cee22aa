//! Offline datasets: one owned f32 `Dataset` (from D4RL or Minari HDF5), D4RL's
//! `qlearning_dataset` transition rule, episode splitting and validation.
mod batches;
mod hdf5;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::python::PyEnvError;

pub use hdf5::{is_d4rl_file, load, read_labelled_npz, resolve_path, write_d4rl};

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error(transparent)]
    Python(#[from] PyEnvError),
    #[error("{path}: {key}: {message}")]
    Key { path: PathBuf, key: String, message: String },
    #[error("dataset '{spec}' not found (looked at: {tried}){hint}")]
    NotFound { spec: String, tried: String, hint: String },
}

impl DataError {
    pub fn key(path: &Path, key: &str, message: impl Into<String>) -> Self {
        DataError::Key { path: path.to_path_buf(), key: key.to_string(), message: message.into() }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    D4rl,
    Minari,
}

/// A `[rows, dim]` row-major f32 matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct Matrix {
    pub rows: usize,
    pub dim: usize,
    pub data: Vec<f32>,
}

impl Matrix {
    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }
}

/// Raw rows of an offline dataset, as stored (after the f32 cast).
#[derive(Debug, Clone)]
pub struct Dataset {
    pub path: PathBuf,
    pub format: Format,
    /// Storage dtype of `observations` (`float32` or `float64`).
    pub dtype: String,
    pub observations: Matrix,
    pub actions: Matrix,
    pub rewards: Vec<f32>,
    pub terminals: Vec<bool>,
    /// All false when the file has no `timeouts` key (`has_timeouts` says which).
    pub timeouts: Vec<bool>,
    pub has_timeouts: bool,
    pub next_observations: Option<Matrix>,
    pub qpos: Option<Matrix>,
    pub qvel: Option<Matrix>,
    pub metadata: BTreeMap<String, String>,
}

use crate::config::TimeLimits;
pub use batches::tensor2;
pub use batches::{Batch, DeviceData, StateNorm};
pub use hdf5::{Column, Meta};

/// (s, a, r, s', terminal) rows; the bootstrap mask is `1 - terminal`.
#[derive(Debug, Clone, PartialEq)]
pub struct Transitions {
    pub obs: Matrix,
    pub actions: Matrix,
    pub rewards: Vec<f32>,
    pub next_obs: Matrix,
    /// 1.0 where the MDP ended; a time limit never sets it.
    pub terminals: Vec<f32>,
}

impl Transitions {
    pub fn len(&self) -> usize {
        self.rewards.len()
    }
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }
}

/// Per-episode facts used by `dataset info` and the generators.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    pub start: usize,
    pub len: usize,
    pub ret: f64,
    /// Ended by a terminal (not a time limit or the end of the file).
    pub terminal: bool,
}

impl Dataset {
    /// SHA-256 of the data training reads: each array's name, shape and little-endian values
    /// (observations, actions, rewards, terminals, timeouts, next_observations when present).
    /// Not the file's bytes: two files holding the same arrays under different metadata (a
    /// generated set stores the generator's git commit) hash the same. qpos / qvel, metadata
    /// and the path are left out.
    pub fn content_sha256(&self) -> String {
        use sha2::{Digest, Sha256};
        let mut h = Sha256::new();
        let head = |h: &mut Sha256, name: &str, rows: usize, dim: usize| {
            h.update(name.as_bytes());
            h.update((rows as u64).to_le_bytes());
            h.update((dim as u64).to_le_bytes());
        };
        let mut buf = Vec::with_capacity(4 * 16384);
        let mut floats = |h: &mut Sha256, xs: &[f32]| {
            for c in xs.chunks(16384) {
                buf.clear();
                c.iter().for_each(|x| buf.extend_from_slice(&x.to_le_bytes()));
                h.update(&buf);
            }
        };
        let mut matrices = vec![("observations", &self.observations), ("actions", &self.actions)];
        if let Some(m) = &self.next_observations {
            matrices.push(("next_observations", m));
        }
        for (name, m) in matrices {
            head(&mut h, name, m.rows, m.dim);
            floats(&mut h, &m.data);
        }
        head(&mut h, "rewards", self.rewards.len(), 1);
        floats(&mut h, &self.rewards);
        for (name, flags) in [("terminals", &self.terminals), ("timeouts", &self.timeouts)] {
            head(&mut h, name, flags.len(), 1);
            h.update(flags.iter().map(|&b| b as u8).collect::<Vec<u8>>());
        }
        crate::hash::hex(&h.finalize())
    }

    /// `darl dataset info`'s numbers: sizes, dims, flags, episode and return statistics
    /// (normalised scores where `family` has references) and the file's metadata, with the
    /// transitions counted under `mode` at episodes of `max_steps`. The caller adds `path` and
    /// `task`.
    pub fn summary(
        &self,
        mode: TimeLimits,
        max_steps: usize,
        family: Option<crate::scores::Family>,
    ) -> Result<serde_json::Value, DataError> {
        let tr = self.transitions(mode, max_steps)?;
        let eps = self.episodes();
        let rets: Vec<f64> = eps.iter().map(|e| e.ret).collect();
        let lens: Vec<f64> = eps.iter().map(|e| e.len as f64).collect();
        let s = crate::scores::summarize(&rets, family);
        let fmin = |v: &[f64]| v.iter().cloned().fold(f64::INFINITY, f64::min);
        let fmax = |v: &[f64]| v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        Ok(serde_json::json!({
            "format": self.format,
            "transitions": tr.len(),
            "time_limits": mode,
            "rows": self.rows(),
            "episodes": eps.len(),
            "obs_dim": self.obs_dim(),
            "act_dim": self.act_dim(),
            "dtype": self.dtype,
            "terminals": self.terminals.iter().filter(|&&t| t).count(),
            "timeouts": self.timeouts.iter().filter(|&&t| t).count(),
            "has_timeouts": self.has_timeouts,
            "has_next_observations": self.next_observations.is_some(),
            "has_qpos_qvel": self.qpos.is_some() && self.qvel.is_some(),
            "episode_len_mean": crate::scores::mean_std(&lens).0,
            "return_mean": s.return_mean,
            "return_std": s.return_std,
            "return_min": fmin(&rets),
            "return_max": fmax(&rets),
            "score_mean": s.score_mean,
            "score_std": s.score_std,
            "metadata": self.metadata,
        }))
    }

    pub fn rows(&self) -> usize {
        self.rewards.len()
    }
    pub fn obs_dim(&self) -> usize {
        self.observations.dim
    }
    pub fn act_dim(&self) -> usize {
        self.actions.dim
    }

    /// Episode boundaries: a row ends an episode when it is terminal or a time-out; a trailing
    /// unfinished segment counts as an episode too.
    pub fn episodes(&self) -> Vec<Episode> {
        let mut out = Vec::new();
        let mut start = 0;
        let mut ret = 0.0;
        for i in 0..self.rows() {
            ret += self.rewards[i] as f64;
            if self.terminals[i] || self.timeouts[i] || i + 1 == self.rows() {
                out.push(Episode { start, len: i + 1 - start, ret, terminal: self.terminals[i] });
                start = i + 1;
                ret = 0.0;
            }
        }
        out
    }

    /// Builds transitions. `max_episode_steps` is used only when the file has no `timeouts`
    /// key (D4RL then infers the time limit from the episode step counter).
    pub fn transitions(&self, mode: TimeLimits, max_episode_steps: usize) -> Result<Transitions, DataError> {
        let (od, ad) = (self.obs_dim(), self.act_dim());
        let n = self.rows();
        let mut obs = Vec::with_capacity(n * od);
        let mut next = Vec::with_capacity(n * od);
        let mut act = Vec::with_capacity(n * ad);
        let mut rew = Vec::with_capacity(n);
        let mut term = Vec::with_capacity(n);
        let mut push = |i: usize, nx: &[f32]| {
            obs.extend_from_slice(self.observations.row(i));
            next.extend_from_slice(nx);
            act.extend_from_slice(self.actions.row(i));
            rew.push(self.rewards[i]);
            term.push(if self.terminals[i] { 1.0 } else { 0.0 });
        };
        match mode {
            TimeLimits::Drop if self.format == Format::Minari => {
                // Minari stores the true next observation: only time-limit rows are dropped.
                let nx = self.next_observations.as_ref().ok_or_else(|| {
                    DataError::key(&self.path, "observations", "Minari episodes need T+1 observations")
                })?;
                for i in (0..n).filter(|&i| !self.timeouts[i]) {
                    push(i, nx.row(i));
                }
            }
            TimeLimits::Drop => {
                let mut episode_step = 0usize;
                for i in 0..n.saturating_sub(1) {
                    let final_step =
                        if self.has_timeouts { self.timeouts[i] } else { episode_step + 1 == max_episode_steps };
                    if final_step {
                        episode_step = 0;
                        continue;
                    }
                    // As D4RL: a terminal resets the counter, then it is incremented anyway.
                    if self.terminals[i] {
                        episode_step = 0;
                    }
                    episode_step += 1;
                    // D4RL takes obs[i+1] even when next_observations exists.
                    push(i, self.observations.row(i + 1));
                }
            }
            TimeLimits::Bootstrap => {
                let nx = self.next_observations.as_ref().ok_or_else(|| {
                    DataError::key(
                        &self.path,
                        "next_observations",
                        "missing key: time_limits = bootstrap needs the true next observation of time-limit rows",
                    )
                })?;
                for i in 0..n {
                    push(i, nx.row(i));
                }
            }
        }
        let m = rew.len();
        Ok(Transitions {
            obs: Matrix { rows: m, dim: od, data: obs },
            actions: Matrix { rows: m, dim: ad, data: act },
            rewards: rew,
            next_obs: Matrix { rows: m, dim: od, data: next },
            terminals: term,
        })
    }

    /// Checks dims against an environment's (the task's) observation and action sizes.
    pub fn check_dims(&self, obs_dim: usize, act_dim: usize) -> Result<(), DataError> {
        if self.obs_dim() != obs_dim {
            return Err(DataError::key(
                &self.path,
                "observations",
                format!("has dim {}, but the task's environment has obs_dim {obs_dim}", self.obs_dim()),
            ));
        }
        if self.act_dim() != act_dim {
            return Err(DataError::key(
                &self.path,
                "actions",
                format!("has dim {}, but the task's environment has act_dim {act_dim}", self.act_dim()),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 7 rows: episode A = rows 0..3 ending in a terminal at row 2; episode B = rows 3..6 with a
    /// time-out at row 5; row 6 starts episode C (the last row).
    pub(crate) fn small() -> Dataset {
        let n = 7;
        let obs: Vec<f32> = (0..n).map(|i| i as f32).collect();
        let next: Vec<f32> = (0..n).map(|i| 100.0 + i as f32).collect();
        Dataset {
            path: PathBuf::from("mem.hdf5"),
            format: Format::D4rl,
            dtype: "float32".into(),
            observations: Matrix { rows: n, dim: 1, data: obs },
            actions: Matrix { rows: n, dim: 1, data: (0..n).map(|i| -(i as f32)).collect() },
            rewards: (0..n).map(|i| i as f32 * 10.0).collect(),
            terminals: vec![false, false, true, false, false, false, false],
            timeouts: vec![false, false, false, false, false, true, false],
            has_timeouts: true,
            next_observations: Some(Matrix { rows: n, dim: 1, data: next }),
            qpos: None,
            qvel: None,
            metadata: BTreeMap::new(),
        }
    }

    #[test]
    fn qlearning_rule_drops_timeouts_and_last_row() {
        let t = small().transitions(TimeLimits::Drop, 1000).unwrap();
        // Rows 0,1,2,3,4 kept (5 is a time-out, 6 is last).
        assert_eq!(t.obs.data, vec![0.0, 1.0, 2.0, 3.0, 4.0]);
        assert_eq!(t.next_obs.data, vec![1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(t.terminals, vec![0.0, 0.0, 1.0, 0.0, 0.0]);
        assert_eq!(t.rewards, vec![0.0, 10.0, 20.0, 30.0, 40.0]);
        assert_eq!(t.actions.data, vec![0.0, -1.0, -2.0, -3.0, -4.0]);
    }

    #[test]
    fn bootstrap_mode_keeps_time_limit_rows_unmasked() {
        let t = small().transitions(TimeLimits::Bootstrap, 1000).unwrap();
        assert_eq!(t.len(), 7);
        assert_eq!(t.next_obs.data[5], 105.0);
        assert_eq!(t.terminals[5], 0.0, "a time limit never zeroes the mask");
        assert_eq!(t.terminals[2], 1.0);
    }

    #[test]
    fn bootstrap_without_next_obs_is_an_error() {
        let mut d = small();
        d.next_observations = None;
        let e = d.transitions(TimeLimits::Bootstrap, 1000).unwrap_err().to_string();
        assert!(e.contains("next_observations") && e.contains("mem.hdf5"), "{e}");
    }

    #[test]
    fn without_timeouts_key_the_step_counter_decides() {
        let mut d = small();
        d.timeouts = vec![false; 7];
        d.has_timeouts = false;
        // max_episode_steps = 2, traced by hand through D4RL's loop (counter reset at a
        // terminal, then incremented): rows 1, 3 and 5 are taken as final steps and dropped.
        let t = d.transitions(TimeLimits::Drop, 2).unwrap();
        assert_eq!(t.obs.data, vec![0.0, 2.0, 4.0]);
    }

    #[test]
    fn episodes_split_at_terminals_and_timeouts() {
        let eps = small().episodes();
        let lens: Vec<usize> = eps.iter().map(|e| e.len).collect();
        assert_eq!(lens, vec![3, 3, 1]);
        assert_eq!(eps[0].ret, 30.0);
        assert!(eps[0].terminal && !eps[1].terminal);
    }

    #[test]
    fn content_hash_follows_the_arrays_not_the_metadata_or_path() {
        let a = small();
        let mut b = small();
        b.path = PathBuf::from("elsewhere.hdf5");
        b.metadata.insert("git_commit".into(), "0123abcd".into());
        b.qpos = Some(Matrix { rows: 7, dim: 1, data: vec![0.5; 7] });
        assert_eq!(a.content_sha256(), b.content_sha256());
        assert_eq!(a.content_sha256().len(), 64);
        let changed: [fn(&mut Dataset); 6] = [
            |d| d.rewards[3] += 1e-6,
            |d| d.observations.data[0] = -0.0, // same value, different bits
            |d| d.actions.data[6] = 1.0,
            |d| d.terminals[0] = true,
            |d| d.timeouts[5] = false,
            |d| d.next_observations = None,
        ];
        for (i, f) in changed.iter().enumerate() {
            let mut c = small();
            f(&mut c);
            assert_ne!(a.content_sha256(), c.content_sha256(), "change {i} must change the hash");
        }
        // The same values split into a different shape are a different dataset.
        let mut d = small();
        d.observations = Matrix { rows: 1, dim: 7, data: d.observations.data.clone() };
        assert_ne!(a.content_sha256(), d.content_sha256());
    }

    #[test]
    fn dim_mismatch_names_the_key() {
        let e = small().check_dims(11, 1).unwrap_err().to_string();
        assert!(e.contains("observations") && e.contains("obs_dim 11"), "{e}");
    }
}
