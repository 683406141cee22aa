//! HDF5 I/O through h5py: loads D4RL/Minari files into a `Dataset` (validating shapes, dtypes
//! and finiteness) and writes the D4RL layout atomically.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};

use super::{DataError, Dataset, Format, Matrix};
use crate::python::{self, format_err};

/// Finds a dataset: an existing path, else a D4RL name (`hopper-medium-v2`) under
/// `$D4RL_DATASET_DIR` or `~/.d4rl/datasets`, else a Minari id under `$MINARI_DATASETS_PATH`
/// or `~/.minari/datasets/<id>/data/main_data.hdf5`.
/// D4RL's own file name for a task: hopper-medium-replay-v2 → hopper_medium_replay-v2.hdf5.
fn d4rl_file_name(task: &str) -> Option<String> {
    task.split_once('-')
        .and_then(|(env, rest)| rest.rsplit_once('-').map(|(ds, v)| format!("{env}_{}-{v}.hdf5", ds.replace('-', "_"))))
}

/// Whether `path` is the task's D4RL file by its name (`hopper_medium_replay-v2.hdf5`, as
/// D4RL's downloader names it): what `table --paper` accepts as "the paper's data". Generated
/// sets (`data/*-gen-v2.hdf5`, or any file named after the task id) are not.
pub fn is_d4rl_file(task: &str, path: &Path) -> bool {
    let Some(name) = path.file_name().and_then(|n| n.to_str()) else { return false };
    d4rl_file_name(task).is_some_and(|d| d == name)
}

pub fn resolve_path(spec: &str) -> Result<PathBuf, DataError> {
    let p = PathBuf::from(spec);
    if p.exists() {
        return Ok(p);
    }
    let mut tried = vec![p.display().to_string()];
    // Paths in configs/ are relative to the project root (the binary runs from anywhere).
    if p.is_relative() {
        let root = PathBuf::from(env!("DARL_BUILD_ROOT"));
        let rooted = root.join(&p);
        if rooted.exists() {
            return Ok(rooted);
        }
        tried.push(rooted.display().to_string());
        // A bare set name (`hopper-random-gen-v2`): `darl collect` writes it to <root>/data/.
        if p.components().count() == 1 && p.extension().is_none() {
            let made = root.join("data").join(format!("{spec}.hdf5"));
            if made.exists() {
                return Ok(made);
            }
            tried.push(made.display().to_string());
        }
    }
    let home = std::env::var_os("HOME").map(PathBuf::from);
    let mut d4rl_dirs = Vec::new();
    if let Some(d) = std::env::var_os("D4RL_DATASET_DIR") {
        d4rl_dirs.push(PathBuf::from(d));
    }
    if let Some(h) = &home {
        d4rl_dirs.push(h.join(".d4rl/datasets"));
    }
    // D4RL's own file names: hopper-medium-replay-v2 -> hopper_medium_replay-v2.hdf5
    let d4rl_name = d4rl_file_name(spec);
    for d in &d4rl_dirs {
        for name in d4rl_name.iter().cloned().chain([format!("{spec}.hdf5")]) {
            let c = d.join(name);
            if c.exists() {
                return Ok(c);
            }
            tried.push(c.display().to_string());
        }
    }
    let mut minari_dirs = Vec::new();
    if let Some(d) = std::env::var_os("MINARI_DATASETS_PATH") {
        minari_dirs.push(PathBuf::from(d));
    }
    if let Some(h) = &home {
        minari_dirs.push(h.join(".minari/datasets"));
    }
    for d in &minari_dirs {
        let c = d.join(spec).join("data/main_data.hdf5");
        if c.exists() {
            return Ok(c);
        }
        tried.push(c.display().to_string());
    }
    // A generated set that has not been made yet: say how to make it.
    let stem = p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let hint = if stem.ends_with("-gen-v2") {
        missing_set_hint(&PathBuf::from(env!("DARL_BUILD_ROOT")).join("configs/datasets.yaml"), &stem)
    } else {
        String::new()
    };
    Err(DataError::NotFound { spec: spec.to_string(), tried: tried.join(", "), hint })
}

/// How to make a generated set that is missing: the recipe's command when `recipe` lists it,
/// else where to add it (a `--only` for an unlisted name would make nothing).
fn missing_set_hint(recipe: &Path, stem: &str) -> String {
    // Untyped: the typed recipe (`collect::recipe`) sits above `data`.
    let text = std::fs::read_to_string(recipe).unwrap_or_default();
    let listed = serde_yaml::from_str::<serde_yaml::Value>(&text).is_ok_and(|v| {
        v["sets"].as_sequence().is_some_and(|sets| sets.iter().any(|s| s["name"].as_str() == Some(stem)))
    });
    let file = recipe.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
    if listed {
        format!("; make it with: darl collect --recipe configs/{file} --only {stem}")
    } else {
        format!(
            "; configs/{file} does not list `{stem}`: add an entry (name, task, level, as its others) \
             and run darl collect --recipe configs/{file} --only {stem}"
        )
    }
}

/// Maps a Python exception from py/darl_io.py to an error naming the file and the key.
fn io_err(py: Python<'_>, path: &Path, e: PyErr) -> DataError {
    let v = e.value(py);
    let key = v.getattr("key").and_then(|k| k.extract::<String>());
    let msg = v.getattr("message").and_then(|k| k.extract::<String>());
    match (key, msg) {
        (Ok(key), Ok(message)) => DataError::key(path, &key, message),
        _ => DataError::key(path, "<file>", format_err(py, &e)),
    }
}

/// Reads one array of the returned dict; `None` when absent or Python `None`.
fn get_array<'py>(d: &Bound<'py, PyDict>, key: &str) -> PyResult<Option<(Vec<usize>, Bound<'py, PyAny>)>> {
    match d.get_item(key)? {
        Some(v) if !v.is_none() => {
            let shape = v.getattr("shape")?.extract::<Vec<usize>>()?;
            Ok(Some((shape, v)))
        }
        _ => Ok(None),
    }
}

fn matrix(path: &Path, key: &str, shape: &[usize], v: &Bound<'_, PyAny>) -> Result<Matrix, DataError> {
    let (rows, dim) = match shape {
        [r, d] => (*r, *d),
        [r] => (*r, 1),
        _ => return Err(DataError::key(path, key, format!("has shape {shape:?}, expected (N, dim)"))),
    };
    let arr: PyReadonlyArrayDyn<f32> =
        v.extract().map_err(|e| DataError::key(path, key, format!("not a float32 array: {e}")))?;
    let data: Vec<f32> = arr.as_array().iter().copied().collect();
    if let Some(i) = data.iter().position(|x| !x.is_finite()) {
        return Err(DataError::key(
            path,
            key,
            format!("has a non-finite value ({}) at row {}", data[i], i / dim.max(1)),
        ));
    }
    Ok(Matrix { rows, dim, data })
}

fn vector(path: &Path, key: &str, shape: &[usize], v: &Bound<'_, PyAny>) -> Result<Vec<f32>, DataError> {
    match shape {
        [_] | [_, 1] => Ok(matrix(path, key, shape, v)?.data),
        _ => Err(DataError::key(path, key, format!("has shape {shape:?}, expected (N,) or (N, 1)"))),
    }
}

fn flags(path: &Path, key: &str, shape: &[usize], v: &Bound<'_, PyAny>) -> Result<Vec<bool>, DataError> {
    match shape {
        [_] | [_, 1] => {
            let arr: PyReadonlyArrayDyn<bool> =
                v.extract().map_err(|e| DataError::key(path, key, format!("not a flag array: {e}")))?;
            Ok(arr.as_array().iter().copied().collect())
        }
        _ => Err(DataError::key(path, key, format!("has shape {shape:?}, expected (N,) or (N, 1)"))),
    }
}

/// Loads a D4RL or Minari HDF5 file. Every problem is an error naming the file and the key.
pub fn load(path: &Path) -> Result<Dataset, DataError> {
    python::ensure()?;
    if !path.exists() {
        return Err(DataError::key(path, "<file>", "does not exist"));
    }
    Python::attach(|py| {
        let m = python::glue(py, "darl_io")?;
        let raw = m.call_method1("read", (path.display().to_string(),)).map_err(|e| io_err(py, path, e))?;
        let d = raw.cast::<PyDict>().map_err(|e| DataError::key(path, "<file>", e.to_string()))?;
        let pyerr = |e: PyErr| DataError::key(path, "<file>", format_err(py, &e));
        let need = |key: &str| -> Result<(Vec<usize>, Bound<'_, PyAny>), DataError> {
            get_array(d, key).map_err(pyerr)?.ok_or_else(|| DataError::key(path, key, "missing key"))
        };
        let (s, v) = need("observations")?;
        let observations = matrix(path, "observations", &s, &v)?;
        let n = observations.rows;
        let (s, v) = need("actions")?;
        let actions = matrix(path, "actions", &s, &v)?;
        let (s, v) = need("rewards")?;
        let rewards = vector(path, "rewards", &s, &v)?;
        let (s, v) = need("terminals")?;
        let terminals = flags(path, "terminals", &s, &v)?;
        let timeouts = match get_array(d, "timeouts").map_err(pyerr)? {
            Some((s, v)) => Some(flags(path, "timeouts", &s, &v)?),
            None => None,
        };
        let opt_matrix = |key: &str, name: &str| -> Result<Option<Matrix>, DataError> {
            match get_array(d, key).map_err(pyerr)? {
                Some((s, v)) => Ok(Some(matrix(path, name, &s, &v)?)),
                None => Ok(None),
            }
        };
        let next_observations = opt_matrix("next_observations", "next_observations")?;
        let qpos = opt_matrix("qpos", "infos/qpos")?;
        let qvel = opt_matrix("qvel", "infos/qvel")?;
        // Lengths must agree with observations.
        let lens: [(&str, Option<usize>); 7] = [
            ("actions", Some(actions.rows)),
            ("rewards", Some(rewards.len())),
            ("terminals", Some(terminals.len())),
            ("timeouts", timeouts.as_ref().map(|t| t.len())),
            ("next_observations", next_observations.as_ref().map(|m| m.rows)),
            ("infos/qpos", qpos.as_ref().map(|m| m.rows)),
            ("infos/qvel", qvel.as_ref().map(|m| m.rows)),
        ];
        for (key, len) in lens {
            if let Some(len) = len {
                if len != n {
                    return Err(DataError::key(path, key, format!("has {len} rows, but observations has {n}")));
                }
            }
        }
        if let Some(nx) = &next_observations {
            if nx.dim != observations.dim {
                return Err(DataError::key(
                    path,
                    "next_observations",
                    format!("has dim {}, observations {}", nx.dim, observations.dim),
                ));
            }
        }
        if n == 0 {
            return Err(DataError::key(path, "observations", "is empty"));
        }
        let format = match d.get_item("format").ok().flatten().and_then(|f| f.extract::<String>().ok()).as_deref() {
            Some("minari") => Format::Minari,
            _ => Format::D4rl,
        };
        let dtype = d.get_item("dtype").ok().flatten().and_then(|f| f.extract::<String>().ok()).unwrap_or_default();
        let metadata: BTreeMap<String, String> =
            d.get_item("metadata").ok().flatten().and_then(|m| m.extract().ok()).unwrap_or_default();
        let has_timeouts = timeouts.is_some();
        Ok(Dataset {
            path: path.to_path_buf(),
            format,
            dtype,
            timeouts: timeouts.unwrap_or_else(|| vec![false; n]),
            has_timeouts,
            observations,
            actions,
            rewards,
            terminals,
            next_observations,
            qpos,
            qvel,
            metadata,
        })
    })
}

/// A column to write: f32 matrices/vectors or flags.
pub enum Column<'a> {
    F32(&'a Matrix),
    F32Vec(&'a [f32]),
    Flags(&'a [bool]),
}

/// A metadata value stored under `metadata/<name>`.
#[derive(Debug, Clone)]
pub enum Meta {
    Str(String),
    F64(f64),
    I64(i64),
    F32(Vec<f32>),
}

/// Writes a D4RL-layout file atomically (temp file beside it, fsync, rename).
pub fn write_d4rl(path: &Path, columns: &[(&str, Column<'_>)], metadata: &[(&str, Meta)]) -> Result<(), DataError> {
    python::ensure()?;
    Python::attach(|py| {
        let err = |e: PyErr| DataError::key(path, "<write>", format_err(py, &e));
        let m = python::glue(py, "darl_io")?;
        let arrays = PyDict::new(py);
        for (name, col) in columns {
            match col {
                Column::F32(mat) => {
                    let a = PyArray1::from_slice(py, &mat.data).reshape([mat.rows, mat.dim]).map_err(err)?;
                    arrays.set_item(*name, a).map_err(err)?;
                }
                Column::F32Vec(v) => arrays.set_item(*name, PyArray1::from_slice(py, v)).map_err(err)?,
                Column::Flags(v) => arrays.set_item(*name, PyArray1::from_slice(py, v)).map_err(err)?,
            }
        }
        let meta = PyDict::new(py);
        for (name, v) in metadata {
            match v {
                Meta::Str(s) => meta.set_item(*name, s).map_err(err)?,
                Meta::F64(x) => meta.set_item(*name, x).map_err(err)?,
                Meta::I64(x) => meta.set_item(*name, x).map_err(err)?,
                Meta::F32(x) => meta.set_item(*name, PyArray1::from_slice(py, x)).map_err(err)?,
            }
        }
        m.call_method1("write_d4rl", (path.display().to_string(), arrays, meta)).map_err(err)?;
        Ok(())
    })
}

/// Reads a labelled table from an `.npz`: `x`/`y` (Thyroid layout) or `kdd` (label in the last
/// column). Returns `x` row-major `[n, d]`, `n`, `d` and the labels (true = anomaly).
pub fn read_labelled_npz(path: &Path) -> Result<(Vec<f32>, usize, usize, Vec<bool>), DataError> {
    use numpy::{PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
    python::ensure()?;
    Python::attach(|py| {
        let m = python::glue(py, "darl_io")?;
        let r = m
            .call_method1("read_ood", (path.display().to_string(),))
            .map_err(|e| DataError::key(path, "<read>", format_err(py, &e)))?;
        let (x, y): (PyReadonlyArray2<f32>, PyReadonlyArray1<f32>) =
            r.extract().map_err(|e| DataError::key(path, "<arrays>", format!("unexpected arrays: {e}")))?;
        let (n, d) = (x.shape()[0], x.shape()[1]);
        let xs = x.as_slice().map_err(|e| DataError::key(path, "x", e.to_string()))?.to_vec();
        let ys = y.as_slice().map_err(|e| DataError::key(path, "y", e.to_string()))?.iter().map(|v| *v > 0.5).collect();
        Ok((xs, n, d, ys))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_then_load_round_trips_and_leaves_no_temp_file() {
        let dir = std::env::temp_dir().join(format!("darl-hdf5-rt-{}", std::process::id()));
        let path = dir.join("rt.hdf5");
        let obs = Matrix { rows: 4, dim: 3, data: (0..12).map(|i| i as f32 * 0.5).collect() };
        let next = Matrix { rows: 4, dim: 3, data: (0..12).map(|i| i as f32 + 0.25).collect() };
        let act = Matrix { rows: 4, dim: 2, data: vec![0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7, -0.8] };
        let rew = [1.0f32, 2.0, 3.0, 4.0];
        let term = [false, true, false, false];
        let tout = [false, false, false, true];
        write_d4rl(
            &path,
            &[
                ("observations", Column::F32(&obs)),
                ("next_observations", Column::F32(&next)),
                ("actions", Column::F32(&act)),
                ("rewards", Column::F32Vec(&rew)),
                ("terminals", Column::Flags(&term)),
                ("timeouts", Column::Flags(&tout)),
            ],
            &[("algorithm", Meta::Str("test".into())), ("seed", Meta::I64(7)), ("score", Meta::F64(1.5))],
        )
        .unwrap();
        let d = load(&path).unwrap();
        assert_eq!(d.observations, obs);
        assert_eq!(d.next_observations.as_ref(), Some(&next));
        assert_eq!(d.actions, act);
        assert_eq!(d.rewards, rew);
        assert_eq!(d.terminals, term);
        assert_eq!(d.timeouts, tout);
        assert_eq!(d.metadata.get("algorithm").map(String::as_str), Some("test"));
        assert_eq!(d.metadata.get("seed").map(String::as_str), Some("7"));
        let leftovers: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
            .collect();
        assert!(leftovers.is_empty());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn d4rl_names_resolve_under_the_dataset_dir() {
        let dir = std::env::temp_dir().join(format!("darl-resolve-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("hopper_medium_replay-v2.hdf5"), b"x").unwrap();
        // SAFETY of set_var: this test is the only one reading D4RL_DATASET_DIR.
        unsafe { std::env::set_var("D4RL_DATASET_DIR", &dir) };
        let p = resolve_path("hopper-medium-replay-v2").unwrap();
        assert_eq!(p, dir.join("hopper_medium_replay-v2.hdf5"));
        let e = resolve_path("walker2d-expert-v2").unwrap_err().to_string();
        assert!(e.contains("walker2d_expert-v2.hdf5"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn missing_set_hint_names_the_recipe_only_for_sets_it_lists() {
        let dir = std::env::temp_dir().join(format!("darl-hint-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let recipe = dir.join("datasets.yaml");
        std::fs::write(&recipe, "sets:\n  - {name: hopper-random-gen-v2, task: hopper, level: random}\n").unwrap();
        let listed = missing_set_hint(&recipe, "hopper-random-gen-v2");
        assert_eq!(listed, "; make it with: darl collect --recipe configs/datasets.yaml --only hopper-random-gen-v2");
        let other = missing_set_hint(&recipe, "hopper-expert-gen-v2");
        assert!(other.contains("does not list `hopper-expert-gen-v2`"), "{other}");
        assert!(!other.starts_with("; make it with"), "{other}");
        // The shipped recipe lists the nine sets of the campaign.
        let shipped = PathBuf::from(env!("DARL_BUILD_ROOT")).join("configs/datasets.yaml");
        assert!(missing_set_hint(&shipped, "walker2d-medium-replay-gen-v2").starts_with("; make it with"));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn generated_set_names_resolve_under_the_project_data_dir() {
        // `darl collect` writes <root>/data/<name>.hdf5; the bare name finds it from any cwd.
        let name = format!("zz-resolve-test-{}-gen-v2", std::process::id());
        let data = PathBuf::from(env!("DARL_BUILD_ROOT")).join("data");
        std::fs::create_dir_all(&data).unwrap();
        let file = data.join(format!("{name}.hdf5"));
        let e = resolve_path(&name).unwrap_err().to_string();
        assert!(e.contains(&file.display().to_string()), "{e}");
        assert!(e.contains(&format!("configs/datasets.yaml does not list `{name}`")), "{e}");
        std::fs::write(&file, b"x").unwrap();
        let got = resolve_path(&name);
        std::fs::remove_file(&file).ok();
        assert_eq!(got.unwrap(), file);
    }
}
