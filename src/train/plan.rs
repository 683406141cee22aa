//! Planning a training process: a [`TrainRequest`] (what was asked for: a config file, a
//! preset, a run to resume, seeds, packed members) becomes the member runs ([`TrainPlan`]).
//! The configs are validated once, the device is picked once, the pack conflicts are checked
//! once and each run directory's checkpoint (and its state) is read once; the directories are
//! locked, and nothing is written to them until every member is known to be good.
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use tch::Device;

use super::{default_run_dir, lock_run, pick_device, prepare, MemberRun, RunLock, TrainError};
use crate::config::{Config, ConfigError, Pack, PackError, Precision, Set, Source};
use crate::runs::EvalSummary;

/// A training request as the user gave it. One of `config`, `resume`, `algo` + `task` or
/// `members` names the runs.
#[derive(Debug, Clone, Default)]
pub struct TrainRequest {
    /// A config file (with `resume`: resumed in that directory).
    pub config: Option<PathBuf>,
    /// A run directory to continue (its `config.yaml` unless `config` is given).
    pub resume: Option<PathBuf>,
    /// A preset: `Config::defaults_yaml(algo, task)`.
    pub algo: Option<String>,
    pub task: Option<String>,
    /// Several runs of one config, one per seed, packed into one process.
    pub seeds: Option<Vec<u64>>,
    /// The run directory (with `seeds`: the parent of one directory per seed).
    pub out: Option<PathBuf>,
    /// With `seeds`: continue runs that exist instead of refusing them.
    pub continue_runs: bool,
    /// Packed members given one by one: (config file, run directory), each resumed if it exists.
    pub members: Vec<(PathBuf, PathBuf)>,
    /// Start existing runs over, or resume under a changed config.
    pub force: bool,
    /// Train in bf16 on a CPU that emulates it.
    pub allow_slow_bf16: bool,
    /// Overrides merged into every run's config, in order: the `--set` pairs, then the flags
    /// that stand for a key (`--steps N` is `train.steps = N`).
    pub sets: Vec<Set>,
}

/// Why a request cannot become runs.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("darl train needs --config FILE, or --algo A --task T (or --resume RUN_DIR, or --member CONFIG=RUN_DIR)")]
    NoRuns,
    #[error("darl train needs --config FILE, or --algo A with --task T (or --resume RUN_DIR)")]
    NoPreset,
    #[error("--resume {} and --out {} name different run directories", resume.display(), out.display())]
    ResumeOut { resume: PathBuf, out: PathBuf },
    #[error("--seeds trains several runs: use it without --seed and --resume (--continue resumes each run)")]
    SeedsWith,
    /// `--seeds ARG` does not parse (`part` is the piece that does not), or repeats a seed.
    #[error("--seeds {arg}: {}", match part {
        Some(p) => format!("`{p}` is not a seed or a range like 0-5"),
        None => "give one or more distinct seeds".to_string(),
    })]
    Seeds { arg: String, part: Option<String> },
    #[error("--seeds {arg}: more than {MAX_SEEDS} seeds in one process (each packed member holds ~270 MiB of memory on a 1M-row set and up to 3 checkpoints on disk); split the seeds over several runs or a sweep")]
    TooManySeeds { arg: String },
    #[error("{} and {} would train the same config with the same seed ({label} s{seed}): each (config, seed) trains once", first.display(), second.display())]
    SameRun { first: PathBuf, second: PathBuf, label: String, seed: u64 },
    #[error("{} and {} cannot train in one process: their configs differ in {keys} (packing allows seed, label, truncation.eta/c_min/c_max, the uncertainty settings and darl/tqc/n-darl)", first.display(), other.display())]
    PackConflict { first: PathBuf, other: PathBuf, keys: String },
    #[error("{}: named twice (each packed run needs its own directory)", dir.display())]
    NamedTwice { dir: PathBuf },
    #[error("train.precision: bf16, but this CPU has no native bf16 matmuls (no AMX-BF16 or AVX512-BF16): they would be emulated, ~19x slower than fp32; use --set train.precision=fp32, or pass --allow-slow-bf16")]
    SlowBf16,
    #[error("{}: already holds a run ({detail}); pass --continue to continue the --seeds runs, or --force to start them over", run_dir.display())]
    SeedsExist { run_dir: PathBuf, detail: String },
    #[error(transparent)]
    Pack(PackError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Train(#[from] TrainError),
}

/// The most seeds one `--seeds` trains in one process: a packed member holds about 270 MiB on
/// a 1M-row set (`results/bench-memory-1M-x4.json`), so 64 fill ~17 GiB of a 24 GiB machine.
pub const MAX_SEEDS: usize = 64;

/// `--seeds 0,1,2` or `--seeds 0-5` (or a mix: `0-2,7`): the seeds in order, each once, at
/// most [`MAX_SEEDS`] (counted before they are listed, so a huge range is refused at once).
pub fn parse_seeds(s: &str) -> Result<Vec<u64>, PlanError> {
    let mut out = Vec::new();
    let too_many = || PlanError::TooManySeeds { arg: s.to_string() };
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let bad = || PlanError::Seeds { arg: s.to_string(), part: Some(part.to_string()) };
        match part.split_once('-') {
            Some((lo, hi)) => {
                let (lo, hi): (u64, u64) =
                    (lo.trim().parse().map_err(|_| bad())?, hi.trim().parse().map_err(|_| bad())?);
                if hi < lo {
                    return Err(bad());
                }
                // Counted before anything is allocated: `0-18446744073709551615` is refused here.
                if (hi - lo) as u128 + 1 + out.len() as u128 > MAX_SEEDS as u128 {
                    return Err(too_many());
                }
                out.extend(lo..=hi);
            }
            None => out.push(part.parse().map_err(|_| bad())?),
        }
        if out.len() > MAX_SEEDS {
            return Err(too_many());
        }
    }
    let mut sorted = out.clone();
    sorted.sort();
    sorted.dedup();
    if out.is_empty() || sorted.len() != out.len() {
        return Err(PlanError::Seeds { arg: s.to_string(), part: None });
    }
    Ok(out)
}

/// The member runs of one training process, their directories locked.
pub struct TrainPlan {
    /// The members' configs, the pack rule checked; `members[i]` runs `pack.configs()[i]`.
    pub pack: Pack,
    pub members: Vec<MemberRun>,
    pub device: Device,
    /// Every run directory is the default one under the project's `results/runs`.
    pub default_dirs: bool,
    locks: Vec<RunLock>,
    /// Directories this plan created (innermost first after sorting): removed again when the
    /// run fails before writing anything into them.
    created: Vec<PathBuf>,
}

/// The request's runs: (config, run dir, resume?) each, the configs validated.
fn runs_of(req: &TrainRequest) -> Result<Vec<(Config, PathBuf, bool)>, PlanError> {
    if let (Some(r), Some(o)) = (&req.resume, &req.out) {
        if r != o {
            return Err(PlanError::ResumeOut { resume: r.clone(), out: o.clone() });
        }
    }
    if req.seeds.is_some() && (req.sets.iter().any(|s| s.key == "seed") || req.resume.is_some()) {
        return Err(PlanError::SeedsWith);
    }
    // With --seeds, one directory per seed: under --out, or the default one.
    let seed_dir = |m: &Config| match &req.out {
        Some(parent) => parent.join(default_run_dir(m).file_name().unwrap_or_default()),
        None => default_run_dir(m),
    };
    let per_seed = |cfg: &Config, seeds: &[u64]| -> Vec<(Config, PathBuf, bool)> {
        seeds
            .iter()
            .map(|&seed| {
                let mut m = cfg.clone();
                m.seed = seed;
                let dir = seed_dir(&m);
                (m, dir, req.continue_runs)
            })
            .collect()
    };
    let mut runs = Vec::new();
    if let Some(path) = req.config.clone().or_else(|| req.resume.as_ref().map(|r| r.join("config.yaml"))) {
        let cfg = config_of(Some(&path), req)?;
        match &req.seeds {
            Some(seeds) => runs = per_seed(&cfg, seeds),
            None => {
                let dir = req.resume.clone().or_else(|| req.out.clone()).unwrap_or_else(|| default_run_dir(&cfg));
                let resume = req.resume.is_some() || req.continue_runs;
                runs.push((cfg, dir, resume));
            }
        }
    } else if req.members.is_empty() && req.algo.is_some() {
        let cfg = config_of(None, req)?;
        match &req.seeds {
            Some(seeds) => runs = per_seed(&cfg, seeds),
            None => {
                let dir = req.out.clone().unwrap_or_else(|| default_run_dir(&cfg));
                runs.push((cfg, dir, req.continue_runs));
            }
        }
    } else if req.members.is_empty() {
        return Err(PlanError::NoRuns);
    }
    for (c, d) in &req.members {
        runs.push((config_of(Some(c), req)?, d.clone(), true));
    }
    // One (config, seed) trains once, as `--seeds 0,0` is refused (one pass: linear in S).
    let mut seen: std::collections::HashMap<String, usize> = std::collections::HashMap::with_capacity(runs.len());
    for (i, (cfg, dir, _)) in runs.iter().enumerate() {
        if let Some(&j) = seen.get(&cfg.to_yaml()) {
            return Err(PlanError::SameRun {
                first: runs[j].1.clone(),
                second: dir.clone(),
                label: cfg.label().to_string(),
                seed: cfg.seed,
            });
        }
        seen.insert(cfg.to_yaml(), i);
    }
    Ok(runs)
}

/// A config (file, or the preset's defaults when `path` is None) through the one door, with
/// the request's overrides.
fn config_of(path: Option<&Path>, req: &TrainRequest) -> Result<Config, PlanError> {
    let source = match (path, &req.algo, &req.task) {
        (Some(p), _, _) => Source::File(p.to_path_buf()),
        (None, Some(algo), Some(task)) => Source::Preset { algo: algo.clone(), task: task.clone() },
        _ => return Err(PlanError::NoPreset),
    };
    Ok(Config::load(&source, &req.sets)?)
}

/// Turns a request into its member runs: configs validated, device picked, pack conflicts and
/// bf16 support checked, each directory prepared ([`prepare`]: fresh, resumed or refused) and
/// locked. On an error nothing is left behind but what was there before.
pub fn plan(req: &TrainRequest) -> Result<TrainPlan, PlanError> {
    let runs = runs_of(req)?;
    let first = &runs[0].0;
    let device = pick_device(first.device)?;
    if device == Device::Cpu
        && runs.iter().any(|r| r.0.train.precision == Precision::Bf16)
        && !crate::nets::cpu_has_native_bf16()
        && !req.allow_slow_bf16
    {
        return Err(PlanError::SlowBf16);
    }
    // The pack rule, checked here once: agents::build takes the pack as given.
    let pack = Pack::new(runs.iter().map(|r| r.0.clone()).collect()).map_err(|e| match e {
        PackError::Conflict { first, other, keys } => {
            PlanError::PackConflict { first: runs[first].1.clone(), other: runs[other].1.clone(), keys }
        }
        e => PlanError::Pack(e),
    })?;
    for (i, (_, dir, _)) in runs.iter().enumerate() {
        if runs[..i].iter().any(|r| r.1 == *dir) {
            return Err(PlanError::NamedTwice { dir: dir.clone() });
        }
    }
    let default_dirs = req.out.is_none() && req.resume.is_none() && req.members.is_empty();
    let mut plan =
        TrainPlan { pack, members: Vec::new(), device, default_dirs, locks: Vec::new(), created: Vec::new() };
    for (cfg, dir, resume) in runs {
        if let Err(e) = plan.add(&cfg, dir, resume, req) {
            plan.remove_empty_dirs();
            return Err(e);
        }
    }
    Ok(plan)
}

impl TrainPlan {
    fn add(&mut self, cfg: &Config, dir: PathBuf, resume: bool, req: &TrainRequest) -> Result<(), PlanError> {
        // The dir and each missing ancestor (a --seeds parent), innermost first.
        let mut d = Some(dir.as_path());
        while let Some(p) = d.filter(|p| !p.as_os_str().is_empty() && !p.exists()) {
            if !self.created.iter().any(|c| c == p) {
                self.created.push(p.to_path_buf());
            }
            d = p.parent();
        }
        let plan = prepare(cfg, &dir, resume, req.force).map_err(|e| match e {
            // `--seeds` forbids --resume: its way to continue is --continue.
            TrainError::Exists { run_dir, detail } if req.seeds.is_some() => PlanError::SeedsExist { run_dir, detail },
            e => e.into(),
        })?;
        self.locks.push(lock_run(&dir)?);
        self.members.push(MemberRun { run_dir: dir, plan });
        Ok(())
    }

    /// Loads the data and env and trains the members ([`super::load_and_train`]); a run that
    /// fails before writing anything leaves no empty directory behind.
    pub fn train(mut self, stop: Option<Arc<AtomicBool>>) -> Result<Vec<EvalSummary>, TrainError> {
        let members = std::mem::take(&mut self.members);
        let result = super::load_and_train(self.pack.clone(), members, self.device, stop);
        if result.is_err() {
            self.remove_empty_dirs();
        }
        result
    }

    /// Removes the directories this plan created that hold nothing but their lock.
    fn remove_empty_dirs(&mut self) {
        self.locks.clear();
        // Innermost first (each ancestor after its children), so emptied parents go too.
        self.created.sort_by_key(|d| std::cmp::Reverse(d.components().count()));
        for d in &self.created {
            let only_lock =
                std::fs::read_dir(d).map(|rd| rd.flatten().all(|e| e.file_name() == ".lock")).unwrap_or(false);
            if only_lock {
                let _ = std::fs::remove_file(d.join(".lock"));
                let _ = std::fs::remove_dir(d);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{parse_seeds, PlanError};

    /// Lists, ranges and mixes parse in order; an empty, reversed, repeated or non-numeric
    /// piece is refused with the message `darl train --seeds` prints.
    #[test]
    fn seeds_parse_as_lists_and_ranges_each_seed_once() {
        assert_eq!(parse_seeds("0,1,2").unwrap(), vec![0, 1, 2]);
        assert_eq!(parse_seeds("0-2, 7").unwrap(), vec![0, 1, 2, 7]);
        assert_eq!(parse_seeds("5").unwrap(), vec![5]);
        let msg = |s: &str| parse_seeds(s).unwrap_err().to_string();
        assert_eq!(msg("0,0"), "--seeds 0,0: give one or more distinct seeds");
        assert_eq!(msg("0-2,1"), "--seeds 0-2,1: give one or more distinct seeds");
        assert_eq!(msg(","), "--seeds ,: give one or more distinct seeds");
        assert_eq!(msg("3-1"), "--seeds 3-1: `3-1` is not a seed or a range like 0-5");
        assert_eq!(msg("1-0x"), "--seeds 1-0x: `1-0x` is not a seed or a range like 0-5");
        assert!(matches!(parse_seeds("a"), Err(PlanError::Seeds { part: Some(p), .. }) if p == "a"));
    }

    /// A seed list past the cap is refused in one line naming the cap, at once and without
    /// allocating the range (these used to panic, abort on a 44.8 GB allocation, or hang).
    #[test]
    fn seed_lists_past_the_cap_are_refused_at_once() {
        let t0 = std::time::Instant::now();
        for arg in ["0-18446744073709551615", "0-99999999", "0-9999", "0-63,64", "5,0-63"] {
            let e = parse_seeds(arg).unwrap_err();
            assert!(matches!(e, PlanError::TooManySeeds { .. }), "{arg}: {e}");
            let m = e.to_string();
            assert!(m.contains("more than 64 seeds") && m.contains(arg) && !m.contains('\n'), "{m}");
        }
        assert!(t0.elapsed().as_secs_f64() < 1.0);
        assert_eq!(parse_seeds("0-63").unwrap().len(), super::MAX_SEEDS);
    }
}
