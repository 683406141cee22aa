//! Provenance: which code, libraries, settings and data made a result. Written into every
//! `eval.json`, `darl bench --json` record and `results/datasets.json` entry.
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::hash::file_sha256;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Provenance {
    /// The commit the binary was built from (40 hex; empty outside a git checkout).
    pub git_commit: String,
    /// Whether the tree had uncommitted changes to tracked files when the binary was built.
    pub git_dirty: bool,
    pub darl_version: String,
    pub libtorch: String,
    /// `cpu` or `cuda:N`.
    pub device: String,
    /// libtorch intra-op threads.
    pub threads: i64,
    /// Matmul precision (`fp32` / `bf16`).
    pub precision: String,
    /// SHA-256 of the resolved config (the run dir's `config.yaml`), when there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config_sha256: Option<String>,
    /// SHA-256 of the dataset file's bytes, when there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dataset_sha256: Option<String>,
    /// SHA-256 of the dataset's arrays (`Dataset::content_sha256`): equal for the same data
    /// in files whose metadata differ. Absent in runs made before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dataset_content_sha256: Option<String>,
}

impl Provenance {
    /// This binary and process: commit, versions, `device`, the current thread count.
    pub fn here(device: tch::Device, precision: crate::config::Precision) -> Self {
        Provenance {
            git_commit: env!("DARL_BUILD_GIT_COMMIT").to_string(),
            git_dirty: env!("DARL_BUILD_GIT_DIRTY") == "true",
            darl_version: env!("CARGO_PKG_VERSION").to_string(),
            libtorch: env!("DARL_BUILD_TORCH_VERSION").to_string(),
            device: match device {
                tch::Device::Cuda(i) => format!("cuda:{i}"),
                _ => "cpu".into(),
            },
            threads: tch::get_num_threads() as i64,
            precision: format!("{precision:?}").to_lowercase(),
            config_sha256: None,
            dataset_sha256: None,
            dataset_content_sha256: None,
        }
    }

    pub fn with_config(mut self, yaml: &str) -> Self {
        self.config_sha256 = Some(crate::hash::sha256_hex(yaml.as_bytes()));
        self
    }

    pub fn with_dataset(mut self, path: &Path) -> std::io::Result<Self> {
        self.dataset_sha256 = Some(file_sha256(path)?);
        Ok(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn provenance_names_the_commit_and_hashes_the_config() {
        let pr = Provenance::here(tch::Device::Cpu, crate::config::Precision::Fp32).with_config("a: 1\n");
        if Path::new(env!("DARL_BUILD_ROOT")).join(".git").exists() {
            assert_eq!(pr.git_commit.len(), 40, "built from a git checkout: {pr:?}");
            assert!(pr.git_commit.chars().all(|c| c.is_ascii_hexdigit()));
        }
        assert_eq!(pr.config_sha256.as_deref(), Some(crate::hash::sha256_hex(b"a: 1\n").as_str()));
    }
}
