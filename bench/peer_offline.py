"""The PyTorch peer of darl's IQL and CQL: the updates written from their papers in plain PyTorch
(nn.Modules, torch.distributions, torch.optim.Adam), for two uses.

Golden checks (darl's tests `iql_updates_equal_pytorch`, `cql_updates_equal_pytorch*`): K updates
from darl's weights, minibatches and noise; the resulting weights go back in darl's layout.

    .venv/bin/python bench/peer_offline.py --check-iql IN.npz OUT.npz
    .venv/bin/python bench/peer_offline.py --check-cql IN.npz OUT.npz

Speed (`make bench`): the same update at the shipped sizes on synthetic data, eager or under
`torch.compile` (each network compiled, forward and backward through AOTAutograd; the update's
glue and the optimiser steps stay eager: compiling the whole update, which steps three
optimisers, fails in torch 2.13 with "backward through the graph a second time"), as JSON.

    .venv/bin/python bench/peer_offline.py --case iql --threads 1 --json
    .venv/bin/python bench/peer_offline.py --case cql --threads 1 --compile --json

IQL (Kostrikov, Nair & Levine 2022): V by expectile regression on min(Q'_1, Q'_2)(s, a); Q on
r + γ(1 − d)V(s'); the actor by exp(β·A)-weighted log-likelihood of the data action under
N(max_a·tanh(MLP(s)), exp(log σ)), the weight clipped at w_max, its lr on a cosine to 0.
CQL (Kumar et al. 2020), CQL(H) on SAC: the logsumexp over n uniform, n π(·|s) and n π(·|s')
actions (each less its log density), minus Q(s, a), times α, added to each critic's TD loss.
"""
import argparse
import json
import math
import resource
import sys
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.distributions import Normal, TanhTransform, TransformedDistribution


class Ensemble(nn.Module):
    """n ReLU MLPs in darl's ensemble layout: w<l> [n, in, out], b<l> [n, 1, out]."""

    def __init__(self, ws, bs):
        super().__init__()
        self.ws = nn.ParameterList([nn.Parameter(w.clone()) for w in ws])
        self.bs = nn.ParameterList([nn.Parameter(b.clone()) for b in bs])

    def forward(self, x):  # [B, in] -> [n, B, out]
        h = x.unsqueeze(0).expand(self.ws[0].shape[0], *x.shape)
        for i, (w, b) in enumerate(zip(self.ws, self.bs)):
            h = torch.baddbmm(b, h, w)
            if i + 1 < len(self.ws):
                h = F.relu(h)
        return h

    def export(self, prefix, name):
        out = {}
        for i, (w, b) in enumerate(zip(self.ws, self.bs)):
            out[f"{prefix}.{name}.w{i}"] = w.detach().numpy()
            out[f"{prefix}.{name}.b{i}"] = b.detach().numpy()
        return out


def mlp(dims):
    layers = []
    for i in range(len(dims) - 1):
        layers.append(nn.Linear(dims[i], dims[i + 1]))
        if i + 2 < len(dims):
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def load_mlp(t, prefix):
    """darl's one-member packed MLP (`<prefix>.l<i>.weight` [1, out, in], `.bias` [1, 1, out])."""
    n = sum(1 for k in t if k.startswith(prefix + ".l") and k.endswith(".weight"))
    ws = [t[f"{prefix}.l{i}.weight"][0] for i in range(n)]
    net = mlp([ws[0].shape[1]] + [w.shape[0] for w in ws])
    with torch.no_grad():
        for i, lin in enumerate(net[::2]):
            lin.weight.copy_(ws[i])
            lin.bias.copy_(t[f"{prefix}.l{i}.bias"].reshape(-1))
    return net


def export_mlp(net, prefix):
    out = {}
    for i, lin in enumerate(net[::2]):
        out[f"{prefix}.l{i}.weight"] = lin.weight.detach()[None].numpy()
        out[f"{prefix}.l{i}.bias"] = lin.bias.detach()[None, None].numpy()
    return out


def load_ensemble(t, prefix, name):
    n = sum(1 for k in t if k.startswith(f"{prefix}.{name}.w"))
    return Ensemble([t[f"{prefix}.{name}.w{i}"] for i in range(n)], [t[f"{prefix}.{name}.b{i}"] for i in range(n)])


def polyak(target, source, tau):
    with torch.no_grad():
        for p_t, p in zip(target.parameters(), source.parameters()):
            p_t.lerp_(p, tau)


def step(opt, loss):
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()


def batches(t):
    ks = sorted({int(k.split(".")[0][1:]) for k in t if k.startswith("b") and k[1].isdigit()})
    fields = ("obs", "actions", "reward", "next_obs", "terminal", "noise")
    return [(k, {f: t[f"b{k}.{f}"] for f in fields}) for k in ks]


# ----------------------------------------------------------------------------------------------
# IQL


class Iql:
    def __init__(self, t, h):
        self.h = h
        self.actor = load_mlp(t, "actor.actor")
        self.log_std = nn.Parameter(t["actor.log_std"].clone())
        self.q = load_ensemble(t, "critic", "critic")
        self.q_target = load_ensemble(t, "critic_target", "critic")
        self.v = load_ensemble(t, "value", "value")
        self.actor_opt = torch.optim.Adam(list(self.actor.parameters()) + [self.log_std], lr=h["actor_lr"])
        self.q_opt = torch.optim.Adam(self.q.parameters(), lr=h["critic_lr"])
        self.v_opt = torch.optim.Adam(self.v.parameters(), lr=h["value_lr"])

    def update(self, k, b):
        h = self.h
        sa = torch.cat([b["obs"], b["actions"]], 1)
        with torch.no_grad():
            target_q = self.q_target(sa)[..., 0].min(0).values
            next_v = self.v(b["next_obs"])[0, :, 0]
        # V: expectile regression
        adv = target_q - self.v(b["obs"])[0, :, 0]
        weight = torch.abs(h["expectile"] - (adv < 0).float())
        step(self.v_opt, (weight * adv**2).mean())
        # Q: both critics to r + γ(1 − d)V(s'), the two losses averaged
        y = b["reward"] + h["gamma"] * (1 - b["terminal"]) * next_v
        qs = self.q(sa)[..., 0]
        step(self.q_opt, sum(F.mse_loss(q, y) for q in qs) / len(qs))
        polyak(self.q_target, self.q, h["tau"])
        # Actor: advantage-weighted regression
        w = torch.exp(h["beta"] * adv.detach()).clamp(max=h["max_weight"])
        mean = torch.tanh(self.actor(b["obs"])) * h["max_action"]
        dist = Normal(mean, self.log_std.clamp(h["log_std_min"], h["log_std_max"]).exp())
        loss = (w * -dist.log_prob(b["actions"]).sum(-1)).mean()
        for g in self.actor_opt.param_groups:
            g["lr"] = h["actor_lr"] * 0.5 * (1 + math.cos(math.pi * (k - 1) / h["total_steps"])) if h["cosine"] else h["actor_lr"]
        step(self.actor_opt, loss)

    def export(self):
        out = export_mlp(self.actor, "actor.actor")
        out["actor.log_std"] = self.log_std.detach().numpy()
        out.update(self.q.export("critic", "critic"))
        out.update(self.q_target.export("critic_target", "critic"))
        out.update(self.v.export("value", "value"))
        return out


# ----------------------------------------------------------------------------------------------
# CQL


class Cql:
    def __init__(self, t, h):
        self.h = h
        self.actor = load_mlp(t, "actor.actor")
        self.q = load_ensemble(t, "critic", "critic")
        self.q_target = load_ensemble(t, "critic_target", "critic")
        self.log_alpha = nn.Parameter(t["alpha.log_alpha"].clone())
        self.log_alpha_prime = nn.Parameter(t["alpha_prime.log_alpha_prime"].clone())
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=h["actor_lr"])
        self.q_opt = torch.optim.Adam(self.q.parameters(), lr=h["critic_lr"])
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=h["actor_lr"])
        self.prime_opt = torch.optim.Adam([self.log_alpha_prime], lr=h["alpha_prime_lr"])

    def policy(self, obs, eps):
        """A reparameterised tanh-Gaussian sample (max_a-scaled) and its log-density."""
        mean, raw = self.actor(obs).chunk(2, -1)
        log_std = (self.h["log_std_multiplier"] * raw + self.h["log_std_offset"]).clamp(-20.0, 2.0)
        tanh = TanhTransform(cache_size=1)
        dist = TransformedDistribution(Normal(mean, log_std.exp()), [tanh])
        a = tanh(mean + log_std.exp() * eps)
        return a * self.h["max_action"], dist.log_prob(a).sum(-1)

    def min_q(self, net, obs, act):
        return net(torch.cat([obs, act], -1))[..., 0].min(0).values

    def update(self, k, b):
        h = self.h
        B, A = b["actions"].shape
        n = h["n_actions"]
        eps = b["noise"]
        eps_pi, eps_next = eps[:, :A], eps[:, A:2 * A]
        eps_cur = eps[:, 2 * A:2 * A + n * A].reshape(B * n, A)
        eps_nxt = eps[:, 2 * A + n * A:2 * A + 2 * n * A].reshape(B * n, A)
        rand = torch.erf(eps[:, 2 * A + 2 * n * A:] / math.sqrt(2)).reshape(B * n, A) * h["max_action"]
        # Policy, temperature
        new_a, log_pi = self.policy(b["obs"], eps_pi)
        if h["auto_entropy"]:
            alpha_loss = -(self.log_alpha * (log_pi - A).detach()).mean()
            alpha = self.log_alpha.exp().detach() * h["alpha_multiplier"]
        else:
            alpha_loss, alpha = None, torch.tensor(h["alpha_multiplier"])
        policy_loss = (alpha * log_pi - self.min_q(self.q, b["obs"], new_a)).mean()
        # Q: TD to the target twin at a' ~ π(·|s')
        sa = torch.cat([b["obs"], b["actions"]], 1)
        q_data = self.q(sa)[..., 0]  # [2, B]
        with torch.no_grad():
            next_a, next_logp = self.policy(b["next_obs"], eps_next)
            tq = self.min_q(self.q_target, b["next_obs"], next_a)
            if h["backup_entropy"]:
                tq = tq - alpha * next_logp
            y = b["reward"] + (1 - b["terminal"]) * h["gamma"] * tq
            obs_n = b["obs"].repeat_interleave(n, 0)
            cur_a, cur_logp = self.policy(obs_n, eps_cur)
            nxt_a, nxt_logp = self.policy(b["next_obs"].repeat_interleave(n, 0), eps_nxt)
        td = sum(F.mse_loss(q, y) for q in q_data)

        def q_at(act):  # [2, B, n]
            return self.q(torch.cat([obs_n, act], -1))[..., 0].reshape(2, B, n)

        q_rand, q_cur, q_nxt = q_at(rand), q_at(cur_a), q_at(nxt_a)
        if h["importance_sample"]:
            log_uniform = A * math.log(0.5 / h["max_action"])
            cat = torch.cat([q_rand - log_uniform, q_nxt - nxt_logp.reshape(1, B, n), q_cur - cur_logp.reshape(1, B, n)], -1)
        else:
            cat = torch.cat([q_rand, q_data[..., None], q_nxt, q_cur], -1)
        ood = torch.logsumexp(cat / h["temperature"], -1) * h["temperature"]  # [2, B]
        gap = (ood - q_data).mean(-1)  # [2]
        if h["lagrange"]:
            prime = self.log_alpha_prime.exp().clamp(0.0, 1e6)
            prime_loss = -0.5 * (prime * h["alpha"] * (gap.detach() - h["target_action_gap"])).sum()
            step(self.prime_opt, prime_loss)
            conservative = (prime.detach() * h["alpha"] * (gap - h["target_action_gap"])).sum()
        else:
            conservative = (h["alpha"] * gap).sum()
        q_loss = td + conservative
        # Steps in CORL's order: α, actor, critics; then the target twin
        if alpha_loss is not None:
            step(self.alpha_opt, alpha_loss)
        step(self.actor_opt, policy_loss)
        step(self.q_opt, q_loss)
        polyak(self.q_target, self.q, h["tau"])

    def export(self):
        out = export_mlp(self.actor, "actor.actor")
        out.update(self.q.export("critic", "critic"))
        out.update(self.q_target.export("critic_target", "critic"))
        out["alpha.log_alpha"] = self.log_alpha.detach().numpy()
        out["alpha_prime.log_alpha_prime"] = self.log_alpha_prime.detach().numpy()
        return out


def check(kind, path_in, path_out):
    z = np.load(path_in)
    t = {k: torch.from_numpy(z[k]) for k in z.files if not k.startswith("h.")}
    h = {k[2:]: z[k].item() for k in z.files if k.startswith("h.")}
    for k in ("cosine", "auto_entropy", "backup_entropy", "importance_sample", "lagrange"):
        if k in h:
            h[k] = bool(h[k])
    if "n_actions" in h:
        h["n_actions"] = int(h["n_actions"])
    ag = Iql(t, h) if kind == "iql" else Cql(t, h)
    for k, b in batches(t):
        ag.update(k, b)
    np.savez(path_out, **ag.export())


# ----------------------------------------------------------------------------------------------
# Speed


def synthetic_weights(kind, od, ad, hidden_actor, hidden_critic, n_actions):
    torch.manual_seed(0)

    def ens(n, inp, hidden, out):
        dims = [inp] + hidden + [out]
        ws = [torch.empty(n, dims[i], dims[i + 1]).uniform_(-dims[i] ** -0.5, dims[i] ** -0.5) for i in range(len(dims) - 1)]
        bs = [torch.empty(n, 1, dims[i + 1]).uniform_(-dims[i] ** -0.5, dims[i] ** -0.5) for i in range(len(dims) - 1)]
        return ws, bs

    t = {}
    out = ad if kind == "iql" else 2 * ad
    net = mlp([od] + hidden_actor + [out])
    t.update({k: torch.from_numpy(v) for k, v in export_mlp(net, "actor.actor").items()})
    for prefix in ("critic", "critic_target"):
        ws, bs = ens(2, od + ad, hidden_critic, 1)
        for i, (w, b) in enumerate(zip(ws, bs)):
            t[f"{prefix}.critic.w{i}"], t[f"{prefix}.critic.b{i}"] = w, b
    if kind == "iql":
        ws, bs = ens(1, od, hidden_critic, 1)
        for i, (w, b) in enumerate(zip(ws, bs)):
            t[f"value.value.w{i}"], t[f"value.value.b{i}"] = w, b
        t["actor.log_std"] = torch.zeros(ad)
        h = dict(actor_lr=3e-4, critic_lr=3e-4, value_lr=3e-4, expectile=0.7, beta=3.0, max_weight=100.0,
                 gamma=0.99, tau=0.005, max_action=1.0, log_std_min=-20.0, log_std_max=2.0, cosine=True,
                 total_steps=1_000_000)
    else:
        t["alpha.log_alpha"] = torch.zeros(1)
        t["alpha_prime.log_alpha_prime"] = torch.ones(1)
        h = dict(actor_lr=3e-5, critic_lr=3e-4, alpha_prime_lr=3e-4, n_actions=n_actions, temperature=1.0,
                 importance_sample=True, lagrange=False, target_action_gap=-1.0, alpha=10.0, auto_entropy=True,
                 alpha_multiplier=1.0, backup_entropy=False, log_std_multiplier=1.0, log_std_offset=-1.0,
                 gamma=0.99, tau=0.005, max_action=1.0)
    return t, h


def speed(args):
    od, ad = args.obs_dim, args.act_dim
    if args.case == "iql":
        t, h = synthetic_weights("iql", od, ad, [256, 256], [256, 256], 0)
        ag, width = Iql(t, h), ad
    else:
        t, h = synthetic_weights("cql", od, ad, [256, 256, 256], [256, 256, 256], 10)
        ag, width = Cql(t, h), (2 + 3 * 10) * ad
    m, bsz = args.dataset_size, args.batch
    g = torch.Generator().manual_seed(1)
    data = dict(obs=torch.randn(m, od, generator=g), actions=torch.rand(m, ad, generator=g) * 2 - 1,
                reward=torch.randn(m, generator=g), next_obs=torch.randn(m, od, generator=g),
                terminal=(torch.rand(m, generator=g) < 0.01).float())

    def batch():
        idx = torch.randint(0, m, (bsz,))
        b = {k: v[idx] for k, v in data.items()}
        b["noise"] = torch.randn(bsz, width)
        return b

    compile_s = None
    update = ag.update
    if args.compile:
        for name in ("actor", "q", "q_target", "v"):
            if hasattr(ag, name):
                setattr(ag, name, torch.compile(getattr(ag, name)))
        t0 = time.perf_counter()
        for k in range(1, 4):
            update(k, batch())
        compile_s = time.perf_counter() - t0
    k = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < max(0.5, args.seconds * 0.1):
        k += 1
        update(k, batch())
    rates = []
    for _ in range(args.repeats):
        t0, n = time.perf_counter(), 0
        while time.perf_counter() - t0 < args.seconds / args.repeats or n < 2:
            k += 1
            update(k, batch())
            n += 1
        rates.append(n / (time.perf_counter() - t0))
    rates.sort()
    return {"case": args.case, "steps_per_s": rates[len(rates) // 2],
            "extra": {"repeats": [round(r, 1) for r in rates], "threads": torch.get_num_threads(),
                      "peer": "compiled" if args.compile else "eager", "compile_s": compile_s,
                      "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check-iql", nargs=2, metavar=("IN", "OUT"))
    ap.add_argument("--check-cql", nargs=2, metavar=("IN", "OUT"))
    ap.add_argument("--case", choices=["iql", "cql", "offline"], help="offline: both, as a JSON list")
    ap.add_argument("--obs-dim", type=int, default=11)
    ap.add_argument("--act-dim", type=int, default=3)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--dataset-size", type=int, default=200_000)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int)
    ap.add_argument("--compile", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.check_iql:
        return check("iql", *args.check_iql)
    if args.check_cql:
        return check("cql", *args.check_cql)
    if args.case == "offline":
        out = []
        for c in ["iql", "cql"]:
            args.case = c
            out.append(speed(args))
        print(json.dumps(out, indent=2))
        return
    if args.case:
        print(json.dumps(speed(args), indent=2))
        return
    ap.error("one of --check-iql, --check-cql or --case")


if __name__ == "__main__":
    sys.exit(main())
