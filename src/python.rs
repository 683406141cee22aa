//! The embedded CPython: finds `.venv`, puts its site-packages and `py/` on `sys.path`, checks
//! the required modules once, and turns Python exceptions into one-line Rust errors.
use std::path::PathBuf;
use std::sync::OnceLock;

use pyo3::prelude::*;
use pyo3::types::PyModule;

/// Modules every Python-using command needs; checked once at start-up.
pub const REQUIRED_MODULES: &[&str] = &["numpy", "h5py", "gymnasium", "mujoco"];

#[derive(Debug, Clone, thiserror::Error)]
pub enum PyEnvError {
    #[error("Python environment {venv} not found (interpreter {interpreter}); run `make setup` in {root}")]
    NoVenv { venv: String, interpreter: String, root: String },
    #[error("Python module '{module}' cannot be imported by {interpreter} ({detail}); run `make setup` in {root}")]
    MissingModule { module: String, interpreter: String, detail: String, root: String },
    #[error("embedded Python is {runtime} but {interpreter} is Python {built}; run `make setup` in {root}")]
    VersionMismatch { runtime: String, built: String, interpreter: String, root: String },
    #[error("the Python standard library {stdlib} cannot be read by this user ({detail}): darl embeds the interpreter its venv was made from; give this user read access to {home} (chmod -R a+rX), or run `make clean-venv setup PYTHON=<a python3 this user can read>` in {root}")]
    Unreadable { stdlib: String, detail: String, home: String, root: String },
    #[error("{0}")]
    Python(String),
}

/// Whether the standard library under `home` (CPython `version`, e.g. "3.11") can be read:
/// an interpreter that cannot read its `encodings` package aborts the process with a
/// multi-line path dump, so this is checked before it starts.
pub fn check_stdlib(home: &std::path::Path, version: &str, root: &str) -> Result<(), PyEnvError> {
    let stdlib = home.join("lib").join(format!("python{version}"));
    let probe = stdlib.join("encodings").join("__init__.py");
    match std::fs::File::open(&probe) {
        Ok(_) => Ok(()),
        Err(e) => Err(PyEnvError::Unreadable {
            stdlib: stdlib.display().to_string(),
            detail: format!("{}: {e}", probe.display()),
            home: home.display().to_string(),
            root: root.to_string(),
        }),
    }
}

/// Where the interpreter pieces live. Baked in at build time; `DARL_VENV` overrides the venv.
#[derive(Debug, Clone)]
pub struct PyPaths {
    pub root: PathBuf,
    pub venv: PathBuf,
    pub interpreter: PathBuf,
    pub site_packages: PathBuf,
    pub py_dir: PathBuf,
}

impl PyPaths {
    pub fn resolve() -> Self {
        let root = PathBuf::from(env!("DARL_BUILD_ROOT"));
        let built_venv = PathBuf::from(env!("DARL_BUILD_VENV"));
        let built_site = PathBuf::from(env!("DARL_BUILD_SITE"));
        match std::env::var_os("DARL_VENV") {
            Some(v) => {
                let venv = PathBuf::from(v);
                // Keep the site-packages path relative to the venv layout.
                let site = built_site
                    .strip_prefix(&built_venv)
                    .map(|rel| venv.join(rel))
                    .unwrap_or_else(|_| venv.join("lib/python3/site-packages"));
                PyPaths {
                    interpreter: venv.join("bin/python"),
                    site_packages: site,
                    venv,
                    py_dir: root.join("py"),
                    root,
                }
            }
            None => PyPaths {
                interpreter: PathBuf::from(env!("DARL_BUILD_PYTHON")),
                site_packages: built_site,
                venv: built_venv,
                py_dir: root.join("py"),
                root,
            },
        }
    }
}

static READY: OnceLock<Result<(), PyEnvError>> = OnceLock::new();

/// Initialises the interpreter once and checks the modules; every later call returns the
/// cached result, so a missing package is reported the same way by every command.
/// The venv's interpreter (for Python scripts darl runs as child processes).
pub fn interpreter() -> PathBuf {
    PyPaths::resolve().interpreter
}

pub fn ensure() -> Result<(), PyEnvError> {
    READY.get_or_init(init).clone()
}

fn init() -> Result<(), PyEnvError> {
    let p = PyPaths::resolve();
    let root = p.root.display().to_string();
    let interpreter = p.interpreter.display().to_string();
    if !p.site_packages.is_dir() {
        return Err(PyEnvError::NoVenv { venv: p.venv.display().to_string(), interpreter, root });
    }
    // Without a home, an embedded interpreter looks for `python3` on PATH to find its standard
    // library and may pick the system one (/usr/lib/python3.x) next to our libpython: its C
    // modules then fail to load. Point it at the standard library it was built with, and keep
    // user site-packages out. Set once, before the interpreter starts.
    let home = env!("DARL_BUILD_PYHOME");
    if !home.is_empty() {
        check_stdlib(std::path::Path::new(home), env!("DARL_BUILD_PYVERSION"), &root)?;
        std::env::set_var("PYTHONHOME", home);
    }
    std::env::set_var("PYTHONNOUSERSITE", "1");
    // Headless rendering (videos): MuJoCo picks its GL backend from MUJOCO_GL at import.
    if std::env::var_os("MUJOCO_GL").is_none() {
        std::env::set_var("MUJOCO_GL", "egl");
    }
    Python::attach(|py| -> Result<(), PyEnvError> {
        let sys = py.import("sys").map_err(|e| PyEnvError::Python(format_err(py, &e)))?;
        let vi = sys.getattr("version_info").and_then(|v| v.extract::<(u32, u32, u32, String, u32)>());
        if let Ok((maj, min, ..)) = vi {
            let runtime = format!("{maj}.{min}");
            let built = env!("DARL_BUILD_PYVERSION");
            if !built.is_empty() && runtime != built {
                return Err(PyEnvError::VersionMismatch {
                    runtime,
                    built: built.to_string(),
                    interpreter: interpreter.clone(),
                    root: root.clone(),
                });
            }
        }
        // The venv's site-packages (with its .pth files) and py/ go first; the base
        // interpreter's own site-packages are removed so nothing installed by hand is used.
        let code = c"
import sys, site
def _darl_paths(site_dir, py_dir, prefix):
    sys.path[:] = [p for p in sys.path if 'site-packages' not in p and 'dist-packages' not in p]
    site.addsitedir(site_dir)
    if py_dir not in sys.path:
        sys.path.insert(0, py_dir)
    sys.prefix = sys.exec_prefix = prefix
";
        let m = PyModule::from_code(py, code, c"darl_boot.py", c"darl_boot")
            .map_err(|e| PyEnvError::Python(format_err(py, &e)))?;
        m.getattr("_darl_paths")
            .and_then(|f| {
                f.call1((
                    p.site_packages.display().to_string(),
                    p.py_dir.display().to_string(),
                    p.venv.display().to_string(),
                ))
            })
            .map_err(|e| PyEnvError::Python(format_err(py, &e)))?;
        for module in REQUIRED_MODULES {
            if let Err(e) = py.import(*module) {
                return Err(PyEnvError::MissingModule {
                    module: module.to_string(),
                    interpreter: interpreter.clone(),
                    detail: format_err(py, &e),
                    root: root.clone(),
                });
            }
        }
        Ok(())
    })
}

/// Imports one of darl's own glue modules from `py/` (after [`ensure`]).
pub fn glue<'py>(py: Python<'py>, name: &str) -> Result<Bound<'py, PyModule>, PyEnvError> {
    py.import(name).map_err(|e| PyEnvError::MissingModule {
        module: name.to_string(),
        interpreter: PyPaths::resolve().interpreter.display().to_string(),
        detail: format_err(py, &e),
        root: PyPaths::resolve().root.display().to_string(),
    })
}

/// "ExceptionType: message" on one line, plus the innermost Python frame when there is one.
pub fn format_err(py: Python<'_>, e: &PyErr) -> String {
    let ty = e.get_type(py).name().map(|n| n.to_string()).unwrap_or_else(|_| "Exception".to_string());
    let msg = e.value(py).to_string();
    let mut out = format!("{ty}: {msg}");
    if let Some(tb) = e.traceback(py) {
        let mut cur = Some(tb);
        let mut last = None;
        while let Some(t) = cur {
            last = Some(t.clone());
            cur = t.getattr("tb_next").ok().and_then(|n| n.cast_into().ok());
        }
        if let Some(t) = last {
            let file = t
                .getattr("tb_frame")
                .and_then(|f| f.getattr("f_code"))
                .and_then(|c| c.getattr("co_filename"))
                .and_then(|s| s.extract::<String>());
            let line = t.getattr("tb_lineno").and_then(|l| l.extract::<u32>());
            if let (Ok(file), Ok(line)) = (file, line) {
                out.push_str(&format!(" (at {file}:{line})"));
            }
        }
    }
    // The exception's own cause (`raise ... from e`) often holds the real reason.
    if let Ok(cause) = e.value(py).getattr("__cause__") {
        if !cause.is_none() {
            let cty = cause.get_type().name().map(|n| n.to_string()).unwrap_or_default();
            out.push_str(&format!("; caused by {cty}: {cause}"));
        }
    }
    out.split_whitespace().collect::<Vec<_>>().join(" ")
}

#[cfg(test)]
mod tests {
    /// A standard library that cannot be read (here: missing) is one line naming it and the fix.
    #[test]
    fn an_unreadable_standard_library_is_one_line_naming_it() {
        let home = std::env::temp_dir().join(format!("darl-no-python-home-{}", std::process::id()));
        let e = super::check_stdlib(&home, "3.11", "/proj").unwrap_err().to_string();
        let stdlib = home.join("lib/python3.11").display().to_string();
        assert!(!e.contains('\n'), "{e}");
        assert!(e.contains(&stdlib) && e.contains("cannot be read") && e.contains("make clean-venv setup"), "{e}");
        // The interpreter this build embeds passes.
        let built = std::path::Path::new(env!("DARL_BUILD_PYHOME"));
        super::check_stdlib(built, env!("DARL_BUILD_PYVERSION"), "/proj").unwrap();
    }
}
