//! Build script: locates the `.venv` interpreter, libtorch and libpython, and bakes their
//! paths into the binary (rpath + compile-time constants) so `target/release/darl` runs from
//! any directory with nothing exported.
use std::path::{Path, PathBuf};
use std::process::Command;

const PROBE: &str = r#"
import sys, sysconfig, site, os
print("LIBDIR=" + (sysconfig.get_config_var("LIBDIR") or ""))
print("PURELIB=" + sysconfig.get_paths()["purelib"])
print("PREFIX=" + sys.prefix)
print("BASE_PREFIX=" + sys.base_prefix)
print("VERSION=%d.%d" % sys.version_info[:2])
try:
    import importlib.util
    spec = importlib.util.find_spec("torch")
    print("TORCHLIB=" + (os.path.join(os.path.dirname(spec.origin), "lib") if spec else ""))
    if spec:
        v = open(os.path.join(os.path.dirname(spec.origin), "version.py")).read()
        import re
        m = re.search(r"^__version__\s*=\s*['\"]([^'\"]+)", v, re.M)
        print("TORCHVERSION=" + (m.group(1) if m else ""))
except Exception:
    print("TORCHLIB=")
"#;

fn main() {
    println!("cargo:rerun-if-env-changed=PYO3_PYTHON");
    println!("cargo:rerun-if-changed=build.rs");
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let python = std::env::var("PYO3_PYTHON").map(PathBuf::from).unwrap_or_else(|_| manifest.join(".venv/bin/python"));
    let out = Command::new(&python).arg("-c").arg(PROBE).output();
    let text = match out {
        Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout).to_string(),
        _ => {
            println!(
                "cargo:warning=darl: cannot run {} — run `make setup` (it creates .venv and builds)",
                python.display()
            );
            String::new()
        }
    };
    let get = |k: &str| text.lines().find_map(|l| l.strip_prefix(&format!("{k}="))).unwrap_or("").to_string();
    let libdir = get("LIBDIR");
    let torchlib = get("TORCHLIB");
    let prefix = get("PREFIX");
    // The venv's own interpreter path (not resolved through symlinks: that would leave the venv).
    let python_abs = if python.is_absolute() { python.clone() } else { manifest.join(&python) };
    println!("cargo:rustc-env=DARL_BUILD_PYTHON={}", python_abs.display());
    println!("cargo:rustc-env=DARL_BUILD_VENV={}", prefix);
    println!("cargo:rustc-env=DARL_BUILD_SITE={}", get("PURELIB"));
    println!("cargo:rustc-env=DARL_BUILD_PYHOME={}", get("BASE_PREFIX"));
    println!("cargo:rustc-env=DARL_BUILD_PYVERSION={}", get("VERSION"));
    println!("cargo:rustc-env=DARL_BUILD_PYDIR={}", manifest.join("py").display());
    println!("cargo:rustc-env=DARL_BUILD_ROOT={}", manifest.display());
    println!("cargo:rustc-env=DARL_BUILD_TORCH_VERSION={}", get("TORCHVERSION"));
    // Provenance: the commit the binary was built from and whether what it is built from (or
    // runs, py/) had uncommitted changes then; results/ and configs/ edits do not count
    // (rebuilt when HEAD, the index or a source file changes).
    let git = |args: &[&str]| -> Option<String> {
        let o = Command::new("git").args(args).current_dir(&manifest).output().ok()?;
        o.status.success().then(|| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    let commit = git(&["rev-parse", "HEAD"]).unwrap_or_default();
    let dirty = git(&[
        "status",
        "--porcelain",
        "--untracked-files=no",
        "--",
        "src",
        "py",
        "build.rs",
        "Cargo.toml",
        "Cargo.lock",
    ])
    .is_none_or(|s| !s.is_empty());
    println!("cargo:rustc-env=DARL_BUILD_GIT_COMMIT={commit}");
    println!("cargo:rustc-env=DARL_BUILD_GIT_DIRTY={dirty}");
    for p in [".git/HEAD", ".git/index", "src", "py", "Cargo.toml"] {
        if manifest.join(p).exists() {
            println!("cargo:rerun-if-changed={}", manifest.join(p).display());
        }
    }
    // RUNPATH entries are searched before the ldconfig cache, so the interpreter's own
    // libpython wins over a system libpython3.x of the same soname.
    if !libdir.is_empty() {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{libdir}");
    }
    if !torchlib.is_empty() {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{torchlib}");
        // The PyPI wheel carries CUDA; `--as-needed` would drop libtorch_cuda because no symbol
        // of it is referenced directly, and then CUDA is never registered at run time.
        if Path::new(&torchlib).join("libtorch_cuda.so").exists() {
            println!("cargo:rustc-link-search=native={torchlib}");
            println!("cargo:rustc-link-arg=-Wl,--no-as-needed,-ltorch_cuda,--as-needed");
            println!("cargo:rustc-env=DARL_BUILD_TORCH_CUDA=1");
        } else {
            println!("cargo:rustc-env=DARL_BUILD_TORCH_CUDA=0");
        }
    } else {
        println!("cargo:rustc-env=DARL_BUILD_TORCH_CUDA=0");
    }
}
