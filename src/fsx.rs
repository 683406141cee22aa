//! File-system calls whose errors name the path (std's say only "File exists (os error 17)").
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
#[error("{path}: cannot {what}: {message}")]
pub struct PathError {
    pub path: PathBuf,
    pub what: &'static str,
    pub message: String,
}

fn err<'a>(path: &'a Path, what: &'static str) -> impl FnOnce(std::io::Error) -> PathError + 'a {
    move |e| {
        // "File exists" from mkdir means a file sits where a directory was wanted.
        let message = match e.kind() {
            std::io::ErrorKind::AlreadyExists | std::io::ErrorKind::NotADirectory => {
                format!("{e} (a part of the path is a file, not a directory)")
            }
            _ => e.to_string(),
        };
        PathError { path: path.to_path_buf(), what, message }
    }
}

pub fn create_dir_all(path: &Path) -> Result<(), PathError> {
    std::fs::create_dir_all(path).map_err(err(path, "create the directory"))
}

pub fn write(path: &Path, bytes: impl AsRef<[u8]>) -> Result<(), PathError> {
    std::fs::write(path, bytes).map_err(err(path, "write"))
}

pub fn create(path: &Path) -> Result<std::fs::File, PathError> {
    std::fs::File::create(path).map_err(err(path, "create"))
}

pub fn open(path: &Path) -> Result<std::fs::File, PathError> {
    std::fs::File::open(path).map_err(err(path, "open"))
}

/// An exclusive flock(2) on `path` (created if missing), or `None` when another open file
/// holds it — another process, or another open of the same file in this one. Held while the
/// returned file lives; the kernel drops it when the process dies.
pub fn try_lock(path: &Path) -> Result<Option<std::fs::File>, PathError> {
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(path)
        .map_err(err(path, "open for locking"))?;
    use std::os::unix::io::AsRawFd;
    // SAFETY: flock on a descriptor we own.
    let held = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0;
    Ok((!held).then_some(f))
}

pub fn read_to_string(path: &Path) -> Result<String, PathError> {
    std::fs::read_to_string(path).map_err(err(path, "read"))
}

/// Copies `from` to `to`; the error names both.
pub fn copy(from: &Path, to: &Path) -> Result<(), PathError> {
    std::fs::copy(from, to).map(|_| ()).map_err(|e| PathError {
        path: to.to_path_buf(),
        what: "copy",
        message: format!("from {}: {e}", from.display()),
    })
}

/// Every file under `dir` (recursively) whose path satisfies `keep` (tests walk the repo).
#[cfg(test)]
pub(crate) fn files_under(dir: &Path, keep: &dyn Fn(&Path) -> bool) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(files_under(&p, keep));
        } else if keep(&p) {
            out.push(p);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_name_the_path_and_say_a_file_is_in_the_way() {
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("afile");
        std::fs::write(&f, b"x").unwrap();
        let e = create_dir_all(&f.join("sub")).unwrap_err().to_string();
        assert!(e.contains("afile/sub") && e.contains("cannot create the directory") && e.contains("is a file"), "{e}");
        let e = create_dir_all(&f).unwrap_err().to_string();
        assert!(e.contains("afile: cannot create the directory: File exists") && e.contains("is a file"), "{e}");
        let e = write(&f.join("x.csv"), b"1").unwrap_err().to_string();
        assert!(e.contains("afile/x.csv: cannot write"), "{e}");
        let e = copy(&d.path().join("missing"), &d.path().join("to")).unwrap_err().to_string();
        assert!(e.contains("to: cannot copy: from") && e.contains("missing"), "{e}");
    }
}
