//! Shared helpers: run the binary, make the fixture files once per process.
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

pub const PYTHON: &str = env!("DARL_BUILD_PYTHON");

pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_darl")
}

/// A scratch directory that lives for the whole test process.
pub fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("darl-it-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).expect("create scratch dir");
    d
}

/// The fixture files of tests/fixtures/make_datasets.py, written once.
pub fn fixtures() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = scratch("fixtures");
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/make_datasets.py");
        let out = Command::new(PYTHON).arg(&script).arg(&d).output().expect("run fixture script");
        assert!(out.status.success(), "fixture script failed: {}", String::from_utf8_lossy(&out.stderr));
        d
    })
}

pub struct Run {
    pub code: i32,
    pub stdout: String,
    pub stderr: String,
}

impl Run {
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_str(&self.stdout)
            .unwrap_or_else(|e| panic!("stdout is not JSON ({e}): {}\nstderr: {}", self.stdout, self.stderr))
    }
}

/// Runs darl from a neutral directory with a clean environment (no venv or torch variables).
pub fn darl(args: &[&str]) -> Run {
    darl_env(args, &[])
}

pub fn darl_env(args: &[&str], env: &[(&str, &str)]) -> Run {
    let cwd = scratch("cwd");
    let mut c = Command::new(bin());
    c.args(args).current_dir(&cwd);
    for v in ["VIRTUAL_ENV", "PYO3_PYTHON", "LIBTORCH_USE_PYTORCH", "PYTHONPATH", "PYTHONHOME", "LD_LIBRARY_PATH"] {
        c.env_remove(v);
    }
    c.env("PATH", "/usr/bin:/bin");
    for (k, v) in env {
        c.env(k, v);
    }
    let o: Output = c.output().expect("spawn darl");
    Run {
        code: o.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
    }
}

pub fn fixture(name: &str) -> String {
    fixtures().join(name).display().to_string()
}
