//! Sweeps: a YAML file of base configs × axes (tasks, seeds, any config field) expanded to a
//! grid of runs with stable names, their resolved configs, and each run's status read from its
//! directory. Launchers: `local` (N parallel `darl train` processes) and `slurm` (an sbatch array).
mod data_check;
pub mod local;
mod only;
mod overview;
pub mod slurm;
mod start;
pub use data_check::{done_on_other_data, DataCheck};
pub use only::name_matches;
pub use overview::{status_rows, status_text};
pub use start::{begin, dry_run_lines, load, precision_lines, prepare, refuses_bf16};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::config::{Config, Set, Source};

#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("{path}: {message}")]
    Spec { path: PathBuf, message: String },
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    /// A process the sweep starts (`darl train`, a prepare step, squeue, sbatch) that cannot
    /// start or failed.
    #[error("{what}: {message}")]
    Command { what: String, message: String },
    #[error("sweep stopped by a signal; the runs checkpointed — rerun the same command to continue")]
    Stopped,
    #[error("--only {only:?}: no run of {} matches", file.display())]
    NoMatch { only: Vec<String>, file: PathBuf },
    #[error(transparent)]
    File(#[from] crate::fsx::PathError),
}

fn cmd_err(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> SweepError {
    let what = what.into();
    move |e| SweepError::Command { what, message: e.to_string() }
}

/// This process's binary, which the sweep starts for its runs and prepare steps.
fn current_exe() -> Result<PathBuf, SweepError> {
    std::env::current_exe().map_err(cmd_err("cannot locate the darl binary"))
}

fn spec_err(path: &Path, message: impl Into<String>) -> SweepError {
    SweepError::Spec { path: path.to_path_buf(), message: message.into() }
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> SweepError + '_ {
    move |e| SweepError::Io { path: path.to_path_buf(), message: e.to_string() }
}

/// A sweep file (`configs/sweeps/*.yaml`).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    pub name: String,
    /// Output directory (relative paths are under the project root); `--out` overrides.
    #[serde(default)]
    pub out: Option<String>,
    /// darl commands run once before the grid (e.g. `collect` a dataset; they are idempotent).
    /// `{out}` in an argument is the sweep's output directory.
    #[serde(default)]
    pub prepare: Vec<Vec<String>>,
    /// Other sweeps' output directories (relative paths are under the project root). A run of
    /// this grid whose resolved config equals a finished run's there in everything but `label`
    /// is taken from there instead of trained again (see [`reuse_finished`]).
    #[serde(default)]
    pub reuse: Vec<String>,
    pub groups: Vec<Group>,
}

/// One block of the grid: every algo × task × seed × axis combination.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Group {
    /// Base config path; `{algo}` and `{task}` are substituted (relative to the project root).
    /// Without it, each run starts from its algorithm's defaults for the task, as
    /// `darl train --algo A --task T` does; `set:` then plays the part of `--set`.
    #[serde(default)]
    pub config: Option<String>,
    pub algos: Vec<String>,
    pub tasks: Vec<String>,
    #[serde(default = "default_seeds")]
    pub seeds: Vec<u64>,
    /// Config fields (dotted: `truncation.eta`) → values; the grid is their product.
    #[serde(default)]
    pub axes: BTreeMap<String, Vec<serde_yaml::Value>>,
    /// Fixed config fields for every run of the group.
    #[serde(default)]
    pub set: BTreeMap<String, serde_yaml::Value>,
    /// Column name in tables and plots (default: the algo, plus axis values); `{algo}` substituted.
    #[serde(default)]
    pub label: Option<String>,
}

fn default_seeds() -> Vec<u64> {
    vec![0]
}

/// One run of the grid.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// Stable, filesystem-safe: `<label>-<task>-s<seed>`.
    pub name: String,
    pub config: Config,
}

/// Options that apply to every run of a sweep.
#[derive(Debug, Clone, Default)]
pub struct SweepOverrides {
    pub steps: Option<u64>,
}

pub fn project_path(p: &str) -> PathBuf {
    let pb = PathBuf::from(p);
    if pb.is_absolute() {
        pb
    } else {
        PathBuf::from(env!("DARL_BUILD_ROOT")).join(pb)
    }
}

pub fn load_spec(path: &Path) -> Result<SweepSpec, SweepError> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    let spec: SweepSpec = serde_yaml::from_str(&text).map_err(|e| spec_err(path, e.to_string()))?;
    if spec.groups.is_empty() {
        return Err(spec_err(path, "groups: needs at least one group"));
    }
    // The name becomes results/sweeps/<name>: one plain path component, nothing that climbs.
    let n = spec.name.as_str();
    if n.is_empty() || n == "." || n == ".." || n.contains(['/', '\\']) || n.contains('\0') {
        return Err(spec_err(
            path,
            format!("name: {n:?} must be one plain path component (e.g. table3-gen): it names results/sweeps/<name>"),
        ));
    }
    for (gi, g) in spec.groups.iter().enumerate() {
        for (axis, empty) in
            [("algos", g.algos.is_empty()), ("tasks", g.tasks.is_empty()), ("seeds", g.seeds.is_empty())]
        {
            if empty {
                return Err(spec_err(
                    path,
                    format!("groups[{gi}].{axis}: empty, so the group has no runs; list at least one"),
                ));
            }
        }
        let mut seen = std::collections::BTreeSet::new();
        if let Some(d) = g.seeds.iter().find(|s| !seen.insert(**s)) {
            return Err(spec_err(path, format!("groups[{gi}].seeds: seed {d} is listed twice; list each seed once")));
        }
    }
    Ok(spec)
}

/// The output directory: `--out`, else the file's `out`, else `results/sweeps/<name>`.
pub fn out_dir(spec: &SweepSpec, out: Option<&Path>) -> PathBuf {
    match (out, &spec.out) {
        (Some(o), _) => o.to_path_buf(),
        (None, Some(o)) => project_path(o),
        (None, None) => project_path(&format!("results/sweeps/{}", spec.name)),
    }
}

fn scalar(v: &serde_yaml::Value) -> String {
    match v {
        serde_yaml::Value::String(s) => s.clone(),
        other => serde_yaml::to_string(other).unwrap_or_default().trim().to_string(),
    }
}

fn safe(s: &str) -> String {
    s.chars().map(|c| if c.is_ascii_alphanumeric() || "-_.=".contains(c) { c } else { '_' }).collect()
}

/// Expands the grid in file order: group → algo → task → axis values → seed.
pub fn expand(spec: &SweepSpec, path: &Path, out: &Path, ov: &SweepOverrides) -> Result<Vec<RunSpec>, SweepError> {
    let mut runs = Vec::new();
    let mut seen = BTreeMap::new();
    let outs = out.display().to_string();
    for (gi, g) in spec.groups.iter().enumerate() {
        // The product of the axes, as a list of (key, value) assignments.
        let mut combos: Vec<Vec<(String, serde_yaml::Value)>> = vec![Vec::new()];
        for (k, vals) in &g.axes {
            if vals.is_empty() {
                return Err(spec_err(path, format!("groups[{gi}].axes.{k}: no values")));
            }
            combos = combos
                .into_iter()
                .flat_map(|c| {
                    vals.iter().map(move |v| {
                        let mut c = c.clone();
                        c.push((k.clone(), v.clone()));
                        c
                    })
                })
                .collect();
        }
        for algo in &g.algos {
            for task in &g.tasks {
                let (base_path, text) = match &g.config {
                    Some(c) => {
                        let p = project_path(&c.replace("{algo}", algo).replace("{task}", task));
                        let text = std::fs::read_to_string(&p)
                            .map_err(|e| spec_err(path, format!("groups[{gi}].config {}: {e}", p.display())))?;
                        (p, text)
                    }
                    None => (
                        PathBuf::from(format!("{} groups[{gi}] (defaults of {algo} for {task})", path.display())),
                        Config::defaults_yaml(algo, task).map_err(|e| spec_err(path, format!("groups[{gi}]: {e}")))?,
                    ),
                };
                let base = Source::Yaml { text, origin: base_path };
                for combo in &combos {
                    let axis_tag: String = combo
                        .iter()
                        .map(|(k, v)| format!("-{}{}", k.rsplit('.').next().unwrap_or(k), scalar(v)))
                        .collect();
                    let label = match &g.label {
                        Some(l) => l.replace("{algo}", algo),
                        None => format!("{algo}{axis_tag}"),
                    };
                    for &seed in &g.seeds {
                        // A preset (darl-authors…) names its base algorithm's defaults plus its own
                        // label: the config's `algo` is the base's.
                        let mut sets = vec![
                            Set::new("algo", Config::preset_base(algo), format!("groups[{gi}].algos: {algo}")),
                            Set::new("task", task.as_str(), format!("groups[{gi}].tasks: {task}")),
                            Set::new("seed", seed, format!("groups[{gi}].seeds: {seed}")),
                        ];
                        for (k, val) in g.set.iter().chain(combo.iter().map(|(k, v)| (k, v))) {
                            let val = match val {
                                serde_yaml::Value::String(s) => serde_yaml::Value::String(s.replace("{out}", &outs)),
                                other => other.clone(),
                            };
                            sets.push(Set::new(k, val.clone(), format!("groups[{gi}] {k}: {}", scalar(&val))));
                        }
                        if let Some(s) = ov.steps {
                            sets.push(Set::new("train.steps", s, format!("--steps {s}")));
                        }
                        if label != algo.as_str() {
                            sets.push(Set::new("label", label.as_str(), format!("groups[{gi}].label")));
                        }
                        let name = safe(&format!("{label}-{task}-s{seed}"));
                        let config = Config::load(&base, &sets)
                            .map_err(|e| spec_err(path, format!("groups[{gi}] run {name}: {e}")))?;
                        if let Some(prev) = seen.insert(name.clone(), gi) {
                            return Err(spec_err(
                                path,
                                format!("run name {name} appears twice (groups {prev} and {gi}): give one a label"),
                            ));
                        }
                        runs.push(RunSpec { name, config });
                    }
                }
            }
        }
    }
    Ok(runs)
}

/// Where a run's files live under a sweep's output directory.
pub struct Layout {
    pub out: PathBuf,
}

impl Layout {
    pub fn run_dir(&self, name: &str) -> PathBuf {
        self.out.join("runs").join(name)
    }
    pub fn config(&self, name: &str) -> PathBuf {
        self.out.join("configs").join(format!("{name}.yaml"))
    }
    pub fn log(&self, name: &str) -> PathBuf {
        self.out.join("logs").join(format!("{name}.log"))
    }
    pub fn exit_file(&self, name: &str) -> PathBuf {
        self.out.join("logs").join(format!("{name}.exit"))
    }

    /// Writes each run's resolved config (only when it changed, so reruns are no-ops).
    pub fn write_configs(&self, runs: &[RunSpec]) -> Result<(), SweepError> {
        for d in ["configs", "logs", "runs"] {
            let p = self.out.join(d);
            std::fs::create_dir_all(&p).map_err(io_err(&p))?;
        }
        for r in runs {
            let p = self.config(&r.name);
            let y = r.config.to_yaml();
            if std::fs::read_to_string(&p).ok().as_deref() != Some(y.as_str()) {
                std::fs::write(&p, y).map_err(io_err(&p))?;
            }
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RunStatus {
    Done,
    /// Another process holds the run's lock.
    Running,
    /// Stopped with a checkpoint at this step.
    Partial(u64),
    Failed(i32),
    Pending,
}

impl std::fmt::Display for RunStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunStatus::Done => write!(f, "done"),
            RunStatus::Running => write!(f, "running"),
            RunStatus::Partial(s) => write!(f, "resumable (checkpoint at step {s})"),
            RunStatus::Failed(c) => write!(f, "failed (exit {c})"),
            RunStatus::Pending => write!(f, "pending"),
        }
    }
}

/// Whether `run_dir` holds a finished run of `cfg` (an `eval.json` at `train.steps`).
pub fn is_done(run_dir: &Path, cfg: &Config) -> bool {
    std::fs::read_to_string(run_dir.join("eval.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<crate::runs::EvalSummary>(&t).ok())
        .is_some_and(|s| s.steps == cfg.train.steps)
}

pub fn status(layout: &Layout, r: &RunSpec) -> RunStatus {
    let dir = layout.run_dir(&r.name);
    if crate::train::lock_held(&dir) {
        return RunStatus::Running;
    }
    if is_done(&dir, &r.config) {
        return RunStatus::Done;
    }
    let exit = std::fs::read_to_string(layout.exit_file(&r.name)).ok().and_then(|s| s.trim().parse::<i32>().ok());
    match (exit, crate::checkpoint::list(&dir).first()) {
        (Some(c), _) if c != 0 && c != 130 => RunStatus::Failed(c),
        (_, Some((s, _))) => RunStatus::Partial(*s),
        _ => RunStatus::Pending,
    }
}

/// The command that runs (or resumes) one run: `darl train --config … --resume …`.
pub fn train_args(layout: &Layout, r: &RunSpec) -> Vec<String> {
    vec![
        "train".into(),
        "--config".into(),
        layout.config(&r.name).display().to_string(),
        "--resume".into(),
        layout.run_dir(&r.name).display().to_string(),
    ]
}

/// Groups runs, in order, into packs of at most `n` that one `darl train` process can train as
/// one model: configs that differ only where packing allows ([`Config::pack_conflicts`]) and
/// that continue from the same step. `n` ≤ 1 gives one run per pack.
pub fn packs<'a>(layout: &Layout, runs: &[&'a RunSpec], n: usize) -> Vec<Vec<&'a RunSpec>> {
    // The step a run continues from: its newest checkpoint's, whatever its status (a run that
    // failed or was killed after a checkpoint continues from there).
    let start = |r: &RunSpec| crate::checkpoint::list(&layout.run_dir(&r.name)).first().map_or(0, |c| c.0);
    let mut out: Vec<(u64, Vec<&RunSpec>)> = Vec::new();
    for r in runs {
        let s = start(r);
        let open = out
            .iter_mut()
            .find(|(st, p)| *st == s && p.len() < n.max(1) && p[0].config.pack_conflicts(&r.config).is_empty());
        match open {
            Some((_, p)) => p.push(r),
            None => out.push((s, vec![r])),
        }
    }
    out.into_iter().map(|(_, p)| p).collect()
}

/// The command that runs (or resumes) a pack: [`train_args`] for one run, else one
/// `darl train --member CONFIG=RUN_DIR …` per run.
pub fn pack_args(layout: &Layout, pack: &[&RunSpec]) -> Vec<String> {
    if let [one] = pack {
        return train_args(layout, one);
    }
    let mut args = vec!["train".to_string()];
    for r in pack {
        args.push("--member".into());
        args.push(format!("{}={}", layout.config(&r.name).display(), layout.run_dir(&r.name).display()));
    }
    args
}

/// The file a reused run's directory carries: where its results came from.
pub const REUSED_FILE: &str = "reused.json";

/// The same config apart from the column name: the same training run.
fn same_run(a: &Config, b: &Config) -> bool {
    let (mut a, mut b) = (a.clone(), b.clone());
    a.label = None;
    b.label = None;
    a.to_yaml() == b.to_yaml()
}

/// For every run of `runs` that has not started here (no checkpoint, not running, not done),
/// looks for a finished run with the same resolved config apart from `label` in the `runs/`
/// of each directory of `reuse_dirs`, and copies its results into this sweep's run dir:
/// `config.yaml` (this grid's, i.e. with this grid's label), `metrics.csv`, `eval.json` (its
/// `algo` set to this grid's label; provenance kept, so it names the source's code and config
/// hash) and [`REUSED_FILE`] naming the source. Checkpoints are not copied. Returns (run, source
/// dir) for each run taken over. Deterministic training makes this the run itself, not a proxy:
/// fig4-gen's η = 100 cells are fig3-gen's darl cells (η = 100 is the default).
pub fn reuse_finished(
    layout: &Layout,
    runs: &[RunSpec],
    reuse_dirs: &[PathBuf],
) -> Result<Vec<(String, PathBuf)>, SweepError> {
    let mut taken = Vec::new();
    for (r, src, src_cfg) in reusable(layout, runs, reuse_dirs)? {
        let dst = layout.run_dir(&r.name);
        std::fs::create_dir_all(&dst).map_err(io_err(&dst))?;
        let eval_src = src.join("eval.json");
        let text = std::fs::read_to_string(&eval_src).map_err(io_err(&eval_src))?;
        let mut eval: crate::runs::EvalSummary =
            serde_json::from_str(&text).map_err(|e| spec_err(&eval_src, e.to_string()))?;
        eval.algo = r.config.label().to_string();
        let copy = |name: &str| -> Result<(), SweepError> {
            let (a, b) = (src.join(name), dst.join(name));
            std::fs::copy(&a, &b).map(|_| ()).map_err(io_err(&b))
        };
        copy("metrics.csv")?;
        let root = Path::new(env!("DARL_BUILD_ROOT"));
        let from = src.strip_prefix(root).unwrap_or(&src);
        let note = serde_json::json!({
            "from": from.display().to_string(),
            "source_label": src_cfg.label(),
            "why": "the same resolved config as this run apart from `label`; results copied, not retrained",
        });
        let write = |name: &str, bytes: String| -> Result<(), SweepError> {
            let p = dst.join(name);
            crate::checkpoint::write_atomic(&p, bytes.as_bytes()).map_err(|e| spec_err(&p, e.to_string()))
        };
        let json = |r: serde_json::Result<String>, name: &str| -> Result<String, SweepError> {
            r.map(|t| t + "\n").map_err(|e| spec_err(&dst.join(name), format!("cannot serialise: {e}")))
        };
        write(REUSED_FILE, json(serde_json::to_string_pretty(&note), REUSED_FILE)?)?;
        write("config.yaml", r.config.to_yaml())?;
        // eval.json last: it is what marks the run done (never written empty).
        write("eval.json", json(serde_json::to_string_pretty(&eval), "eval.json")?)?;
        taken.push((r.name.clone(), src));
    }
    Ok(taken)
}

/// The pending runs of `runs` that [`reuse_finished`] would take, each with the finished run
/// it would copy and that run's config; reads only (what `darl sweep status` shows).
pub fn reusable<'a>(
    layout: &Layout,
    runs: &'a [RunSpec],
    reuse_dirs: &[PathBuf],
) -> Result<Vec<(&'a RunSpec, PathBuf, Config)>, SweepError> {
    // Finished runs of the other sweeps: (dir, config).
    let mut finished: Vec<(PathBuf, Config)> = Vec::new();
    for d in reuse_dirs {
        let rd = d.join("runs");
        if !rd.is_dir() {
            continue; // that sweep has not started (here)
        }
        let entries = std::fs::read_dir(&rd).map_err(io_err(&rd))?;
        let mut dirs: Vec<PathBuf> = entries.flatten().map(|e| e.path()).filter(|p| p.is_dir()).collect();
        dirs.sort();
        for dir in dirs {
            let cp = dir.join("config.yaml");
            let Ok(text) = std::fs::read_to_string(&cp) else { continue };
            let Ok(cfg) = Config::from_yaml(&text, &cp) else { continue };
            if is_done(&dir, &cfg) {
                finished.push((dir, cfg));
            }
        }
    }
    let mut out = Vec::new();
    for r in runs {
        if !matches!(status(layout, r), RunStatus::Pending) {
            continue;
        }
        if let Some((src, cfg)) = finished.iter().find(|(_, c)| same_run(c, &r.config)) {
            out.push((r, src.clone(), cfg.clone()));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sweep whose name is not one path component, a group with an empty axis and a group
    /// that repeats a seed are refused when the file is read, each naming what is wrong.
    #[test]
    fn bad_names_empty_axes_and_repeated_seeds_are_refused() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("s.yaml");
        let load = |text: &str| {
            std::fs::write(&p, text).unwrap();
            load_spec(&p).map(|_| ()).map_err(|e| e.to_string())
        };
        let group = "groups:\n  - {algos: [darl], tasks: [hopper-random-gen-v2], seeds: [0, 1]}\n";
        assert!(load(&format!("name: ok-name\n{group}")).is_ok());
        for bad in ["../../escape", "a/b", "..", "."] {
            let e = load(&format!("name: '{bad}'\n{group}")).unwrap_err();
            assert!(e.contains("one plain path component") && e.contains(bad), "{e}");
        }
        for (axis, line) in [
            ("algos", "  - {algos: [], tasks: [t], seeds: [0]}"),
            ("tasks", "  - {algos: [darl], tasks: [], seeds: [0]}"),
            ("seeds", "  - {algos: [darl], tasks: [t], seeds: []}"),
        ] {
            let e = load(&format!("name: x\ngroups:\n  - {{algos: [darl], tasks: [t]}}\n{line}\n")).unwrap_err();
            assert!(e.contains(&format!("groups[1].{axis}: empty")), "{e}");
        }
        let e = load("name: x\ngroups:\n  - {algos: [darl], tasks: [t], seeds: [0, 3, 0]}\n").unwrap_err();
        assert!(e.contains("groups[0].seeds: seed 0 is listed twice"), "{e}");
    }

    #[test]
    fn grid_expands_in_order_with_stable_names() {
        let d = tempfile::tempdir().unwrap();
        let base = d.path().join("base.yaml");
        std::fs::write(&base, "algo: darl\ntask: x\ntrain: {steps: 10}\n").unwrap();
        let y = format!(
            "name: t\ngroups:\n  - config: {}\n    algos: [darl]\n    tasks: [hopper-medium-v2, walker2d-medium-v2]\n    seeds: [0, 1]\n    axes: {{truncation.eta: [1, 100]}}\n    set: {{train.eval_every: 5}}\n",
            base.display()
        );
        let spec: SweepSpec = serde_yaml::from_str(&y).unwrap();
        let runs = expand(&spec, Path::new("s.yaml"), d.path(), &SweepOverrides { steps: Some(7) }).unwrap();
        let names: Vec<&str> = runs.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(names.len(), 8);
        assert_eq!(
            &names[..3],
            &["darl-eta1-hopper-medium-v2-s0", "darl-eta1-hopper-medium-v2-s1", "darl-eta100-hopper-medium-v2-s0"]
        );
        let r = &runs[2];
        assert_eq!(r.config.truncation.eta, 100.0);
        assert_eq!(r.config.train.steps, 7);
        assert_eq!(r.config.train.eval_every, 5);
        assert_eq!(r.config.label.as_deref(), Some("darl-eta100"));
        // A bad axis value is a spec error naming the run.
        let bad = y.replace("[1, 100]", "[-1]");
        let spec: SweepSpec = serde_yaml::from_str(&bad).unwrap();
        let e = expand(&spec, Path::new("s.yaml"), d.path(), &SweepOverrides::default()).unwrap_err().to_string();
        assert!(e.contains("truncation.eta") && e.contains("darl-eta-1-hopper"), "{e}");
    }

    /// A group without `config:` starts from the algorithm's defaults for the task, exactly as
    /// `darl train --algo A --task T` does; `set:` overrides like `--set`.
    #[test]
    fn groups_without_a_config_use_the_algorithm_defaults() {
        let d = tempfile::tempdir().unwrap();
        let y =
            "name: t\ngroups:\n  - algos: [tqc, td3bc]\n    tasks: [hopper-medium-v2]\n    set: {train.steps: 11}\n";
        let spec: SweepSpec = serde_yaml::from_str(y).unwrap();
        let runs = expand(&spec, Path::new("s.yaml"), d.path(), &SweepOverrides::default()).unwrap();
        for r in &runs {
            let want = Config::from_yaml(
                &Config::defaults_yaml(r.config.algo.name(), "hopper-medium-v2").unwrap(),
                Path::new("d.yaml"),
            )
            .unwrap();
            assert_eq!(r.config.train.steps, 11);
            let mut got = r.config.clone();
            got.train.steps = want.train.steps;
            assert_eq!(got.to_yaml(), want.to_yaml(), "{}", r.name);
        }
        assert_eq!(runs[0].config.truncation.c_max, 10, "tqc's defaults");
    }

    /// The darl-authors presets work in sweeps: runs named and labelled by the preset, with the
    /// authors' rule, sizes, loss normalisation and target settings.
    #[test]
    fn the_authors_presets_expand_in_sweeps() {
        use crate::config::{DropRule, LossNorm, QueryPoint};
        let d = tempfile::tempdir().unwrap();
        let y = "name: t\ngroups:\n  - algos: [darl-authors-s, darl-authors]\n    tasks: [hopper-random-gen-v2]\n    seeds: [1]\n";
        let spec: SweepSpec = serde_yaml::from_str(y).unwrap();
        let runs = expand(&spec, Path::new("s.yaml"), d.path(), &SweepOverrides::default()).unwrap();
        let names: Vec<&str> = runs.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(names, ["darl-authors-s-hopper-random-gen-v2-s1", "darl-authors-hopper-random-gen-v2-s1"]);
        for (r, (critics, hidden, c_min, c_max)) in runs.iter().zip([(5, 256, 25, 75), (10, 512, 50, 150)]) {
            let c = &r.config;
            assert_eq!((c.algo, c.seed), (crate::config::Algo::Darl, 1));
            assert_eq!(
                (c.critic.n_critics, c.critic.n_quantiles, c.critic.hidden.clone()),
                (critics, 25, vec![hidden; 3])
            );
            assert_eq!(
                (c.truncation.rule, c.truncation.c_min, c.truncation.c_max),
                (DropRule::LinearDistance, c_min, c_max)
            );
            assert_eq!(
                (c.critic.loss_norm, c.uncertainty.k, c.uncertainty.query),
                (LossNorm::All, 1, QueryPoint::Target)
            );
            assert_eq!(c.actor.policy_noise, 0.0);
        }
        assert_eq!((runs[0].config.label(), runs[1].config.label()), ("darl-authors-s", "darl-authors"));
    }

    /// A run whose resolved config equals a finished run of another sweep apart from its label
    /// is copied from there (relabelled, with a note naming the source); a run that differs in
    /// anything else, or whose source has not finished, is left to train.
    #[test]
    fn finished_runs_of_another_sweep_are_reused_only_when_the_config_matches() {
        let d = tempfile::tempdir().unwrap();
        let base = d.path().join("base.yaml");
        std::fs::write(&base, "algo: darl\ntask: x\ntruncation: {eta: 100.0}\ntrain: {steps: 10}\n").unwrap();
        let grid = |name: &str, axes: &str| -> (Layout, Vec<RunSpec>) {
            let y = format!(
                "name: {name}\ngroups:\n  - config: {}\n    algos: [darl]\n    tasks: [x]\n    seeds: [0, 1]\n{axes}",
                base.display()
            );
            let spec: SweepSpec = serde_yaml::from_str(&y).unwrap();
            let out = d.path().join(name);
            let runs = expand(&spec, Path::new("s.yaml"), &out, &SweepOverrides::default()).unwrap();
            let layout = Layout { out };
            layout.write_configs(&runs).unwrap();
            (layout, runs)
        };
        // The other sweep: seed 0 finished, seed 1 only started (no eval.json).
        let (src, src_runs) = grid("fig3", "");
        for r in &src_runs {
            let dir = src.run_dir(&r.name);
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(dir.join("config.yaml"), r.config.to_yaml()).unwrap();
            std::fs::write(dir.join("metrics.csv"), format!("step,critic_loss\n10,{}\n", r.config.seed)).unwrap();
        }
        let rec = crate::runs::EvalRecord { step: 10, return_mean: 5.0, score_mean: Some(1.5) };
        let summary = crate::runs::EvalSummary::from_evals(&src_runs[0].config, "ds", &[rec], 10, 1.0, 0);
        let s0 = src.run_dir(&src_runs[0].name);
        std::fs::write(s0.join("eval.json"), serde_json::to_string(&summary).unwrap()).unwrap();

        let (here, runs) = grid("fig4", "    axes: {truncation.eta: [100, 1000]}\n");
        let dirs = [src.out.clone(), d.path().join("absent")];
        let would: Vec<String> =
            reusable(&here, &runs, &dirs).unwrap().iter().map(|(r, _, _)| r.name.clone()).collect();
        let taken = reuse_finished(&here, &runs, &dirs).unwrap();
        // `reusable` (what `sweep status` shows) names exactly the runs that are then taken.
        assert_eq!(would, taken.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>());
        assert_eq!(taken, vec![("darl-eta100-x-s0".to_string(), s0.clone())]);
        let dst = here.run_dir("darl-eta100-x-s0");
        let e: crate::runs::EvalSummary =
            serde_json::from_str(&std::fs::read_to_string(dst.join("eval.json")).unwrap()).unwrap();
        assert_eq!((e.algo.as_str(), e.last10_score, e.steps), ("darl-eta100", Some(1.5), 10));
        assert_eq!(std::fs::read_to_string(dst.join("metrics.csv")).unwrap(), "step,critic_loss\n10,0\n");
        let cfg = Config::from_yaml(&std::fs::read_to_string(dst.join("config.yaml")).unwrap(), &dst).unwrap();
        assert_eq!(cfg.label.as_deref(), Some("darl-eta100"));
        let note = std::fs::read_to_string(dst.join(REUSED_FILE)).unwrap();
        assert!(note.contains(&s0.display().to_string()), "{note}");
        assert_eq!(status(&here, &runs[0]), RunStatus::Done);
        // η = 1000 differs in a real key; seed 1's source never finished: both still to train.
        for r in &runs[1..] {
            assert_eq!(status(&here, r), RunStatus::Pending, "{}", r.name);
        }
        // Rerunning takes nothing more.
        assert!(reuse_finished(&here, &runs, std::slice::from_ref(&src.out)).unwrap().is_empty());
        assert!(reusable(&here, &runs, std::slice::from_ref(&src.out)).unwrap().is_empty());
    }
}
