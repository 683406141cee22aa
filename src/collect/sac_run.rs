//! A resumable SAC run (`data/policies/<env>-sac-s<seed>/`): env interaction, replay buffer,
//! periodic evaluation with policy snapshots, checkpoints, the learning curve.
use std::path::PathBuf;
use std::time::Instant;

use super::{io_err, CollectError};

type Result<T, E = CollectError> = std::result::Result<T, E>;
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use tch::{Device, Tensor};

use super::rows::{deterministic_eval, sampled_eval, Behaviour, Rows, SacBehaviour, Uniform};
use super::CollectOptions;
use crate::agents::{Sac, SacBatch, SacConfig};
use crate::checkpoint;
use crate::env::make_vec;
use crate::scores;

/// One evaluation point of the SAC run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalPoint {
    pub step: u64,
    pub buffer_len: usize,
    /// With sampled actions (how the data are collected).
    pub return_mean: f64,
    pub score_mean: Option<f64>,
    /// With the mean action tanh(μ) (how SAC is usually reported).
    #[serde(default)]
    pub det_return_mean: f64,
    /// SAC's losses at the update of this step (absent before warm-up ends, and in runs
    /// checkpointed before they were kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub losses: Option<EvalLosses>,
}

/// [`crate::agents::SacStats`] as kept with an evaluation point.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct EvalLosses {
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub alpha: f64,
    pub entropy: f64,
}

/// `curve.csv`'s columns; `SAC_DIR/tb/` holds the same columns as TensorBoard scalars.
pub const CURVE_HEADER: &str = "env_step,grad_steps_at_eval,eval_return_sampled,eval_score_sampled,\
eval_return_mean_action,critic_loss,actor_loss,alpha,entropy";

/// One `curve.csv` line (no newline); absent values are empty fields.
fn curve_line(e: &EvalPoint, warmup: u64) -> String {
    let opt = |x: Option<f64>| x.map(|v| v.to_string()).unwrap_or_default();
    let l = e.losses;
    format!(
        "{},{},{},{},{},{},{},{},{}",
        e.step,
        e.step.saturating_sub(warmup),
        e.return_mean,
        opt(e.score_mean),
        e.det_return_mean,
        opt(l.map(|l| l.critic_loss)),
        opt(l.map(|l| l.actor_loss)),
        opt(l.map(|l| l.alpha)),
        opt(l.map(|l| l.entropy)),
    )
}

/// A fresh `SAC_DIR/tb/` holding the evaluations so far (those of the checkpoint a resumed run
/// starts from: points a killed process wrote after it are dropped).
fn open_tensorboard(
    dir: &std::path::Path,
    evals: &[EvalPoint],
    warmup: u64,
) -> Result<crate::tensorboard::EventWriter> {
    let tb_dir = dir.join("tb");
    let io = |e: std::io::Error| io_err(&tb_dir, e);
    match std::fs::remove_dir_all(&tb_dir) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(io(e)),
        _ => {}
    }
    let mut tb = crate::tensorboard::EventWriter::create(&tb_dir).map_err(io)?;
    for e in evals {
        crate::tensorboard::mirror_csv_line(&mut tb, CURVE_HEADER, &curve_line(e, warmup)).map_err(io)?;
    }
    Ok(tb)
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct SacRunState {
    step: u64,
    episodes: u64,
    grad_steps: u64,
    rng_seed: [u8; 32],
    rng_word_pos: String,
    /// The warm-up's uniform-action stream's word position (absent in runs checkpointed
    /// before it was kept: they were all past the warm-up).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    uniform_word_pos: Option<String>,
    evals: Vec<EvalPoint>,
    sac: SacConfig,
}

/// A resumable SAC run in `data/policies/<env>-sac-s<seed>/`.
pub struct SacRun {
    pub dir: PathBuf,
    pub sac: Sac,
    pub buffer: Rows,
    pub evals: Vec<EvalPoint>,
    step: u64,
    episodes: u64,
    grad_steps: u64,
    rng: ChaCha8Rng,
    /// The warm-up's uniform actions (seeded from the run's seed; kept across a resume).
    uniform_rng: ChaCha8Rng,
    obs_dim: usize,
    act_dim: usize,
    scale: f32,
    device: Device,
    /// `SAC_DIR/.lock`, held while the run is open: two processes never train one SAC run.
    _lock: std::fs::File,
}

/// The stream the warm-up's uniform actions come from.
fn uniform_stream(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ 0xA11)
}

fn rows_tensors(r: &Rows) -> Vec<(String, Tensor)> {
    let f = |v: &Vec<f32>| Tensor::from_slice(v);
    let b = |v: &Vec<bool>| Tensor::from_slice(&v.iter().map(|&x| x as u8).collect::<Vec<u8>>());
    vec![
        ("buf.obs".into(), f(&r.obs)),
        ("buf.next_obs".into(), f(&r.next_obs)),
        ("buf.actions".into(), f(&r.actions)),
        ("buf.rewards".into(), f(&r.rewards)),
        ("buf.terminals".into(), b(&r.terminals)),
        ("buf.timeouts".into(), b(&r.timeouts)),
        ("buf.qpos".into(), f(&r.qpos)),
        ("buf.qvel".into(), f(&r.qvel)),
        ("buf.log_probs".into(), f(&r.log_probs)),
        ("buf.dims".into(), Tensor::from_slice(&[r.obs_dim as i64, r.act_dim as i64, r.nq as i64, r.nv as i64])),
    ]
}

fn rows_from(t: &std::collections::BTreeMap<String, Tensor>) -> Result<Rows> {
    let bad = |k: &str, e: String| CollectError::Refused(format!("SAC checkpoint: {k}: {e}"));
    let g = |k: &str| t.get(k).ok_or_else(|| bad(k, "missing".into()));
    let f = |k: &str| -> Result<Vec<f32>> { Vec::<f32>::try_from(g(k)?).map_err(|e| bad(k, e.to_string())) };
    let b = |k: &str| -> Result<Vec<bool>> {
        Ok(Vec::<u8>::try_from(g(k)?).map_err(|e| bad(k, e.to_string()))?.into_iter().map(|x| x != 0).collect())
    };
    let dims = Vec::<i64>::try_from(g("buf.dims")?).map_err(|e| bad("buf.dims", e.to_string()))?;
    Ok(Rows {
        obs_dim: dims[0] as usize,
        act_dim: dims[1] as usize,
        nq: dims[2] as usize,
        nv: dims[3] as usize,
        obs: f("buf.obs")?,
        next_obs: f("buf.next_obs")?,
        actions: f("buf.actions")?,
        rewards: f("buf.rewards")?,
        terminals: b("buf.terminals")?,
        timeouts: b("buf.timeouts")?,
        qpos: f("buf.qpos")?,
        qvel: f("buf.qvel")?,
        log_probs: f("buf.log_probs")?,
    })
}

impl SacRun {
    pub fn open(
        dir: PathBuf,
        obs_dim: usize,
        act_dim: usize,
        scale: f32,
        cfg: &SacConfig,
        seed: u64,
        device: Device,
    ) -> Result<Self> {
        crate::fsx::create_dir_all(&dir)?;
        let lock = crate::fsx::try_lock(&dir.join(".lock"))?.ok_or_else(|| {
            CollectError::Refused(format!(
                "SAC run {} is open in another process (its .lock is held): wait for that collect to \
                 end, or stop it, before starting another on the same run",
                dir.display()
            ))
        })?;
        tch::manual_seed(seed as i64);
        let mut sac = Sac::new(obs_dim as i64, act_dim as i64, cfg, device);
        let ck = dir.join("checkpoint");
        if ck.join("state.json").exists() {
            let state = ck.join("state.json");
            let st: SacRunState = serde_json::from_str(&crate::fsx::read_to_string(&state)?)
                .map_err(|e| io_err(&state, format!("not a SAC run state: {e}")))?;
            // A run continues only under the settings it was started with (it would otherwise
            // mix two configurations and record only the second).
            let to_value = |v: &SacConfig| serde_json::to_value(v).map_err(|e| io_err(&state, e));
            let (was, now) = (to_value(&st.sac)?, to_value(cfg)?);
            let diff: Vec<String> = match (&was, &now) {
                (serde_json::Value::Object(a), serde_json::Value::Object(b)) => {
                    // The buffer grows with the env-step budget (--steps), which may be raised.
                    a.iter()
                        .filter(|(k, v)| k.as_str() != "buffer_size" && b.get(*k) != Some(*v))
                        .map(|(k, v)| format!("{k} {v} (asked: {})", b.get(k).cloned().unwrap_or_default()))
                        .collect()
                }
                _ => vec![],
            };
            if !diff.is_empty() {
                return Err(CollectError::Refused(format!(
                    "{}: this SAC run was started with other settings: {}; continue it with those, or remove the directory to start it over (or use another --seed / --data-dir)",
                    dir.display(),
                    diff.join(", ")
                )));
            }
            let t: std::collections::BTreeMap<String, Tensor> = Tensor::load_multi(ck.join("model.pt"))
                .map_err(|e| io_err(&ck.join("model.pt"), e))?
                .into_iter()
                .collect();
            sac.load_state(&t).map_err(|e| io_err(&ck.join("model.pt"), e))?;
            // The episode in flight when the run stopped stays open: `run` replays it.
            let buffer = rows_from(&t)?;
            let mut rng = ChaCha8Rng::from_seed(st.rng_seed);
            rng.set_word_pos(st.rng_word_pos.parse().unwrap_or(0));
            let mut uniform_rng = uniform_stream(seed);
            if let Some(p) = st.uniform_word_pos.as_deref().and_then(|p| p.parse().ok()) {
                uniform_rng.set_word_pos(p);
            }
            eprintln!("darl collect: resuming SAC run {} at env step {}", dir.display(), st.step);
            return Ok(SacRun {
                dir,
                sac,
                buffer,
                evals: st.evals,
                step: st.step,
                episodes: st.episodes,
                grad_steps: st.grad_steps,
                rng,
                uniform_rng,
                obs_dim,
                act_dim,
                scale,
                device,
                _lock: lock,
            });
        }
        Ok(SacRun {
            dir,
            sac,
            buffer: Rows::new(obs_dim, act_dim),
            evals: Vec::new(),
            step: 0,
            episodes: 0,
            grad_steps: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            uniform_rng: uniform_stream(seed),
            obs_dim,
            act_dim,
            scale,
            device,
            _lock: lock,
        })
    }

    pub fn step(&self) -> u64 {
        self.step
    }

    fn save(&self) -> Result<()> {
        let tmp = self.dir.join("checkpoint.tmp");
        let fin = self.dir.join("checkpoint");
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(|e| io_err(&tmp, format!("cannot remove: {e}")))?;
        }
        crate::fsx::create_dir_all(&tmp)?;
        let mut tensors = self.sac.state();
        tensors.extend(rows_tensors(&self.buffer));
        let model = tmp.join("model.pt");
        checkpoint::write_synced(&model, &checkpoint::tensors_to_bytes(&tensors, &model)?)?;
        let st = SacRunState {
            step: self.step,
            episodes: self.episodes,
            grad_steps: self.grad_steps,
            rng_seed: self.rng.get_seed(),
            rng_word_pos: self.rng.get_word_pos().to_string(),
            uniform_word_pos: Some(self.uniform_rng.get_word_pos().to_string()),
            evals: self.evals.clone(),
            sac: self.sac.cfg.clone(),
        };
        let json = serde_json::to_string_pretty(&st).map_err(|e| io_err(&tmp.join("state.json"), e))?;
        checkpoint::write_synced(&tmp.join("state.json"), json.as_bytes())?;
        if fin.exists() {
            std::fs::remove_dir_all(&fin).map_err(|e| io_err(&fin, format!("cannot remove: {e}")))?;
        }
        std::fs::rename(&tmp, &fin).map_err(|e| io_err(&tmp, format!("cannot rename to {}: {e}", fin.display())))?;
        Ok(())
    }

    pub fn snapshot_path(&self, step: u64) -> PathBuf {
        self.dir.join("snapshots").join(format!("actor-{step:08}.pt"))
    }

    /// Loads an evaluated snapshot's actor.
    pub fn snapshot_actor(&self, step: u64, cfg: &SacConfig) -> Result<crate::agents::GaussianActor> {
        let a = crate::agents::GaussianActor::new(self.obs_dim as i64, self.act_dim as i64, cfg, self.device);
        let t: std::collections::BTreeMap<String, Tensor> = Tensor::load_multi(self.snapshot_path(step))
            .map_err(|e| io_err(&self.snapshot_path(step), e))?
            .into_iter()
            .collect();
        crate::nets::load_named(&a.vs, "actor", &t).map_err(|e| io_err(&self.snapshot_path(step), e))?;
        Ok(a)
    }

    /// Trains until `stop(evals)` says so or `budget` env steps are done.
    pub fn run(&mut self, o: &CollectOptions, budget: u64, stop: &dyn Fn(&[EvalPoint]) -> bool) -> Result<()> {
        if stop(&self.evals) || self.step >= budget {
            return Ok(());
        }
        crate::fsx::create_dir_all(&self.dir.join("snapshots"))?;
        let mut env = make_vec(&o.task, 1)?;
        let mut eval_env = make_vec(&o.task, o.eval_episodes.clamp(1, 10))?;
        let spec = env.spec().clone();
        let (od, ad) = (self.obs_dim, self.act_dim);
        let mut obs = self.reopen_episode(env.as_mut(), o.seed)?;
        let pb = if o.progress { ProgressBar::new(budget) } else { ProgressBar::hidden() };
        pb.set_style(
            ProgressStyle::with_template("SAC {prefix} [{bar:25}] {pos}/{len} env steps, ETA {eta} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        pb.set_prefix(o.task.env_id.clone());
        pb.set_position(self.step);
        let t0 = Instant::now();
        let (step0, grad0) = (self.step, self.grad_steps);
        let mut uniform =
            Uniform { low: spec.act_low.clone(), high: spec.act_high.clone(), rng: self.uniform_rng.clone() };
        let cfg = self.sac.cfg.clone();
        let mut tb = open_tensorboard(&self.dir, &self.evals, cfg.warmup_steps as u64)?;
        let mut last_losses = None;
        let mut last_msg = String::new();
        let mut last_stats = String::new();
        while self.step < budget {
            let st = env.states()?;
            let (mut a, lp) = if (self.step as usize) < cfg.warmup_steps {
                let r = uniform.act(&obs, 1);
                self.uniform_rng = uniform.rng.clone();
                r
            } else {
                let mut beh = SacBehaviour {
                    actor: &self.sac.actor,
                    rng: self.rng.clone(),
                    act_dim: ad,
                    obs_dim: od,
                    scale: self.scale,
                    device: self.device,
                };
                let r = beh.act(&obs, 1);
                self.rng = beh.rng;
                r
            };
            spec.clip_actions(&mut a);
            let s = env.step(&a, &[true])?;
            let (qp, qv) = match &st {
                Some(st) => (st.qpos.clone(), st.qvel.clone()),
                None => (vec![], vec![]),
            };
            self.buffer.push(
                &obs,
                &a,
                s.rewards[0],
                &s.obs,
                s.terminated[0],
                s.truncated[0] && !s.terminated[0],
                &qp,
                &qv,
                lp[0],
            );
            obs = s.obs.clone();
            self.step += 1;
            if s.terminated[0] || s.truncated[0] {
                self.episodes += 1;
                obs = env.reset_one(0, o.seed.wrapping_mul(1_000_003) + self.episodes)?;
            }
            if self.step as usize >= cfg.warmup_steps {
                let b = self.sample_batch(cfg.batch_size);
                // Loss/temperature statistics are read (a host sync) only on evaluation steps.
                let is_eval = self.step.is_multiple_of(o.eval_every) || self.step == budget;
                if let Some(st) = self.sac.update(&b, is_eval) {
                    last_losses = Some(EvalLosses {
                        critic_loss: st.critic_loss,
                        actor_loss: st.actor_loss,
                        alpha: st.alpha,
                        entropy: st.entropy,
                    });
                    last_stats =
                        format!(" | α {:.3} entropy {:.2} critic loss {:.3}", st.alpha, st.entropy, st.critic_loss);
                }
                self.grad_steps += 1;
            }
            if self.step.is_multiple_of(o.eval_every) || self.step == budget {
                let mut beh = SacBehaviour {
                    actor: &self.sac.actor,
                    rng: ChaCha8Rng::seed_from_u64(o.seed + self.step),
                    act_dim: ad,
                    obs_dim: od,
                    scale: self.scale,
                    device: self.device,
                };
                let r = sampled_eval(eval_env.as_mut(), &mut beh, o.eval_episodes, o.seed + 100 + self.step)?;
                let s = scores::summarize(&r, o.task.family);
                let det = deterministic_eval(
                    eval_env.as_mut(),
                    &self.sac.actor,
                    self.scale,
                    o.eval_episodes,
                    o.seed + 100 + self.step,
                    self.device,
                )?;
                let det_mean = scores::mean_std(&det).0;
                self.evals.push(EvalPoint {
                    step: self.step,
                    buffer_len: self.buffer.len(),
                    return_mean: s.return_mean,
                    score_mean: s.score_mean,
                    det_return_mean: det_mean,
                    losses: last_losses.take(),
                });
                let line = curve_line(&self.evals[self.evals.len() - 1], cfg.warmup_steps as u64);
                crate::tensorboard::mirror_csv_line(&mut tb, CURVE_HEADER, &line).map_err(|e| io_err(&self.dir, e))?;
                let snap = self.snapshot_path(self.step);
                let actor = crate::nets::named(&self.sac.actor.vs, "actor");
                checkpoint::write_atomic(&snap, &checkpoint::tensors_to_bytes(&actor, &snap)?)?;
                let dt = t0.elapsed().as_secs_f64().max(1e-9);
                last_msg = format!(
                    "{:.0} env/s {:.0} grad/s | eval return {:.0}{} (mean action: {:.0}){last_stats}",
                    (self.step - step0) as f64 / dt,
                    (self.grad_steps - grad0) as f64 / dt,
                    s.return_mean,
                    s.score_mean.map(|x| format!(" score {x:.1}")).unwrap_or_default(),
                    det_mean
                );
                pb.set_message(last_msg.clone());
                if !o.progress {
                    eprintln!("SAC {} step {}: {last_msg}", o.task.env_id, self.step);
                }
                if stop(&self.evals) {
                    break;
                }
            }
            if self.step.is_multiple_of(o.checkpoint_every) {
                self.save()?;
            }
            pb.set_position(self.step);
        }
        self.save()?;
        let mut curve = format!("{CURVE_HEADER}\n");
        for e in &self.evals {
            curve.push_str(&curve_line(e, self.sac.cfg.warmup_steps as u64));
            curve.push('\n');
        }
        checkpoint::write_atomic(&self.dir.join("curve.csv"), curve.as_bytes())?;
        pb.finish_and_clear();
        eprintln!("SAC {}: stopped at env step {} ({last_msg})", o.task.env_id, self.step);
        Ok(())
    }

    /// The observation the run acts on next. A run stopped mid-episode (a budget, the medium
    /// stop, a kill after a checkpoint) left that episode's rows in the buffer: the env is reset
    /// with the episode's seed and stepped through the same actions, which puts the simulator
    /// where the uninterrupted run had it, so a resumed run goes on exactly as if it had never
    /// stopped. Every replayed row is checked against the buffer, bit for bit; where the replay
    /// does not reproduce them, the episode is cut instead (a timeout on its last row, as
    /// resumes did before) and a warning says so.
    fn reopen_episode(&mut self, env: &mut dyn crate::env::VecEnv, seed: u64) -> Result<Vec<f32>> {
        let episode_seed = seed.wrapping_mul(1_000_003) + self.episodes;
        let first = env.reset_one(0, episode_seed)?;
        let b = &self.buffer;
        let n = b.len();
        let start = (0..n).rev().find(|&i| b.terminals[i] || b.timeouts[i]).map_or(0, |i| i + 1);
        let (od, ad) = (self.obs_dim, self.act_dim);
        let mut obs = first;
        for i in start..n {
            let same_obs = obs.as_slice() == &b.obs[i * od..(i + 1) * od];
            let s = if same_obs { Some(env.step(&b.actions[i * ad..(i + 1) * ad], &[true])?) } else { None };
            let reproduced = s.as_ref().is_some_and(|s| {
                s.obs.as_slice() == &b.next_obs[i * od..(i + 1) * od]
                    && s.rewards[0] as f32 == b.rewards[i]
                    && !s.terminated[0]
                    && !s.truncated[0]
            });
            if !reproduced {
                eprintln!(
                    "darl collect: warning: replaying the episode in flight at env step {} did not reproduce \
                     buffer row {i} (of rows {start}..{n}); the episode is cut at its last buffered row (a timeout) \
                     and the run goes on from a new one, so it is no longer the uninterrupted run",
                    self.step
                );
                if let Some(to) = self.buffer.timeouts.last_mut() {
                    *to = true;
                }
                return Ok(env.reset_one(0, episode_seed)?);
            }
            obs = s.map(|s| s.obs).unwrap_or_default();
        }
        Ok(obs)
    }

    fn sample_batch(&mut self, batch: i64) -> SacBatch {
        let (od, ad, n) = (self.obs_dim, self.act_dim, self.buffer.len());
        let b = batch as usize;
        let mut obs = Vec::with_capacity(b * od);
        let mut next = Vec::with_capacity(b * od);
        let mut act = Vec::with_capacity(b * ad);
        let mut rew = Vec::with_capacity(b);
        let mut term = Vec::with_capacity(b);
        for _ in 0..b {
            let i = self.rng.random_range(0..n);
            obs.extend_from_slice(&self.buffer.obs[i * od..(i + 1) * od]);
            next.extend_from_slice(&self.buffer.next_obs[i * od..(i + 1) * od]);
            // SAC acts in [−1, 1]; the buffer holds env actions.
            act.extend(self.buffer.actions[i * ad..(i + 1) * ad].iter().map(|a| a / self.scale));
            rew.push(self.buffer.rewards[i]);
            term.push(if self.buffer.terminals[i] { 1.0f32 } else { 0.0 });
        }
        let eps: Vec<f32> = (0..2 * b * ad).map(|_| self.rng.sample(StandardNormal)).collect();
        let d = self.device;
        SacBatch {
            obs: crate::data::tensor2(&obs, b, od, d),
            actions: crate::data::tensor2(&act, b, ad, d),
            reward: Tensor::from_slice(&rew).to_device(d),
            next_obs: crate::data::tensor2(&next, b, od, d),
            terminal: Tensor::from_slice(&term).to_device(d),
            eps_next: crate::data::tensor2(&eps[..b * ad], b, ad, d),
            eps: crate::data::tensor2(&eps[b * ad..], b, ad, d),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A SAC run directory is open in one place at a time: a second open (here, in the same
    /// process, which flock treats like another process) is refused naming the lock, and the
    /// run opens again once the first is dropped.
    #[test]
    fn a_sac_run_is_open_in_one_place_at_a_time() {
        let dir = tempfile::tempdir().unwrap();
        let run_dir = dir.path().join("pm-sac-s0");
        let cfg = SacConfig::default();
        let open = || SacRun::open(run_dir.clone(), 3, 2, 1.0, &cfg, 0, Device::Cpu);
        let first = open().unwrap();
        match open() {
            Err(CollectError::Refused(m)) => {
                assert!(m.contains("open in another process") && m.contains(".lock"), "{m}")
            }
            Err(e) => panic!("unexpected error: {e}"),
            Ok(_) => panic!("a second open of one SAC run was allowed"),
        }
        drop(first);
        assert!(open().is_ok());
    }
}
