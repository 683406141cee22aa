"""The PyTorch peer of `darl bench`: the same updates written the way a user would otherwise
run them — plain PyTorch eager, CORL / TD3+BC / TQC reference style (one nn.Module per critic,
the pairwise quantile Huber loss, SciPy's cKDTree for DARL's k-NN) — at the same sizes, printing
the same JSON (`case`, `steps_per_s` or `ms_per_batch`).

    .venv/bin/python bench/peer_pytorch.py --json > results/bench-peer.json
    .venv/bin/python bench/peer_pytorch.py --case darl --obs-dim 11 --act-dim 3 --json
    .venv/bin/python bench/peer_pytorch.py --check-loss inputs.npz   # loss values, for darl to compare
    .venv/bin/python bench/peer_pytorch.py --compile --json > results/bench-peer-compiled.json

`--compile` is the strongest PyTorch a user would write in 2026: the critic loss (target, truncated
target, quantile Huber), the actor loss, both Adam steps and the Polyak update go through
`torch.compile` (inductor's C++ code on CPU; AOTAutograd compiles forward and backward together).
Only the k-NN query (SciPy) and the random draws stay eager. Compile time is measured on its own
(`extra.compile_s`, the warm-up) and not counted in steps/s.
"""
import argparse
import contextlib
import copy
import json
import math
import os
import resource
import sys
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

# Defaults of darl's shipped configs (configs/<algo>/hopper-medium-v2.yaml).
DEFAULTS = {
    "darl": dict(critics=5, quantiles=25, critic_hidden=[256, 256, 256], c_min=10, c_max=60),
    "n-darl": dict(critics=5, quantiles=25, critic_hidden=[256, 256, 256], c_min=0, c_max=0),
    "tqc": dict(critics=5, quantiles=25, critic_hidden=[256, 256, 256], c_min=10, c_max=10),
    "td3bc": dict(critics=2, quantiles=1, critic_hidden=[256, 256], c_min=0, c_max=0),
}
# SciPy's k-NN workers: all cores, or --threads.
WORKERS = -1
# --bf16: the forward passes under torch.autocast(bfloat16).
BF16 = False
GAMMA, TAU, POLICY_NOISE, NOISE_CLIP, POLICY_FREQ, ALPHA, LR, KAPPA, ETA, K = (
    0.99, 0.005, 0.2, 0.5, 2, 2.5, 3e-4, 1.0, 100.0, 5)


def mlp(inp, hidden, out):
    layers, d = [], inp
    for h in hidden:
        layers += [nn.Linear(d, h), nn.ReLU()]
        d = h
    layers.append(nn.Linear(d, out))
    return nn.Sequential(*layers)


class Actor(nn.Module):
    def __init__(self, od, ad, hidden):
        super().__init__()
        self.net = mlp(od, hidden, ad)

    def forward(self, s):
        return torch.tanh(self.net(s))


class QuantileCritics(nn.Module):
    """TQC's critic: N independent MLPs, stacked to [batch, N, Q]."""

    def __init__(self, od, ad, hidden, n, q):
        super().__init__()
        self.nets = nn.ModuleList([mlp(od + ad, hidden, q) for _ in range(n)])

    def forward(self, s, a):
        x = torch.cat([s, a], 1)
        return torch.stack([net(x) for net in self.nets], dim=1)


def quantile_huber_loss(pred, target, mask, taus, kappa):
    """pred [B, N, Q]; target, mask [B, M]; the pairwise form, per-sample mean over kept atoms."""
    delta = target[:, None, None, :] - pred[..., None]  # [B, N, Q, M]
    abs_d = delta.abs()
    huber = torch.where(abs_d <= kappa, 0.5 * delta ** 2, kappa * (abs_d - 0.5 * kappa)) / kappa
    weight = (taus[None, None, :, None] - (delta < 0).float()).abs()
    per_atom = (weight * huber * mask[:, None, None, :]).sum(-1)
    return (per_atom / mask.sum(-1)[:, None, None]).mean()


def truncated_target(next_z, drop, reward, not_done, c_min):
    b = next_z.shape[0]
    sorted_z, _ = next_z.reshape(b, -1).sort(dim=1)
    total = sorted_z.shape[1]
    kept = sorted_z[:, : total - c_min]
    idx = torch.arange(total - c_min)[None, :]
    mask = (idx < (total - drop)[:, None]).float()
    return reward[:, None] + not_done[:, None] * GAMMA * kept, mask


def td3bc_actor_loss(q, pi, actions, alpha):
    lmbda = alpha / q.abs().mean().detach()
    return -lmbda * q.mean() + F.mse_loss(pi, actions), lmbda


class FeatureNet:
    """DARL's h(s, a): a fixed random projection to 8 dims, then 2 residual blocks x + relu(Wx + b)
    with spectrally normalised W (σ ≤ 0.9)."""

    def __init__(self, d_in, l_h=8, layers=2, bound=0.9, seed=0):
        g = torch.Generator().manual_seed(seed)
        q, _ = torch.linalg.qr(torch.randn(max(d_in, l_h), l_h, generator=g))
        self.p = q[:d_in]
        self.ws, self.bs = [], []
        for _ in range(layers):
            w = torch.randn(l_h, l_h, generator=g) / math.sqrt(l_h)
            s = torch.linalg.matrix_norm(w, 2)
            if s > bound:
                w = w * (bound / s)
            self.ws.append(w)
            self.bs.append(torch.rand(l_h, generator=g) * 2 - 1)

    def __call__(self, x):
        h = x @ self.p
        for w, b in zip(self.ws, self.bs):
            h = h + F.relu(h @ w.T + b)
        return h


class DistanceUncertainty:
    def __init__(self, states, actions, k=K, seed=0):
        from scipy.spatial import cKDTree

        self.h = FeatureNet(states.shape[1] + actions.shape[1], seed=seed)
        with torch.no_grad():
            feats = self.h(torch.cat([states, actions], 1)).numpy()
        self.tree = cKDTree(feats)
        self.k = k
        rng = np.random.default_rng(seed)
        pick = rng.choice(len(feats), min(10_000, len(feats)), replace=False)
        r, _ = self.tree.query(feats[pick], k=k + 1, workers=WORKERS)
        self.r_ref = float(np.median(r[:, -1]))
        # darl's default two-point calibration: U_c = 1 at dataset states with actions + N(0, 1).
        idx = torch.from_numpy(pick)
        moved = actions[idx] + torch.randn(len(pick), actions.shape[1], generator=torch.Generator().manual_seed(seed))
        with torch.no_grad():
            fo = self.h(torch.cat([states[idx], moved], 1)).numpy()
        ro, _ = self.tree.query(fo, k=k, workers=WORKERS)
        self.gain = 1.0 / math.log(float(np.median(ro[:, -1])) / self.r_ref)

    def calibrated(self, s, a):
        with torch.no_grad():
            f = self.h(torch.cat([s, a], 1)).numpy()
        r, _ = self.tree.query(f, k=self.k, workers=WORKERS)
        r = torch.from_numpy(np.maximum(r[:, -1], 1e-6)).float()
        return torch.clamp(self.gain * torch.log(r / self.r_ref), min=0.0)


class Agent:
    def __init__(self, algo, od, ad, cfg, data):
        self.algo, self.cfg = algo, cfg
        self.actor = Actor(od, ad, cfg["actor_hidden"])
        self.actor_target = copy.deepcopy(self.actor)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=LR)
        if algo == "td3bc":
            self.critic = nn.ModuleList([mlp(od + ad, cfg["critic_hidden"], 1) for _ in range(2)])
        else:
            self.critic = QuantileCritics(od, ad, cfg["critic_hidden"], cfg["critics"], cfg["quantiles"])
            self.taus = (torch.arange(cfg["quantiles"]).float() + 0.5) / cfg["quantiles"]
        self.critic_target = copy.deepcopy(self.critic)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=LR)
        self.unc = DistanceUncertainty(data["obs"], data["actions"]) if algo == "darl" else None
        self.it = 0

    def drops(self, s2, a2):
        c_min, c_max = self.cfg["c_min"], self.cfg["c_max"]
        if self.unc is None:
            return torch.full((s2.shape[0],), c_min, dtype=torch.long)
        # U(s', pi(s')) (Algorithm 1, line 6), as darl's default query.
        return (self.unc.calibrated(s2, self.actor(s2)) * ETA).round().clamp(c_min, c_max).long()

    def critic_loss(self, s, a, r, s2, a2, not_done, drop):
        with torch.no_grad():
            if self.algo == "td3bc":
                x2 = torch.cat([s2, a2], 1)
                q_next = torch.min(self.critic_target[0](x2), self.critic_target[1](x2))
                y = r[:, None] + not_done[:, None] * GAMMA * q_next
            else:
                y, mask = truncated_target(self.critic_target(s2, a2), drop, r, not_done, self.cfg["c_min"])
        if self.algo == "td3bc":
            x = torch.cat([s, a], 1)
            return F.mse_loss(self.critic[0](x), y) + F.mse_loss(self.critic[1](x), y)
        return quantile_huber_loss(self.critic(s, a), y, mask, self.taus, KAPPA)

    def actor_loss(self, s, a):
        pi = self.actor(s)
        if self.algo == "td3bc":
            q = self.critic[0](torch.cat([s, pi], 1)).squeeze(-1)
        else:
            q = self.critic(s, pi).mean(dim=(1, 2))
        return td3bc_actor_loss(q, pi, a, ALPHA)[0]

    def polyak(self):
        with torch.no_grad():
            for src, dst in ((self.critic, self.critic_target), (self.actor, self.actor_target)):
                ps, tps = list(src.parameters()), list(dst.parameters())
                torch._foreach_mul_(tps, 1 - TAU)
                torch._foreach_add_(tps, ps, alpha=TAU)

    def compile(self):
        """Route every dense part of the update through torch.compile."""
        self.critic_loss = torch.compile(self.critic_loss)
        self.actor_loss = torch.compile(self.actor_loss)
        critic_opt, actor_opt = self.critic_opt, self.actor_opt
        self.critic_step = torch.compile(lambda: critic_opt.step())
        self.actor_step = torch.compile(lambda: actor_opt.step())
        self.polyak = torch.compile(self.polyak)

    def critic_step(self):
        self.critic_opt.step()

    def actor_step(self):
        self.actor_opt.step()

    def amp(self):
        """bf16 autocast for the networks' forward passes under --bf16 (how a PyTorch user asks
        for bf16 on CPU), else nothing."""
        return torch.autocast("cpu", dtype=torch.bfloat16) if BF16 else contextlib.nullcontext()

    def update(self, s, a, r, s2, not_done):
        self.it += 1
        with torch.no_grad(), self.amp():
            noise = (torch.randn_like(a) * POLICY_NOISE).clamp(-NOISE_CLIP, NOISE_CLIP)
            a2 = (self.actor_target(s2) + noise).clamp(-1.0, 1.0).float()
        with torch.no_grad():
            drop = self.drops(s2, a2) if self.algo != "td3bc" else None
        with self.amp():
            loss = self.critic_loss(s, a, r, s2, a2, not_done, drop)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_step()
        if self.it % POLICY_FREQ == 0:
            with self.amp():
                actor_loss = self.actor_loss(s, a)
            self.actor_opt.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor_step()
            self.polyak()


def synthetic(m, od, ad, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(m, od, generator=g)
    return {
        "obs": (obs - obs.mean(0)) / (obs.std(0) + 1e-3),
        "next_obs": torch.randn(m, od, generator=g),
        "actions": torch.rand(m, ad, generator=g) * 2 - 1,
        "reward": torch.randn(m, generator=g),
        "not_done": (torch.rand(m, generator=g) > 0.01).float(),
    }


def sample(data, batch):
    idx = torch.randint(0, data["obs"].shape[0], (batch,))
    return (data["obs"][idx], data["actions"][idx], data["reward"][idx], data["next_obs"][idx], data["not_done"][idx])


def update_case(name, algo, args, od, ad):
    cfg = dict(DEFAULTS[algo])
    for k in ("critics", "quantiles", "critic_hidden"):
        if getattr(args, k) is not None:
            cfg[k] = getattr(args, k)
    cfg["actor_hidden"] = args.actor_hidden or [256, 256]
    atoms = cfg["critics"] * cfg["quantiles"]
    cfg["c_min"] = min(cfg["c_min"] * atoms // 125, atoms - 1)
    cfg["c_max"] = min(cfg["c_max"] * atoms // 125, atoms - 1)
    torch.manual_seed(0)
    data = load_transitions(args.dataset) if args.dataset else synthetic(args.dataset_size, od, ad)
    od, ad = data["obs"].shape[1], data["actions"].shape[1]
    agent = Agent(algo, od, ad, cfg, data)
    compile_s = None
    if args.compile:
        agent.compile()
        t0 = time.perf_counter()
        for _ in range(4):  # both branches (with and without the actor step) compiled
            agent.update(*sample(data, args.batch))
        compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < max(0.5, args.seconds * 0.1) or agent.it < 10:
        agent.update(*sample(data, args.batch))
    rates = []
    for _ in range(args.repeats):
        t0, n = time.perf_counter(), 0
        while time.perf_counter() - t0 < args.seconds / args.repeats or n < 2:
            agent.update(*sample(data, args.batch))
            n += 1
        rates.append(n / (time.perf_counter() - t0))
    rates_sorted = sorted(rates)
    return {"case": name, "steps_per_s": rates_sorted[len(rates) // 2],
            "extra": {"repeats": [round(r, 1) for r in rates], "threads": torch.get_num_threads(),
                      "peer": "compiled" if args.compile else "eager", "bf16_autocast": BF16, "compile_s": compile_s,
                      "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, **cfg}}


def load_hdf5(path):
    import h5py

    with h5py.File(path, "r") as f:
        obs = torch.from_numpy(f["observations"][:].astype(np.float32))
        act = torch.from_numpy(f["actions"][:].astype(np.float32))
    return {"obs": (obs - obs.mean(0)) / (obs.std(0) + 1e-3), "next_obs": (obs - obs.mean(0)) / (obs.std(0) + 1e-3),
            "actions": act, "reward": torch.zeros(len(obs)), "not_done": torch.ones(len(obs))}


def load_transitions(path):
    """A D4RL-layout file's transitions for the update cases, states normalised as darl does."""
    import h5py

    with h5py.File(path, "r") as f:
        obs = torch.from_numpy(f["observations"][:].astype(np.float32))
        nxt = torch.from_numpy(f["next_observations"][:].astype(np.float32))
        act = torch.from_numpy(f["actions"][:].astype(np.float32))
        rew = torch.from_numpy(f["rewards"][:].astype(np.float32))
        term = torch.from_numpy(f["terminals"][:].astype(np.float32))
    mu, sd = obs.mean(0), obs.std(0) + 1e-3
    return {"obs": (obs - mu) / sd, "next_obs": (nxt - mu) / sd, "actions": act, "reward": rew, "not_done": 1.0 - term}


def uncertainty_case(name, args, od, ad, m, path=None):
    data = load_hdf5(path) if path else synthetic(m, od, ad)
    unc = DistanceUncertainty(data["obs"], data["actions"])
    times = []
    for i in range(23):
        s, a, _, s2, _ = sample(data, args.batch)
        t0 = time.perf_counter()
        unc.calibrated(s2, (a + 0.2 * torch.randn_like(a)).clamp(-1, 1))
        if i >= 3:
            times.append((time.perf_counter() - t0) * 1e3)
    return {"case": name, "ms_per_batch": sorted(times)[len(times) // 2], "extra": {"m": int(data["obs"].shape[0]), "k": K}}


def kd_build_case(m):
    from scipy.spatial import cKDTree

    pts = np.random.default_rng(2).standard_normal((m, 8)).astype(np.float32)
    t0 = time.perf_counter()
    cKDTree(pts)
    return {"case": f"kd-build-{m}", "wall_s": time.perf_counter() - t0, "extra": {"m": m, "dim": 8}}


def check_loss(path):
    """Loss values on darl's inputs (written by `darl bench --case loss-check`)."""
    z = np.load(path)
    t = {k: torch.from_numpy(z[k]) for k in z.files}
    qh = quantile_huber_loss(t["pred"], t["target"], t["mask"], t["taus"], float(t["kappa"]))
    target, mask = truncated_target(t["next_atoms"], t["drop"].long(), t["reward"], 1 - t["terminal"], int(t["c_min"]))
    actor, lmbda = td3bc_actor_loss(t["q"], t["pi"], t["actions"], float(t["alpha"]))
    twin = F.mse_loss(t["q2"][:, 0, 0], t["y"]) + F.mse_loss(t["q2"][:, 1, 0], t["y"])
    print(json.dumps({"quantile_huber": qh.item(), "truncated_target_sum": (target * mask).sum().item(),
                      "mask_sum": mask.sum().item(), "td3bc_actor": actor.item(), "lambda": lmbda.item(),
                      "twin_mse": twin.item()}))


def _agent_from(t):
    """A darl-layout agent (actor, critics, their targets, Adam) from darl's checkpoint tensors."""
    cfg = dict(c_min=int(t["c_min"]), c_max=int(t["c_max"]))
    n_layers = sum(1 for k in t if k.startswith("critic.critic.w"))
    n_crit = t["critic.critic.w0"].shape[0]

    a_layers = sum(1 for k in t if k.startswith("actor.actor.l") and k.endswith(".weight"))

    def actor_from(prefix):
        ws = [t[f"{prefix}.actor.l{i}.weight"] for i in range(a_layers)]
        m = Actor(ws[0].shape[1], ws[-1].shape[0], [w.shape[0] for w in ws[:-1]])
        with torch.no_grad():
            for i, lin in enumerate(m.net[::2]):
                lin.weight.copy_(t[f"{prefix}.actor.l{i}.weight"])
                lin.bias.copy_(t[f"{prefix}.actor.l{i}.bias"])
        return m

    def critic_from(prefix):
        ws = [t[f"{prefix}.critic.w{l}"] for l in range(n_layers)]
        m = QuantileCritics(0, ws[0].shape[1], [w.shape[2] for w in ws[:-1]], n_crit, ws[-1].shape[2])
        with torch.no_grad():
            for j, net in enumerate(m.nets):
                for l, lin in enumerate(net[::2]):
                    lin.weight.copy_(t[f"{prefix}.critic.w{l}"][j].T)
                    lin.bias.copy_(t[f"{prefix}.critic.b{l}"][j, 0])
        return m

    ag = Agent.__new__(Agent)
    ag.algo, ag.cfg, ag.unc, ag.it = "darl", cfg, None, 0
    ag.actor, ag.actor_target = actor_from("actor"), actor_from("actor_target")
    ag.critic, ag.critic_target = critic_from("critic"), critic_from("critic_target")
    nq = t[f"critic.critic.w{n_layers - 1}"].shape[2]
    ag.taus = (torch.arange(nq).float() + 0.5) / nq
    ag.actor_opt = torch.optim.Adam(ag.actor.parameters(), lr=LR)
    ag.critic_opt = torch.optim.Adam(ag.critic.parameters(), lr=LR)
    return ag


def _weights_of(ag, t):
    """The agent's weights back in darl's layout."""
    n_layers = sum(1 for k in t if k.startswith("critic.critic.w"))
    out = {}
    for prefix, m in (("actor", ag.actor), ("actor_target", ag.actor_target)):
        for i, lin in enumerate(m.net[::2]):
            out[f"{prefix}.actor.l{i}.weight"] = lin.weight.detach().numpy()
            out[f"{prefix}.actor.l{i}.bias"] = lin.bias.detach().numpy()
    for prefix, m in (("critic", ag.critic), ("critic_target", ag.critic_target)):
        for l in range(n_layers):
            out[f"{prefix}.critic.w{l}"] = torch.stack([net[2 * l].weight.detach().T for net in m.nets]).numpy()
            out[f"{prefix}.critic.b{l}"] = torch.stack([net[2 * l].bias.detach()[None] for net in m.nets]).numpy()
    return out


def check_update(path_in, path_out):
    """Two DARL updates in plain PyTorch autograd from darl's weights, minibatches, smoothing
    noise and drop counts (written by darl's test `one_update_equals_pytorch_autograd`); the
    resulting weights go back in darl's layout. Actor layers: `actor.actor.l<i>.weight` [out,
    in] (nn.Linear's); critic layer l: `critic.critic.w<l>` [N, in, out], `b<l>` [N, 1, out]."""
    z = np.load(path_in)
    t = {k: torch.from_numpy(z[k]) for k in z.files}
    ag = _agent_from(t)
    steps = sorted({int(k.split(".")[0][1:]) for k in t if k.startswith("b") and "." in k})
    for k in steps:
        b = {f: t[f"b{k}.{f}"] for f in ("obs", "actions", "reward", "next_obs", "terminal", "noise", "drop")}
        ag.it = k
        with torch.no_grad():
            noise = (b["noise"] * POLICY_NOISE).clamp(-NOISE_CLIP, NOISE_CLIP)
            a2 = (ag.actor_target(b["next_obs"]) + noise).clamp(-1.0, 1.0)
        loss = ag.critic_loss(b["obs"], b["actions"], b["reward"], b["next_obs"], a2, 1 - b["terminal"], b["drop"].long())
        _steps(ag, k, loss, b)
    np.savez(path_out, **_weights_of(ag, t))


def _steps(ag, k, critic_loss, b):
    """The critic's Adam step on `critic_loss`; on every POLICY_FREQ-th update the TD3+BC actor's
    step and the Polyak step of both targets."""
    ag.critic_opt.zero_grad(set_to_none=True)
    critic_loss.backward()
    ag.critic_opt.step()
    if k % POLICY_FREQ == 0:
        actor_loss = ag.actor_loss(b["obs"], b["actions"])
        ag.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        ag.actor_opt.step()
        ag.polyak()


def check_update_authors(path_in, path_out):
    """The DARL authors' update as issue 37 describes their released code, in plain PyTorch
    autograd, from darl's weights, minibatches and nearest-neighbour feature distances (written
    by darl's test `one_update_under_the_authors_rule_equals_pytorch`): the target action is
    pi_target(s') with no smoothing noise; the N_C*N_A pooled target atoms are sorted and the
    lowest ceil((N - C_min) - (C_max - C_min)*clip(eta*d, 0, 1)) kept (a float32
    `arange(N) < cond` mask); the quantile Huber loss is the mean over batch, critics, quantiles
    and all N pooled atoms with the dropped ones zeroed; TD3+BC's actor loss; Polyak of both
    targets on actor steps."""
    z = np.load(path_in)
    t = {k: torch.from_numpy(z[k]) for k in z.files}
    c_min, c_max, eta = int(t["c_min"]), int(t["c_max"]), float(t["eta"])
    ag = _agent_from(t)
    steps = sorted({int(k.split(".")[0][1:]) for k in t if k.startswith("b") and "." in k})
    for k in steps:
        b = {f: t[f"b{k}.{f}"] for f in ("obs", "actions", "reward", "next_obs", "terminal", "dist")}
        with torch.no_grad():
            a2 = ag.actor_target(b["next_obs"])
            next_z = ag.critic_target(b["next_obs"], a2)  # [B, N_C, N_A]
            bsz, total = next_z.shape[0], next_z.shape[1] * next_z.shape[2]
            sorted_z, _ = torch.sort(next_z.reshape(bsz, -1))
            target = b["reward"][:, None] + (1 - b["terminal"])[:, None] * GAMMA * sorted_z  # [B, N]
            cond = -torch.clamp(eta * b["dist"], 0, 1) * (c_max - c_min) + (total - c_min)
            mask = (torch.arange(total).repeat(bsz, 1) < cond[:, None]).float()
        cur_z = ag.critic(b["obs"], b["actions"])  # [B, N_C, N_A]
        delta = target[:, None, None, :] - cur_z[:, :, :, None]
        huber = torch.where(delta.abs() > KAPPA, delta.abs() - 0.5 * KAPPA, 0.5 * delta**2) / KAPPA
        tau = ag.taus[None, None, :, None]
        loss = ((tau - (delta < 0).float()).abs() * huber * mask[:, None, None, :]).mean()
        _steps(ag, k, loss, b)
    np.savez(path_out, **_weights_of(ag, t))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case")
    ap.add_argument("--obs-dim", type=int, default=11)
    ap.add_argument("--act-dim", type=int, default=3)
    ap.add_argument("--critics", type=int)
    ap.add_argument("--quantiles", type=int)
    ap.add_argument("--critic-hidden", type=lambda s: [int(x) for x in s.split(",")])
    ap.add_argument("--actor-hidden", type=lambda s: [int(x) for x in s.split(",")])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--dataset-size", type=int, default=200_000)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--check-loss")
    ap.add_argument("--check-update", nargs=2, metavar=("IN", "OUT"))
    ap.add_argument("--check-update-authors", nargs=2, metavar=("IN", "OUT"))
    ap.add_argument("--compile", action="store_true", help="torch.compile the update (see the module doc)")
    ap.add_argument("--dataset", help="a D4RL-layout file for the update cases (its dims win)")
    ap.add_argument("--threads", type=int, help="torch intra-op threads and SciPy workers (default: all cores)")
    ap.add_argument("--bf16", action="store_true", help="run the forward passes under bf16 autocast")
    ap.add_argument("--algos", default="darl,tqc,td3bc", help="with --real-suite: which updates")
    ap.add_argument("--real-suite", metavar="PATH",
                    help="darl bench --case real's rows: darl, tqc, td3bc on PATH and on 1M synthetic rows, "
                         "named <algo>-<data>-<threads>t")
    args = ap.parse_args()
    global WORKERS, BF16
    BF16 = args.bf16
    if args.threads:
        torch.set_num_threads(args.threads)
        WORKERS = args.threads
    if args.real_suite:
        out, t = [], torch.get_num_threads()
        label = os.path.basename(args.real_suite).rsplit(".", 1)[0].replace("-v2", "")
        for data, path in [(label, args.real_suite), ("synthetic-1M", None)]:
            args.dataset, args.dataset_size = path, 1_000_000
            for algo in args.algos.split(","):
                out.append(update_case(f"{algo}-{data}-{t}t", algo, args, 11, 3))
                print(json.dumps(out[-1]), file=sys.stderr)
        print(json.dumps(out, indent=2))
        return
    if args.check_update:
        return check_update(*args.check_update)
    if args.check_update_authors:
        return check_update_authors(*args.check_update_authors)
    if args.check_loss:
        return check_loss(args.check_loss)
    if args.case:
        if args.case == "uncertainty":
            r = uncertainty_case("uncertainty", args, args.obs_dim, args.act_dim, args.dataset_size)
        elif args.case == "kd-build":
            r = kd_build_case(args.dataset_size)
        else:
            r = update_case(args.case, args.case, args, args.obs_dim, args.act_dim)
        print(json.dumps(r, indent=2))
        return
    out = []
    for env, od, ad in [("hopper", 11, 3), ("halfcheetah", 17, 6)]:
        for algo in ["darl", "n-darl", "tqc", "td3bc"]:
            out.append(update_case(f"{algo}-{env}", algo, args, od, ad))
            print(json.dumps(out[-1]), file=sys.stderr)
    if args.compile:  # the non-update cases do not change under --compile
        print(json.dumps(out, indent=2))
        return
    out.append(uncertainty_case("uncertainty-hopper", args, 11, 3, 1_000_000))
    print(json.dumps(out[-1]), file=sys.stderr)
    real = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "data", "hopper-random-gen-v2.hdf5")
    if os.path.exists(real):
        out.append(uncertainty_case("uncertainty-hopper-random-gen", args, 11, 3, 0, real))
        print(json.dumps(out[-1]), file=sys.stderr)
    out.append(kd_build_case(1_000_000))
    print(json.dumps(out[-1]), file=sys.stderr)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
