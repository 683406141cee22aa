//! The dataset recipe (`configs/datasets.yaml`, `darl collect --recipe FILE [--only NAME…]`):
//! every generated set with the exact `collect` settings that make it. Rerunning makes the sets
//! that are missing, reusing finished SAC runs and resuming interrupted ones, and records each
//! set in `results/datasets.json` and `results/datasets.md`.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::{io_err, CollectError};

type Result<T, E = CollectError> = std::result::Result<T, E>;
use serde::{Deserialize, Serialize};

use super::Level;

/// One generated set. Defaults are `darl collect`'s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetRecipe {
    /// The file is `<data_dir>/<name>.hdf5`; must be `<env>-<level>-gen-v2`.
    pub name: String,
    pub task: String,
    pub level: Level,
    #[serde(default = "d_size")]
    pub size: usize,
    #[serde(default)]
    pub seed: u64,
    /// SAC env-step budget (medium / medium-replay stop at the medium policy).
    #[serde(default = "d_steps")]
    pub steps: u64,
    #[serde(default = "d_warmup")]
    pub warmup: usize,
    #[serde(default = "d_critic_lr")]
    pub critic_lr: f64,
    #[serde(default = "d_alpha")]
    pub init_alpha: f64,
    #[serde(default = "d_eval_every")]
    pub eval_every: u64,
    #[serde(default = "d_eval_episodes")]
    pub eval_episodes: usize,
}

fn d_size() -> usize {
    1_000_000
}
fn d_steps() -> u64 {
    1_000_000
}
fn d_warmup() -> usize {
    10_000
}
fn d_critic_lr() -> f64 {
    3e-4
}
fn d_alpha() -> f64 {
    1.0
}
fn d_eval_every() -> u64 {
    5_000
}
fn d_eval_episodes() -> usize {
    5
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Recipe {
    pub sets: Vec<SetRecipe>,
}

impl Recipe {
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = crate::fsx::read_to_string(path)?;
        let r: Recipe = serde_yaml::from_str(&text).map_err(|e| io_err(path, format!("not a dataset recipe: {e}")))?;
        let mut seen = std::collections::BTreeSet::new();
        for s in &r.sets {
            if !seen.insert(&s.name) {
                return Err(io_err(path, format!("set {} is listed twice", s.name)));
            }
            if s.size == 0 || s.steps == 0 || s.eval_every == 0 || s.eval_episodes == 0 {
                return Err(io_err(
                    path,
                    format!("set {}: size, steps, eval_every and eval_episodes must be ≥ 1", s.name),
                ));
            }
        }
        Ok(r)
    }

    /// The sets `only` names (all when empty), in the file's order; an unknown name is an error.
    pub fn select(&self, only: &[String]) -> Result<Vec<&SetRecipe>> {
        for o in only {
            if !self.sets.iter().any(|s| &s.name == o) {
                let names: Vec<&str> = self.sets.iter().map(|s| s.name.as_str()).collect();
                return Err(CollectError::Refused(format!(
                    "--only {o}: no such set in the recipe (sets: {})",
                    names.join(", ")
                )));
            }
        }
        Ok(self.sets.iter().filter(|s| only.is_empty() || only.contains(&s.name)).collect())
    }
}

/// What `results/datasets.json` keeps per set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetRecord {
    pub name: String,
    pub transitions: usize,
    pub rows: usize,
    pub episodes: usize,
    pub return_mean: f64,
    pub score_mean: Option<f64>,
    /// SAC env steps of the behaviour policy (0 for random sets).
    pub sac_env_steps: u64,
    /// Generation time on the machine that made it (SAC included); null when the file existed
    /// before the recipe first recorded it.
    pub wall_s: Option<f64>,
    pub recipe: SetRecipe,
    /// SHA-256 of the file's bytes.
    #[serde(default)]
    pub dataset_sha256: Option<String>,
    /// SHA-256 of the set's arrays (`Dataset::content_sha256`): equal for the same data whatever
    /// the file's metadata (which stores the generator's commit); absent in older records.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub content_sha256: Option<String>,
    /// The binary (commit, versions, threads) that made the file; null for files made before
    /// provenance was recorded (their hash is still checked and kept).
    #[serde(default)]
    pub provenance: Option<crate::provenance::Provenance>,
    /// The recipe file the set was made by (`darl collect --recipe FILE`), as given; absent in
    /// records written before it was recorded (those were made by configs/datasets.yaml).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recipe_file: Option<String>,
    /// The SAC policy behind a medium, medium-replay or expert set and how it was chosen (the
    /// candidates' evaluations, the chosen step, the set's own score); absent in older records.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy_choice: Option<super::PolicyChoice>,
}

impl DatasetRecord {
    /// The record in one line (printed as each set of a recipe is made or found).
    pub fn line(&self) -> String {
        format!(
            "{}: {} transitions, {} episodes, score {} (SAC env steps {})",
            self.name,
            self.transitions,
            self.episodes,
            self.score_mean.map_or("n/a".into(), |m| format!("{m:.1}")),
            self.sac_env_steps
        )
    }
}

/// How a set just made (or found) differs from its record: the recorded vs the present episodes,
/// mean return and content hash, where they differ (a content hash is compared only when both
/// have one; without it, episodes and return). None = the same set, or nothing recorded.
pub fn differs_from_record(previous: &DatasetRecord, now: &DatasetRecord) -> Option<String> {
    let content = match (&previous.content_sha256, &now.content_sha256) {
        (Some(a), Some(b)) => a != b,
        _ => false,
    };
    // Means agree to ~1e-12 when the episodes are the same (summation order).
    let ret = (previous.return_mean - now.return_mean).abs() > 1e-9 * previous.return_mean.abs().max(1.0);
    if !(content || previous.episodes != now.episodes || ret || previous.transitions != now.transitions) {
        return None;
    }
    let short =
        |h: &Option<String>| h.as_deref().map_or("not recorded".to_string(), |h| h[..12.min(h.len())].to_string());
    Some(format!(
        "set {} differs from its record: recorded {} transitions, {} episodes, mean return {:.1}, content {}; made here {} transitions, {} episodes, mean return {:.1}, content {}. Runs on this file are not comparable with committed runs on the recorded set (sets made through SAC do not repeat across CPU families; random sets do)",
        now.name,
        previous.transitions,
        previous.episodes,
        previous.return_mean,
        short(&previous.content_sha256),
        now.transitions,
        now.episodes,
        now.return_mean,
        short(&now.content_sha256)
    ))
}

/// Reads `results/datasets.json` (empty when missing).
pub fn read_records(path: &Path) -> Result<BTreeMap<String, DatasetRecord>> {
    match std::fs::read_to_string(path) {
        Ok(t) => {
            let v: Vec<DatasetRecord> =
                serde_json::from_str(&t).map_err(|e| io_err(path, format!("not a datasets record list: {e}")))?;
            Ok(v.into_iter().map(|r| (r.name.clone(), r)).collect())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(BTreeMap::new()),
        Err(e) => Err(io_err(path, format!("cannot read: {e}"))),
    }
}

/// Writes the records as JSON (in the recipe's order, then any others) and as a markdown table.
pub fn write_records(
    json_path: &Path,
    md_path: &Path,
    recipe: &Recipe,
    recs: &BTreeMap<String, DatasetRecord>,
) -> Result<()> {
    let mut ordered: Vec<&DatasetRecord> = recipe.sets.iter().filter_map(|s| recs.get(&s.name)).collect();
    ordered.extend(recs.values().filter(|r| !recipe.sets.iter().any(|s| s.name == r.name)));
    let json = serde_json::to_string_pretty(&ordered).map_err(|e| io_err(json_path, e))?;
    crate::checkpoint::write_atomic(json_path, json.as_bytes())?;
    // The recipe files the records name (older records, without one, came from the default).
    let mut files: Vec<String> = Vec::new();
    for r in &ordered {
        let f = r.recipe_file.clone().unwrap_or_else(|| "configs/datasets.yaml".into());
        if !files.contains(&f) {
            files.push(f);
        }
    }
    let made_by = files.iter().map(|f| format!("`darl collect --recipe {f}`")).collect::<Vec<_>>().join(" and ");
    let mut md = format!(
        "# Generated datasets\n\nMade by {made_by} (D4RL's recipe; settings per set in \
         that file). Scores are D4RL-normalised means over the set's episodes. Wall time is on the machine that made \
         the set (2 cores), SAC included.\n\n\
         | set | transitions | rows | episodes | return | score | SAC env steps | wall |\n| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n",
    );
    for r in &ordered {
        md += &format!(
            "| {} | {} | {} | {} | {:.1} | {} | {} | {} |\n",
            r.name,
            r.transitions,
            r.rows,
            r.episodes,
            r.return_mean,
            r.score_mean.map_or("—".into(), |s| format!("{s:.1}")),
            r.sac_env_steps,
            r.wall_s.map_or("—".into(), |w| format!("{:.0} min", w / 60.0))
        );
    }
    let chosen: Vec<&DatasetRecord> = ordered.iter().copied().filter(|r| r.policy_choice.is_some()).collect();
    if !chosen.is_empty() {
        md += "\nBehaviour policies (SAC snapshots), chosen by evaluations of 50 episodes with sampled actions: \
                medium within ±15 of D4RL's medium score by the run's quick evaluation, the set kept only when its own \
                score is within ±10; expert the best of the three best quick evaluations, at least 75. \
                medium-replay ends where its medium policy was taken.\n\n";
        for r in chosen {
            if let Some(c) = &r.policy_choice {
                md += &format!("- {}: {}\n", r.name, c.line());
            }
        }
    }
    crate::fsx::write(md_path, md)?;
    Ok(())
}

/// The data file of a set.
pub fn set_path(data_dir: &Path, s: &SetRecipe) -> PathBuf {
    data_dir.join(format!("{}.hdf5", s.name))
}

/// What a recipe run takes from the command line rather than from the recipe.
#[derive(Debug, Clone)]
pub struct RecipeRun {
    pub recipe: PathBuf,
    /// Set names to make (all when empty).
    pub only: Vec<String>,
    /// Where the sets' files go.
    pub data_dir: PathBuf,
    /// Where `datasets.json` / `datasets.md` go.
    pub records_dir: PathBuf,
    /// SAC checkpoint interval (env steps).
    pub checkpoint_every: u64,
    pub threads: usize,
    pub progress: bool,
}

impl SetRecipe {
    /// `collect`'s options for this set: its settings, written to `<data_dir>/<name>.hdf5`; the
    /// SAC checkpoint interval, threads and progress bar come from the caller.
    pub fn options(
        &self,
        data_dir: &Path,
        checkpoint_every: u64,
        threads: usize,
        progress: bool,
    ) -> Result<super::CollectOptions> {
        if checkpoint_every == 0 {
            return Err(CollectError::Refused("--checkpoint-every must be ≥ 1".into()));
        }
        let sac = crate::agents::SacConfig {
            warmup_steps: self.warmup,
            buffer_size: self.steps as usize,
            critic_lr: self.critic_lr,
            init_alpha: self.init_alpha,
            ..Default::default()
        };
        Ok(super::CollectOptions {
            task: crate::env::resolve_task(&self.task)?,
            level: self.level,
            size: self.size,
            seed: self.seed,
            steps: self.steps,
            eval_every: self.eval_every,
            eval_episodes: self.eval_episodes,
            checkpoint_every,
            out: Some(set_path(data_dir, self)),
            force: false,
            sac,
            progress,
            data_dir: data_dir.to_path_buf(),
            threads,
        })
    }
}

/// Makes each selected set in the recipe's order when its file is missing, then records it
/// (`datasets.json` / `datasets.md` rewritten after every set, so a stopped run keeps what it
/// made). A set that differs from its earlier record is reported as a warning. `on_set` gets
/// each set's new record. Returns the two record files.
pub fn make_sets(run: &RecipeRun, mut on_set: impl FnMut(&DatasetRecord)) -> Result<(PathBuf, PathBuf)> {
    let path = run.recipe.as_path();
    let r = Recipe::from_file(path)?;
    crate::fsx::create_dir_all(&run.records_dir)?;
    let (json_path, md_path) = (run.records_dir.join("datasets.json"), run.records_dir.join("datasets.md"));
    let mut recs = read_records(&json_path)?;
    for set in r.select(&run.only)? {
        let o = set.options(&run.data_dir, run.checkpoint_every, run.threads, run.progress)?;
        let out = set_path(&o.data_dir, set);
        let named = super::default_out(&o, set.level);
        if named != out {
            return Err(CollectError::Refused(format!(
                "{}: set {}: the file would be {}, but collect names a {} {} set {}",
                path.display(),
                set.name,
                out.display(),
                set.task,
                set.level.name(),
                named.display()
            )));
        }
        let existed = out.exists();
        eprintln!("darl collect: set {} ({})", set.name, if existed { "exists" } else { "making it" });
        let t0 = std::time::Instant::now();
        super::collect(&o)?;
        let wall = t0.elapsed().as_secs_f64();
        let rec = record(set, &o, &out, path, existed.then(|| recs.get(&set.name)).flatten(), wall, existed)?;
        if let Some(w) = recs.get(&set.name).filter(|p| p.recipe == *set).and_then(|p| differs_from_record(p, &rec)) {
            eprintln!("darl: warning: {w}");
        }
        copy_sac_curve(&o, &run.records_dir)?;
        on_set(&rec);
        // Read again before writing: another recipe run (another set, on the other core) may
        // have recorded a set since this one started; its record must not be lost.
        recs = read_records(&json_path)?;
        recs.insert(set.name.clone(), rec);
        write_records(&json_path, &md_path, &r, &recs)?;
    }
    Ok((json_path, md_path))
}

/// Copies the SAC run's learning curve (`curve.csv`) behind a set to
/// `<records>/sac/<env>-sac-s<seed>.csv`, so the curve is committed with the set's record.
fn copy_sac_curve(o: &super::CollectOptions, records_dir: &Path) -> Result<()> {
    let dir = super::sac_dir(o);
    let curve = dir.join("curve.csv");
    if o.level == Level::Random || !curve.exists() {
        return Ok(());
    }
    let to = records_dir.join("sac");
    crate::fsx::create_dir_all(&to)?;
    let name = dir.file_name().map_or_else(|| "sac".into(), |n| n.to_string_lossy().into_owned());
    crate::fsx::copy(&curve, &to.join(format!("{name}.csv")))?;
    Ok(())
}

/// The recorded choice of the SAC policy behind a set of `o`'s level (medium-replay: its
/// medium policy's), from the SAC run's directory.
fn policy_choice(o: &super::CollectOptions) -> Result<Option<super::PolicyChoice>> {
    let level = match o.level {
        Level::Medium | Level::MediumReplay => Level::Medium,
        Level::Expert => Level::Expert,
        Level::Random | Level::MediumExpert => return Ok(None),
    };
    super::PolicyChoice::read(&super::choice_file(&super::sac_dir(o), level))
}

/// The record of the set just made or found at `out`. Provenance of the binary that made the
/// file: this one when it made it now; the recorded one when the file is the one recorded
/// (same hash); else unknown.
fn record(
    set: &SetRecipe,
    o: &super::CollectOptions,
    out: &Path,
    recipe: &Path,
    found: Option<&DatasetRecord>,
    wall: f64,
    existed: bool,
) -> Result<DatasetRecord> {
    let ds = crate::data::load(out)?;
    let spec = crate::env::spec(&o.task)?;
    let tr = ds.transitions(crate::config::TimeLimits::Drop, spec.max_episode_steps)?;
    let rets: Vec<f64> = ds.episodes().iter().map(|e| e.ret).collect();
    let s = crate::scores::summarize(&rets, o.task.family);
    let sac_env_steps = ds.metadata.get("training_steps").and_then(|v| v.trim().parse().ok()).unwrap_or(0);
    let previous = found.filter(|p| p.recipe == *set);
    let sha = crate::hash::file_sha256(out).map_err(|e| io_err(out, format!("cannot read: {e}")))?;
    let provenance = if existed {
        previous.filter(|p| p.dataset_sha256.as_deref() == Some(sha.as_str())).and_then(|p| p.provenance.clone())
    } else {
        let mut p = crate::provenance::Provenance::here(tch::Device::Cpu, crate::config::Precision::Fp32);
        p.dataset_sha256 = Some(sha.clone());
        Some(p)
    };
    Ok(DatasetRecord {
        name: set.name.clone(),
        transitions: tr.len(),
        rows: ds.rows(),
        episodes: rets.len(),
        return_mean: s.return_mean,
        score_mean: s.score_mean,
        sac_env_steps,
        wall_s: if existed { previous.and_then(|p| p.wall_s) } else { Some(wall) },
        recipe: set.clone(),
        dataset_sha256: Some(sha),
        provenance,
        content_sha256: Some(ds.content_sha256()),
        recipe_file: Some(recipe.display().to_string()),
        policy_choice: policy_choice(o)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recipe_parses_with_defaults_and_selects() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.yaml");
        std::fs::write(
            &p,
            "sets:\n  - {name: hopper-random-gen-v2, task: hopper, level: random}\n  \
             - {name: hopper-medium-replay-gen-v2, task: hopper, level: medium-replay, seed: 1, steps: 100000, critic_lr: 0.001, warmup: 5000}\n",
        )
        .unwrap();
        let r = Recipe::from_file(&p).unwrap();
        assert_eq!(r.sets[0].size, 1_000_000);
        assert_eq!((r.sets[1].seed, r.sets[1].critic_lr, r.sets[1].warmup), (1, 0.001, 5000));
        assert_eq!(r.select(&[]).unwrap().len(), 2);
        assert_eq!(r.select(&["hopper-medium-replay-gen-v2".into()]).unwrap()[0].level, Level::MediumReplay);
        let e = r.select(&["nope".into()]).unwrap_err().to_string();
        assert!(e.contains("hopper-random-gen-v2"), "{e}");
        // Unknown keys and duplicates are refused.
        std::fs::write(&p, "sets:\n  - {name: a, task: hopper, level: random, sise: 3}\n").unwrap();
        assert!(format!("{:#}", Recipe::from_file(&p).unwrap_err()).contains("sise"));
        std::fs::write(
            &p,
            "sets:\n  - {name: a, task: hopper, level: random}\n  - {name: a, task: hopper, level: random}\n",
        )
        .unwrap();
        assert!(Recipe::from_file(&p).unwrap_err().to_string().contains("twice"));
    }

    #[test]
    fn records_round_trip_in_recipe_order() {
        let dir = tempfile::tempdir().unwrap();
        let set = |name: &str| SetRecipe {
            name: name.into(),
            task: "hopper".into(),
            level: Level::Random,
            size: 10,
            seed: 0,
            steps: 1,
            warmup: 1,
            critic_lr: 3e-4,
            init_alpha: 1.0,
            eval_every: 1,
            eval_episodes: 1,
        };
        let recipe = Recipe { sets: vec![set("b"), set("a")] };
        let rec = |name: &str, w: Option<f64>| DatasetRecord {
            name: name.into(),
            transitions: 9,
            rows: 10,
            episodes: 1,
            return_mean: 1.5,
            score_mean: Some(0.5),
            sac_env_steps: 0,
            wall_s: w,
            recipe: set(name),
            dataset_sha256: None,
            provenance: None,
            content_sha256: None,
            recipe_file: None,
            policy_choice: None,
        };
        let recs: BTreeMap<String, DatasetRecord> =
            [("a".to_string(), rec("a", Some(120.0))), ("b".to_string(), rec("b", None))].into_iter().collect();
        let (j, m) = (dir.path().join("datasets.json"), dir.path().join("datasets.md"));
        write_records(&j, &m, &recipe, &recs).unwrap();
        let back = read_records(&j).unwrap();
        assert_eq!(back, recs);
        let text = std::fs::read_to_string(&j).unwrap();
        assert!(text.find("\"b\"").unwrap() < text.find("\"a\"").unwrap(), "recipe order");
        let md = std::fs::read_to_string(&m).unwrap();
        assert!(md.contains("| a | 9 | 10 | 1 | 1.5 | 0.5 | 0 | 2 min |"), "{md}");
        assert!(read_records(&dir.path().join("missing.json")).unwrap().is_empty());
    }
}
