//! The set-up contract: the binary starts anywhere with nothing exported, and a missing
//! venv or package gives one clear line naming the interpreter, the module and the fix.
use super::common::*;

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
