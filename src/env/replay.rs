//! D4RL's state-replay check of a dataset against the simulator: set each row's
//! (qpos, qvel) and compare the env's observation with the row's; then step the row's action
//! and compare with its next observation (`next_observations` when the file has them, else
//! the following row, skipping episode ends).
//!
//! Thresholds. Observations are a pure function of the state, so a float32 file reproduces
//! them to ~1e-7: the check needs [`OBS_PASS`] of rows within [`OBS_TOL`]. One simulator step
//! from float32 qpos/qvel/actions drifts further (measured on darl's generated sets, 3,000
//! rows each: max 1e-6 on hopper, 1.6e-5 on walker2d medium, 8.8e-5 on halfcheetah random),
//! while a misaligned or foreign next observation is off by a whole step's change (≫ 1e-2):
//! it needs [`STEP_PASS`] of steps within [`STEP_TOL`].
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;

use super::{EnvError, Task};
use crate::data::{Dataset, Matrix};
use crate::python::{self, PyEnvError};

pub const OBS_TOL: f64 = 1e-5;
pub const OBS_PASS: f64 = 0.999;
pub const STEP_TOL: f64 = 1e-3;
pub const STEP_PASS: f64 = 0.99;

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct ReplayReport {
    pub rows_checked: usize,
    pub obs_max_err: f64,
    /// Share of rows whose observation is reproduced within [`OBS_TOL`].
    pub obs_frac_1e5: f64,
    pub steps_checked: usize,
    pub step_max_err: f64,
    pub step_frac_1e5: f64,
    /// Share of steps whose next observation is reproduced within [`STEP_TOL`].
    pub step_frac_1e3: f64,
    /// `next_observations` or `observations[i+1]`.
    pub next_source: String,
}

impl ReplayReport {
    /// One line per failed criterion (empty: the dataset passes).
    pub fn failures(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.obs_frac_1e5 < OBS_PASS {
            out.push(format!(
                "state replay reproduced only {:.2} % of observations to {OBS_TOL:e} (need {:.1} %; max error {:.3e})",
                100.0 * self.obs_frac_1e5,
                100.0 * OBS_PASS,
                self.obs_max_err
            ));
        }
        if self.steps_checked > 0 && self.step_frac_1e3 < STEP_PASS {
            out.push(format!(
                "stepping the actions reproduced only {:.2} % of next observations ({}) to {STEP_TOL:e} (need {:.0} %; max error {:.3e})",
                100.0 * self.step_frac_1e3,
                self.next_source,
                100.0 * STEP_PASS,
                self.step_max_err
            ));
        }
        out
    }
}

/// Replays the first `limit` rows (0: all) of `ds` in `task`'s simulator.
pub fn replay_states(task: &Task, ds: &Dataset, limit: usize) -> Result<ReplayReport, EnvError> {
    let path = ds.path.display().to_string();
    let (Some(qpos), Some(qvel)) = (&ds.qpos, &ds.qvel) else {
        return Err(EnvError::Make {
            env_id: task.env_id.clone(),
            detail: format!("cannot replay {path}: infos/qpos, infos/qvel are missing (the check needs them)"),
        });
    };
    let n = if limit == 0 { ds.rows() } else { limit.min(ds.rows()) };
    python::ensure()?;
    Python::attach(|py| {
        let py_err = |e: PyErr| EnvError::Step {
            env_id: task.env_id.clone(),
            call: "state replay",
            detail: python::format_err(py, &e),
        };
        let rows = |x: &Matrix, from: usize, count: usize| -> PyResult<Bound<'_, PyAny>> {
            Ok(PyArray1::from_slice(py, &x.data[from * x.dim..(from + count) * x.dim])
                .reshape([count, x.dim])?
                .into_any())
        };
        // Next observations and which rows have one to compare with.
        let (next, has_next, source) = match &ds.next_observations {
            Some(nx) => (rows(nx, 0, n).map_err(py_err)?, vec![true; n], "next_observations"),
            None => {
                let (d, last) = (ds.obs_dim(), ds.rows() - 1);
                let has: Vec<bool> = (0..n).map(|i| i < last && !(ds.terminals[i] || ds.timeouts[i])).collect();
                // Row i+1's observation; the file's last row has none and is not checked.
                let mut shifted = Vec::with_capacity(n * d);
                for i in 0..n {
                    let r = (i + 1).min(last);
                    shifted.extend_from_slice(&ds.observations.data[r * d..(r + 1) * d]);
                }
                let nx = PyArray1::from_slice(py, &shifted).reshape([n, d]).map_err(py_err)?.into_any();
                (nx, has, "observations[i+1]")
            }
        };
        let m = python::glue(py, "darl_env")?;
        let r = m
            .call_method1(
                "check_states",
                (
                    task.env_id.as_str(),
                    rows(&ds.observations, 0, n).map_err(py_err)?,
                    next,
                    rows(&ds.actions, 0, n).map_err(py_err)?,
                    rows(qpos, 0, n).map_err(py_err)?,
                    rows(qvel, 0, n).map_err(py_err)?,
                    PyArray1::from_slice(py, &has_next),
                    STEP_TOL,
                    task.adroit,
                ),
            )
            .map_err(py_err)?;
        let js = py
            .import("json")
            .and_then(|j| j.call_method1("dumps", (r,)))
            .and_then(|s| s.extract::<String>())
            .map_err(py_err)?;
        let mut rep: ReplayReport = serde_json::from_str(&js)
            .map_err(|e| PyEnvError::Python(format!("check_states returned unexpected JSON: {e}")))?;
        rep.next_source = source.into();
        Ok(rep)
    })
}
