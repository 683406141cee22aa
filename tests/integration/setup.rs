//! The set-up contract: the binary starts anywhere with nothing exported, and a missing
//! venv or package gives one clear line naming the interpreter, the module and the fix.
use super::common::*;
use std::process::Command;

#[test]
fn info_runs_from_another_directory_with_nothing_exported() {
    let r = darl(&["info", "--json"]);
    assert_eq!(r.code, 0, "stderr: {}", r.stderr);
    let v = r.json();
    assert_eq!(v["python_ok"], true);
    assert!(v["libtorch"].as_str().unwrap_or("").starts_with("2.13.0"), "{v}");
    assert_eq!(v["libtorch_cuda_linked"], true, "the PyPI wheel's libtorch_cuda must stay linked");
    assert!(v["interpreter"].as_str().unwrap_or("").ends_with(".venv/bin/python"));
}

#[test]
fn version_names_libtorch() {
    let r = darl(&["--version"]);
    assert_eq!(r.code, 0);
    assert!(r.stdout.contains("libtorch 2.13.0"), "{}", r.stdout);
}

#[test]
fn missing_venv_is_one_clear_line() {
    let r = darl_env(&["eval", "--task", "hopper-random-v2", "--episodes", "1"], &[("DARL_VENV", "/nonexistent/venv")]);
    assert_eq!(r.code, 1);
    let lines: Vec<&str> = r.stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{}", r.stderr);
    assert!(lines[0].contains("/nonexistent/venv") && lines[0].contains("make setup"), "{}", r.stderr);
    assert!(lines[0].contains("interpreter /nonexistent/venv/bin/python"), "{}", r.stderr);
}

#[test]
fn missing_package_names_module_interpreter_and_fix() {
    // A venv layout whose site-packages is empty: numpy (the first required module) is missing.
    let venv = scratch("emptyvenv");
    let site = std::path::Path::new(env!("DARL_BUILD_SITE"))
        .strip_prefix(env!("DARL_BUILD_VENV"))
        .expect("site-packages inside the venv")
        .to_path_buf();
    std::fs::create_dir_all(venv.join(&site)).unwrap();
    let r =
        darl_env(&["eval", "--task", "hopper-random-v2", "--episodes", "1"], &[("DARL_VENV", venv.to_str().unwrap())]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    let lines: Vec<&str> = r.stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{}", r.stderr);
    let l = lines[0];
    assert!(l.contains("module 'numpy'"), "{l}");
    assert!(l.contains(&format!("{}/bin/python", venv.display())), "{l}");
    assert!(l.contains("run `make setup`"), "{l}");
    assert!(!l.contains("Traceback") && !l.contains("panicked"), "{l}");
}

/// The generated result tables in README.md and results/README.md are what `make results`
/// writes from the committed results files.
#[test]
fn readme_tables_match_results() {
    let r = darl(&["readme", "--check"]);
    assert_eq!(r.code, 0, "{}{}", r.stdout, r.stderr);
}

/// A user who cannot read the embedded interpreter's standard library gets one line naming it
/// and the fix, not CPython's path dump (measured before the check: 29 lines and an abort).
/// The case needs a standard library this user cannot read: run as root, the command drops to
/// `nobody` with `setpriv`, and libpython itself is copied where `nobody` can load it.
#[test]
fn an_unreadable_interpreter_prefix_is_one_line() {
    let home = std::path::Path::new(env!("DARL_BUILD_PYHOME"));
    let ver = env!("DARL_BUILD_PYVERSION");
    let as_nobody = |prog: &str| {
        let mut c = Command::new("setpriv");
        c.args(["--reuid=65534", "--regid=65534", "--clear-groups", "env", "-i", "HOME=/tmp", "PATH=/usr/bin:/bin"]);
        c.arg(prog);
        c
    };
    let stdlib_probe = home.join(format!("lib/python{ver}/encodings/__init__.py"));
    let hidden = as_nobody("test").arg("-r").arg(&stdlib_probe).status().map(|s| !s.success());
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 || hidden.is_err() || !hidden.unwrap() {
        eprintln!("not run: needs root, setpriv and a standard library ({}) that nobody cannot read", home.display());
        return;
    }
    let lib = scratch("nobody-lib");
    let so = format!("libpython{ver}.so.1.0");
    std::fs::copy(home.join("lib").join(&so), lib.join(&so)).expect("copy libpython");
    let o = as_nobody("/usr/bin/env")
        .arg(format!("LD_LIBRARY_PATH={}", lib.display()))
        .arg(bin())
        .args(["eval", "--policy", "random", "--task", "hopper", "--episodes", "1"])
        .current_dir(&lib)
        .output()
        .expect("spawn darl as nobody");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    let stdlib = home.join(format!("lib/python{ver}")).display().to_string();
    assert!(lines[0].contains(&stdlib) && lines[0].contains("cannot be read"), "{stderr}");
    assert!(lines[0].contains("make clean-venv setup") && lines[0].contains("a+rX"), "{stderr}");
}
