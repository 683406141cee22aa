//! The pyo3 bridge to gymnasium: `GymVecEnv` steps N environments in one Python call per step;
//! `GymEnv` is the single-environment view of it.
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;

use super::{tasks, Env, EnvError, EnvSpec, SimState, Step, Task, VecEnv, VecStep};
use crate::python::{self, format_err};

/// Resolves a task name, asking the installed gymnasium about ids darl does not know itself.
pub fn resolve_task(name: &str) -> Result<Task, EnvError> {
    if let Some(t) = tasks::resolve_known(name) {
        return Ok(t);
    }
    python::ensure()?;
    let registered = |id: &str| {
        Python::attach(|py| {
            python::glue(py, "darl_env")
                .ok()
                .and_then(|m| m.call_method1("registered", (id,)).ok())
                .and_then(|r| r.extract::<bool>().ok())
                .unwrap_or(false)
        })
    };
    tasks::resolve(name, registered)
}

pub struct GymVecEnv {
    batch: Py<PyAny>,
    spec: EnvSpec,
    n: usize,
}

/// A gymnasium task's spaces and episode length, read from one env that is closed again
/// (no batch is built): what a caller needs to cut a dataset into transitions.
pub fn spec_of(task: &Task) -> Result<EnvSpec, EnvError> {
    python::ensure()?;
    let make_err = |py: Python<'_>, e: PyErr| EnvError::Make {
        env_id: task.env_id.clone(),
        detail: format!("could not be created: {}", format_err(py, &e)),
    };
    Python::attach(|py| {
        let m = python::glue(py, "darl_env")?;
        let args = (task.env_id.as_str(), task.max_episode_steps, task.adroit);
        let s = m.call_method1("spec", args).map_err(|e| make_err(py, e))?;
        let (obs_dim, act_dim, low, high, steps): (usize, usize, PyReadonlyArray1<f32>, PyReadonlyArray1<f32>, i64) =
            s.extract().map_err(|e| make_err(py, e))?;
        Ok(EnvSpec {
            env_id: task.env_id.clone(),
            obs_dim,
            act_dim,
            act_low: low.as_array().to_vec(),
            act_high: high.as_array().to_vec(),
            max_episode_steps: if steps > 0 { steps as usize } else { 1000 },
        })
    })
}

impl GymVecEnv {
    pub fn new(task: &Task, n: usize) -> Result<Self, EnvError> {
        Self::with_render(task, n, None)
    }

    /// `render_mode` e.g. `Some("rgb_array")` for video.
    pub fn with_render(task: &Task, n: usize, render_mode: Option<&str>) -> Result<Self, EnvError> {
        let spec = spec_of(task)?;
        let make_err = |py: Python<'_>, e: PyErr| EnvError::Make {
            env_id: task.env_id.clone(),
            detail: format!("could not be created: {}", format_err(py, &e)),
        };
        Python::attach(|py| {
            let m = python::glue(py, "darl_env")?;
            let kwargs = pyo3::types::PyDict::new(py);
            kwargs.set_item("max_episode_steps", task.max_episode_steps).map_err(|e| make_err(py, e))?;
            kwargs.set_item("adroit", task.adroit).map_err(|e| make_err(py, e))?;
            kwargs.set_item("render_mode", render_mode).map_err(|e| make_err(py, e))?;
            let batch = m
                .getattr("Batch")
                .and_then(|c| c.call((task.env_id.as_str(), n), Some(&kwargs)))
                .map_err(|e| make_err(py, e))?;
            Ok(GymVecEnv { batch: batch.unbind(), spec, n })
        })
    }

    fn call_err(&self, py: Python<'_>, call: &'static str, e: PyErr) -> EnvError {
        EnvError::Step { env_id: self.spec.env_id.clone(), call, detail: format_err(py, &e) }
    }

    /// One rgb frame of env 0 (`[h, w, 3]` bytes) for videos; needs `render_mode="rgb_array"`.
    pub fn render(&self) -> Result<(usize, usize, Vec<u8>), EnvError> {
        Python::attach(|py| {
            let frame = self
                .batch
                .bind(py)
                .getattr("envs")
                .and_then(|e| e.get_item(0))
                .and_then(|e| e.call_method0("render"))
                .map_err(|e| self.call_err(py, "render", e))?;
            let arr: numpy::PyReadonlyArray3<u8> = frame.extract().map_err(|e| self.call_err(py, "render", e))?;
            let shape = arr.shape().to_vec();
            Ok((shape[0], shape[1], arr.as_array().iter().copied().collect()))
        })
    }
}

impl VecEnv for GymVecEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn num_envs(&self) -> usize {
        self.n
    }

    fn reset_one(&mut self, i: usize, seed: u64) -> Result<Vec<f32>, EnvError> {
        Python::attach(|py| {
            let obs = self
                .batch
                .bind(py)
                .call_method1("reset_one", (i, seed as i64))
                .map_err(|e| self.call_err(py, "reset", e))?;
            let obs: PyReadonlyArray1<f32> = obs.extract().map_err(|e| self.call_err(py, "reset", e))?;
            Ok(obs.as_array().to_vec())
        })
    }

    fn step(&mut self, actions: &[f32], active: &[bool]) -> Result<VecStep, EnvError> {
        let (n, ad) = (self.n, self.spec.act_dim);
        if actions.len() != n * ad {
            return Err(EnvError::ActionShape { got: actions.len(), expected: n * ad, n, act_dim: ad });
        }
        Python::attach(|py| {
            let err = |e| self.call_err(py, "step", e);
            let a = PyArray1::from_slice(py, actions).reshape([n, ad]).map_err(err)?;
            let m = PyArray1::from_slice(py, active);
            let out = self.batch.bind(py).call_method1("step", (a, m)).map_err(err)?;
            let (obs, rew, term, trunc): (
                PyReadonlyArray2<f32>,
                PyReadonlyArray1<f64>,
                PyReadonlyArray1<bool>,
                PyReadonlyArray1<bool>,
            ) = out.extract().map_err(err)?;
            Ok(VecStep {
                obs: obs.as_array().iter().copied().collect(),
                rewards: rew.as_array().to_vec(),
                terminated: term.as_array().to_vec(),
                truncated: trunc.as_array().to_vec(),
            })
        })
    }

    fn states(&mut self) -> Result<Option<SimState>, EnvError> {
        self.sim_states().map(Some)
    }
}

impl GymVecEnv {
    fn sim_states(&self) -> Result<SimState, EnvError> {
        Python::attach(|py| {
            let err = |e| self.call_err(py, "states", e);
            let out = self.batch.bind(py).call_method0("states").map_err(err)?;
            let (qp, qv): (numpy::PyReadonlyArray2<f64>, numpy::PyReadonlyArray2<f64>) = out.extract().map_err(err)?;
            Ok(SimState {
                nq: qp.shape()[1],
                nv: qv.shape()[1],
                qpos: qp.as_array().iter().copied().collect(),
                qvel: qv.as_array().iter().copied().collect(),
            })
        })
    }
}

impl Drop for GymVecEnv {
    fn drop(&mut self) {
        Python::attach(|py| {
            let _ = self.batch.bind(py).call_method0("close");
        });
    }
}

/// One gymnasium environment (a batch of one).
pub struct GymEnv(pub GymVecEnv);

impl GymEnv {
    pub fn new(task: &Task) -> Result<Self, EnvError> {
        Ok(GymEnv(GymVecEnv::new(task, 1)?))
    }
}

impl Env for GymEnv {
    fn spec(&self) -> &EnvSpec {
        self.0.spec()
    }
    fn reset(&mut self, seed: u64) -> Result<Vec<f32>, EnvError> {
        self.0.reset_one(0, seed)
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        let s = VecEnv::step(&mut self.0, action, &[true])?;
        Ok(Step { obs: s.obs, reward: s.rewards[0], terminated: s.terminated[0], truncated: s.truncated[0] })
    }
}

/// Writes `frames` (`[n, h, w, 3]` RGB bytes, row-major) to a GIF or MP4 at `fps` through
/// imageio.
pub fn write_video(
    path: &std::path::Path,
    frames: Vec<u8>,
    n: usize,
    h: usize,
    w: usize,
    fps: u32,
) -> Result<(), EnvError> {
    python::ensure()?;
    Python::attach(|py| {
        let fail = |e: PyErr| EnvError::Make {
            env_id: "video".into(),
            detail: format!(
                "cannot write {}: {} (for .mp4 install imageio-ffmpeg into .venv, or use a .gif path)",
                path.display(),
                format_err(py, &e)
            ),
        };
        let m = python::glue(py, "darl_env")?;
        let arr = PyArray1::from_vec(py, frames).reshape([n, h, w, 3]).map_err(fail)?;
        m.call_method1("write_video", (path.display().to_string(), arr, fps)).map_err(fail)?;
        Ok(())
    })
}

/// Seconds a pure-Python loop of `steps` random-action `env.step` calls takes (the simulator's
/// own cost, for the evaluation overhead bench).
pub fn time_steps(task: &Task, steps: usize, max_episode_steps: Option<usize>) -> Result<f64, EnvError> {
    python::ensure()?;
    Python::attach(|py| {
        let fail =
            |e: PyErr| EnvError::Step { env_id: task.env_id.clone(), call: "time_steps", detail: format_err(py, &e) };
        let m = python::glue(py, "darl_env")?;
        let v = m.call_method1("time_steps", (task.env_id.as_str(), steps, max_episode_steps)).map_err(fail)?;
        v.extract::<f64>().map_err(fail)
    })
}
