//! Conservative Q-learning (Kumar, Zhou, Tucker & Levine, NeurIPS 2020), CQL(H) on SAC as its
//! MuJoCo experiments run it (CORL's `cql.py`, after young-geng/CQL, read for the order of the
//! steps and the sampled-action details). One update:
//!
//! 1. the actor's sample a ~ π(·|s) and log π (tanh-Gaussian, reparameterised);
//! 2. the entropy temperature's loss −mean(log α·(log π + H̄)), H̄ = −|A| (auto-tuning);
//! 3. the actor's loss mean(α·log π − min(Q_1, Q_2)(s, a)), α before its step;
//! 4. the critic's loss Σ_c [mean (Q_c(s, a) − y)² + α_cql·(T·logsumexp(Q_c(s, â)/T − log p(â))
//!    − Q_c(s, a))], y = r + γ(1 − d)·min(Q'_1, Q'_2)(s', a'), a' ~ π(·|s'), and â: n uniform
//!    actions (log p = log (1/(2·max_a))^|A|), n from π(·|s) and n from π(·|s') (log p = log π),
//!    all evaluated at s, with importance sampling; without it, the data action's Q joins the
//!    logsumexp and no density is subtracted;
//! 5. steps in CORL's order: α, actor, critics (every loss formed with the weights before any
//!    step), then Q' ← Polyak(Q).
//!
//! Lagrange variant (`cql.lagrange`): α′ = clip(exp(log α′), 0, 10⁶) multiplies the term, less
//! `target_action_gap`, and log α′ ascends it.
//!
//! Randomness comes with the minibatch (so a run is a function of its seed and resumes
//! exactly): [`Config::noise_width`] standard normals per row, laid out as ε(s) `[A]`, ε(s') `[A]`,
//! ε for the n actions at s `[n·A]`, at s' `[n·A]`, and z of the n uniform actions `[n·A]`
//! (u = erf(z/√2), uniform on (−1, 1)).
use std::collections::BTreeMap;

use tch::nn::{self, Init};
use tch::{Device, Kind, Tensor};

use super::losses::{cql_penalty, twin_mse_loss};
use super::sac::tanh_gaussian;
use super::{collect_state, with_policy, Actor, Agent, Batch, TwinCritics, UpdateStats};
use crate::config::{Config, CqlConfig};
use crate::nets::{self, load_named, Adam, Ensemble, PackedMlp, StateError};

/// Layouts: the actor's output `[B, 2·A]` (mean, then raw log σ), critic outputs `[B, 2, 1]`
/// (critic c at column c); sampled actions `[B·n, A]` with state i's j-th sample at row i·n + j.
pub struct Cql {
    cfg: Config,
    cql: CqlConfig,
    act_dim: i64,
    max_action: f64,
    actor_vs: nn::VarStore,
    actor: PackedMlp,
    actor_opt: Adam,
    critics: TwinCritics,
    /// log α (entropy) and log α′ (Lagrange), each `[1]`, in one store apiece.
    alpha_vs: nn::VarStore,
    log_alpha: Tensor,
    alpha_opt: Adam,
    prime_vs: nn::VarStore,
    log_alpha_prime: Tensor,
    prime_opt: Adam,
}

/// Orthogonal init of each of the `[n, in, out]` ensemble layers as CORL's Q networks are
/// initialised (each critic's `[out, in]` weight orthogonal, gain √2, 0.01 for the last layer;
/// biases 0).
fn orthogonal_critics(vs: &nn::VarStore, n: i64) {
    let vars = vs.variables();
    let layers = (0..).take_while(|i| vars.contains_key(&format!("critic.w{i}"))).count();
    tch::no_grad(|| {
        for i in 0..layers {
            let (w, mut b) =
                (vars[&format!("critic.w{i}")].shallow_clone(), vars[&format!("critic.b{i}")].shallow_clone());
            let (_, fan_in, fan_out) = w.size3().expect("[n, in, out]");
            let gain = if i + 1 == layers { 1e-2 } else { std::f64::consts::SQRT_2 };
            for c in 0..n {
                let q = nn::init::init(Init::Orthogonal { gain }, &[fan_out, fan_in], w.device());
                w.get(c).copy_(&q.tr());
            }
            let _ = b.zero_();
        }
    });
}

impl Cql {
    pub fn new(cfg: &Config, obs_dim: i64, act_dim: i64, max_action: f64, device: Device) -> Self {
        let cql = cfg.cql();
        let (a, c) = (&cfg.actor, &cfg.critic);
        let kind = nets::matmul_kind(cfg.train.precision);
        let actor_vs = nn::VarStore::new(device);
        let mut actor = PackedMlp::new(actor_vs.root() / "actor", 1, obs_dim, &a.hidden, 2 * act_dim);
        // CORL's policy: PyTorch's default init but the last layer, Xavier-uniform at gain 0.01, bias 0.
        tch::no_grad(|| {
            let vars = actor_vs.variables();
            let last = a.hidden.len();
            let mut w = vars[&format!("actor.l{last}.weight")].shallow_clone(); // [1, 2A, in]
            let (fan_out, fan_in) = (w.size()[1], w.size()[2]);
            let bound = 1e-2 * (6.0 / (fan_in + fan_out) as f64).sqrt();
            let _ = w.uniform_(-bound, bound);
            let _ = vars[&format!("actor.l{last}.bias")].shallow_clone().zero_();
        });
        actor.matmul = kind;
        let actor_opt = Adam::new(&actor_vs, a.lr);
        let orthogonal = cql.orthogonal_init;
        let critics = TwinCritics::new(obs_dim + act_dim, &c.hidden, c.lr, kind, device, |vs| {
            if orthogonal {
                orthogonal_critics(vs, 2);
            }
        });
        let alpha_vs = nn::VarStore::new(device);
        let log_alpha = alpha_vs.root().var("log_alpha", &[1], Init::Const(0.0));
        let alpha_opt = Adam::new(&alpha_vs, a.lr);
        let prime_vs = nn::VarStore::new(device);
        let log_alpha_prime = prime_vs.root().var("log_alpha_prime", &[1], Init::Const(1.0));
        let prime_opt = Adam::new(&prime_vs, cql.alpha_prime_lr);
        Cql {
            cfg: cfg.clone(),
            cql,
            act_dim,
            max_action,
            actor_vs,
            actor,
            actor_opt,
            critics,
            alpha_vs,
            log_alpha,
            alpha_opt,
            prime_vs,
            log_alpha_prime,
            prime_opt,
        }
    }

    /// (mean, log σ) of π(·|s), each `[rows, A]`: log σ = multiplier·raw + offset, clamped to
    /// [−20, 2].
    fn dist(&self, obs: &Tensor) -> (Tensor, Tensor) {
        let out = self.actor.forward(&obs.unsqueeze(0)).squeeze_dim(0);
        let mean = out.narrow(1, 0, self.act_dim);
        let raw = out.narrow(1, self.act_dim, self.act_dim);
        let log_std = (raw * self.cql.log_std_multiplier + self.cql.log_std_offset).clamp(-20.0, 2.0);
        (mean, log_std)
    }

    /// A reparameterised sample max_a·tanh(μ + σ·ε) and its log π `[rows]` (the tanh-Gaussian
    /// density, without the max_a Jacobian, as CORL's).
    fn sample(&self, obs: &Tensor, eps: &Tensor) -> (Tensor, Tensor) {
        let (mean, log_std) = self.dist(obs);
        let (a, logp) = tanh_gaussian(&mean, &log_std, eps);
        (a * self.max_action, logp)
    }

    /// min(Q_1, Q_2) `[rows]` of a critic ensemble at (s, a).
    fn min_q(net: &Ensemble, obs: &Tensor, act: &Tensor) -> Tensor {
        let q = net.forward_members(&Tensor::cat(&[obs, act], 1), 1);
        q.squeeze_dim(-1).min_dim(1, false).0
    }
}

impl Agent for Cql {
    fn update(&mut self, batch: &Batch, _step: u64, log: bool) -> Option<Vec<UpdateStats>> {
        let (c, q) = (&self.cfg.critic, &self.cql);
        let (b, ad, n) = (batch.obs.size()[0], self.act_dim, q.n_actions);
        let noise = &batch.noise;
        assert_eq!(noise.size()[1], self.cfg.noise_width(ad), "cql needs (2 + 3n)·|A| noise columns per row");
        let eps = |from: i64, width: i64| noise.narrow(1, from, width).reshape([-1, ad]);
        // --- 1–3. The actor's sample, the temperature's and the actor's losses ---
        let (new_a, log_pi) = self.sample(&batch.obs, &eps(0, ad));
        let alpha_loss = -(&self.log_alpha * (log_pi.detach() - ad as f64)).mean(Kind::Float);
        let alpha = if q.auto_entropy {
            self.log_alpha.exp().detach() * q.alpha_multiplier
        } else {
            Tensor::from_slice(&[q.alpha_multiplier as f32]).to_device(batch.obs.device())
        };
        self.critics.vs.freeze();
        let actor_loss = (&alpha * &log_pi - Self::min_q(&self.critics.net, &batch.obs, &new_a)).mean(Kind::Float);
        self.critics.vs.unfreeze();
        // --- The critic's sampled actions, from the actor before its step (no gradient) ---
        let rep = |t: &Tensor| t.repeat_interleave_self_int(n, Some(0), None); // [B·n, …]
        let (obs_n, next_n) = (rep(&batch.obs), rep(&batch.next_obs));
        let (y, cur, nxt, rand) = tch::no_grad(|| {
            let (next_a, next_logp) = self.sample(&batch.next_obs, &eps(ad, ad));
            let mut tq = Self::min_q(&self.critics.target, &batch.next_obs, &next_a);
            if q.backup_entropy {
                tq -= &alpha * &next_logp;
            }
            let y = &batch.reward + (batch.terminal.neg() + 1.0) * tq * c.gamma;
            let cur = self.sample(&obs_n, &eps(2 * ad, n * ad));
            let nxt = self.sample(&next_n, &eps(2 * ad + n * ad, n * ad));
            let rand = (eps(2 * ad + 2 * n * ad, n * ad) * std::f64::consts::FRAC_1_SQRT_2).erf() * self.max_action;
            (y, cur, nxt, rand)
        });
        // --- Steps 5a–b: α, then the actor ---
        if q.auto_entropy {
            self.alpha_opt.backward_step(&alpha_loss);
        }
        self.actor_opt.backward_step(&actor_loss);
        // --- 4. The critic's loss: TD error plus the conservative term, per critic ---
        let q_data = self.critics.net.forward_members(&Tensor::cat(&[&batch.obs, &batch.actions], 1), 1); // [B, 2, 1]
        let td = twin_mse_loss(&q_data, &y, 1); // [1]: Σ_c mean (Q_c − y)²
        let q_at = |act: &Tensor| self.critics.net.forward_members(&Tensor::cat(&[&obs_n, act], 1), 1).view([b, n, 2]);
        let (q_rand, q_cur, q_nxt) = (q_at(&rand), q_at(&cur.0), q_at(&nxt.0));
        let q_data = q_data.view([b, 2]);
        let ood = if q.importance_sample {
            let log_uniform = ad as f64 * (0.5 / self.max_action).ln();
            let logp = |t: &Tensor| t.view([b, n, 1]);
            Tensor::cat(&[q_rand - log_uniform, q_nxt - logp(&nxt.1), q_cur - logp(&cur.1)], 1)
        } else {
            Tensor::cat(&[q_rand, q_data.unsqueeze(1), q_nxt, q_cur], 1)
        }; // [B, k, 2]
        let gaps: Vec<Tensor> =
            (0..2).map(|i| cql_penalty(&ood.select(2, i), &q_data.select(1, i), q.temperature)).collect();
        let gap = Tensor::stack(&gaps, 0); // [2]
        let weight = if q.lagrange {
            let prime = self.log_alpha_prime.exp().clamp(0.0, 1e6);
            let prime_loss = -(&prime * q.alpha * (gap.detach() - q.target_action_gap)).sum(Kind::Float) * 0.5;
            let w = prime.detach() * q.alpha;
            self.prime_opt.backward_step(&prime_loss);
            w
        } else {
            Tensor::from_slice(&[q.alpha as f32]).to_device(batch.obs.device())
        };
        let shift = if q.lagrange { q.target_action_gap } else { 0.0 };
        let conservative = (&weight * (&gap - shift)).sum(Kind::Float);
        let critic_loss = td.sum(Kind::Float) + &conservative;
        self.critics.opt.backward_step(&critic_loss);
        self.critics.update_target(c.tau);
        log.then(|| {
            vec![UpdateStats {
                critic_loss: critic_loss.double_value(&[]),
                actor_loss: actor_loss.double_value(&[]),
                q_mean: q_data.mean(Kind::Float).double_value(&[]),
                ..UpdateStats::nan()
            }]
        })
    }

    /// The deterministic policy max_a·tanh(μ(s)): the mean head of the actor's last layer.
    fn actor(&self, _member: usize) -> Actor {
        let hidden = &self.cfg.actor.hidden;
        let obs_dim = self.actor_vs.variables()["actor.l0.weight"].size()[2];
        let single = Actor::new(obs_dim, self.act_dim, hidden, self.max_action, self.actor_vs.device());
        let last = hidden.len();
        let named: BTreeMap<String, Tensor> = self
            .actor
            .member_layout()
            .into_iter()
            .map(|(k, t, slot)| {
                let mut t = slot.get(&t, 0);
                if k.starts_with(&format!("l{last}.")) {
                    t = t.narrow(0, 0, self.act_dim).copy(); // the mean rows
                }
                (format!("actor.actor.{k}"), t)
            })
            .collect();
        load_named(&single.vs, "actor", &named).expect("the mean head has a single actor's layout");
        single
    }

    fn state(&self, _member: usize) -> Vec<(String, Tensor)> {
        let state = collect_state(
            &[
                ("actor", &self.actor_vs),
                self.critics.stores()[0],
                self.critics.stores()[1],
                ("alpha", &self.alpha_vs),
                ("alpha_prime", &self.prime_vs),
            ],
            &[
                ("actor_opt", &self.actor_opt),
                ("critic_opt", &self.critics.opt),
                ("alpha_opt", &self.alpha_opt),
                ("alpha_prime_opt", &self.prime_opt),
            ],
        );
        with_policy(state, &self.actor(0))
    }

    fn load_state(&mut self, _member: usize, t: &BTreeMap<String, Tensor>) -> Result<(), StateError> {
        for (p, vs) in [("actor", &self.actor_vs), ("alpha", &self.alpha_vs), ("alpha_prime", &self.prime_vs)] {
            load_named(vs, p, t)?;
        }
        self.critics.load(t)?;
        self.actor_opt.load_state("actor_opt", t)?;
        self.alpha_opt.load_state("alpha_opt", t)?;
        self.prime_opt.load_state("alpha_prime_opt", t)
    }
}

#[cfg(test)]
mod pytorch {
    use super::*;
    use crate::agents::golden::{
        assert_updates_match, peer_input, random_batch, run_peer, updates_differ, weights, with_setting,
    };

    fn settings(cfg: &Config) -> Vec<(&'static str, f64)> {
        let q = cfg.cql();
        let flag = |b: bool| b as i64 as f64;
        vec![
            ("actor_lr", cfg.actor.lr),
            ("critic_lr", cfg.critic.lr),
            ("alpha_prime_lr", q.alpha_prime_lr),
            ("n_actions", q.n_actions as f64),
            ("temperature", q.temperature),
            ("importance_sample", flag(q.importance_sample)),
            ("lagrange", flag(q.lagrange)),
            ("target_action_gap", q.target_action_gap),
            ("alpha", q.alpha),
            ("auto_entropy", flag(q.auto_entropy)),
            ("alpha_multiplier", q.alpha_multiplier),
            ("backup_entropy", flag(q.backup_entropy)),
            ("log_std_multiplier", q.log_std_multiplier),
            ("log_std_offset", q.log_std_offset),
            ("gamma", cfg.critic.gamma),
            ("tau", cfg.critic.tau),
            ("max_action", 1.0),
        ]
    }

    /// Four CQL updates under `cql_yaml` against the peer (`bench/peer_offline.py --check-cql`,
    /// written from the CQL paper with torch.distributions' tanh-Gaussian); then the peer with
    /// each of `perturb` changed must disagree. `still`: tensors that must not move here.
    fn check(cql_yaml: &str, perturb: &[(&str, f64)], still: &[&str]) {
        let yaml = format!(
            "algo: cql\ntask: hopper-medium-v2\nseed: 0\ntrain: {{steps: 8, batch_size: 32}}\n\
             actor: {{hidden: [16, 16], lr: 3.0e-4}}\ncritic: {{n_critics: 2, n_quantiles: 1, hidden: [16, 16]}}\n\
             cql: {cql_yaml}\n"
        );
        let cfg = Config::from_yaml(&yaml, std::path::Path::new("t.yaml")).unwrap();
        let cpu = (Kind::Float, Device::Cpu);
        let (m, od, ad, b) = (400i64, 5i64, 2i64, 32i64);
        let (s, a) = (Tensor::randn([m, od], cpu), (Tensor::rand([m, ad], cpu) * 1.8 - 0.9));
        let mut agent = Cql::new(&cfg, od, ad, 1.0, Device::Cpu);
        let start = weights(&agent);
        let mut batches = Vec::new();
        for step in 1..=4u64 {
            let mut batch = random_batch(&s, &a, b);
            batch.noise = Tensor::randn([b, cfg.noise_width(ad)], cpu);
            agent.update(&batch, step, false);
            batches.push(batch);
        }
        let npz = peer_input(&start, &settings(&cfg), &batches);
        let mut end = weights(&agent);
        let mut peer = run_peer("peer_offline.py", "--check-cql", &npz);
        for k in still {
            assert!(end[*k].equal(&start[*k]), "{k} moved");
            end.remove(*k);
            peer.remove(*k);
        }
        assert_updates_match(&start, &end, &peer);
        for (key, value) in perturb {
            let mut other = run_peer("peer_offline.py", "--check-cql", &with_setting(&npz, key, *value));
            for k in still {
                other.remove(*k);
            }
            assert!(updates_differ(&start, &end, &other), "the check is blind to {key}");
        }
    }

    /// CQL(H) as CORL's MuJoCo configs run it: importance-sampled logsumexp, α = 10 fixed,
    /// automatic entropy tuning (α′ is not used and stays put).
    #[test]
    fn cql_updates_equal_pytorch() {
        check(
            "{n_actions: 3}",
            &[("alpha", 9.0), ("temperature", 0.8), ("importance_sample", 0.0), ("log_std_offset", -0.9)],
            &["alpha_prime.log_alpha_prime"],
        );
    }

    /// The Lagrange variant, without importance sampling, with the entropy in the backup. (The
    /// gap is perturbed across the sign of log α′'s gradient: Adam's first steps move by ±lr.)
    #[test]
    fn cql_lagrange_updates_equal_pytorch() {
        check(
            "{n_actions: 2, lagrange: true, target_action_gap: 5.0, importance_sample: false, backup_entropy: true}",
            &[("target_action_gap", -5.0), ("backup_entropy", 0.0), ("alpha_prime_lr", 6e-4)],
            &[],
        );
    }

    /// The deterministic actor is the mean head: max_a·tanh(μ(s)) of the full network.
    #[test]
    fn the_evaluated_actor_is_the_mean_head() {
        let yaml = "algo: cql\ntask: t\nactor: {hidden: [8]}\ncritic: {n_critics: 2, n_quantiles: 1, hidden: [8]}\n";
        let cfg = Config::from_yaml(yaml, std::path::Path::new("t.yaml")).unwrap();
        let agent = Cql::new(&cfg, 4, 3, 2.0, Device::Cpu);
        let x = Tensor::randn([6, 4], (Kind::Float, Device::Cpu));
        let want = agent.dist(&x).0.tanh() * 2.0;
        let got = agent.actor(0).forward(&x);
        assert!((want - got).abs().max().double_value(&[]) < 1e-6);
    }
}
