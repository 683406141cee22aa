"""darl's gymnasium glue: builds environments and steps a batch of them in one call.

Kept small on purpose: the Rust side (src/env/gym.rs) owns task-name mapping, seeding policy
and episode bookkeeping; this module only talks to gymnasium/MuJoCo.
"""
import warnings

import importlib

import numpy as np

warnings.filterwarnings("ignore", message=".*is out of date.*")
warnings.filterwarnings("ignore", category=DeprecationWarning)
# We restore D4RL's rewards ourselves (D4rlAdroitReward below).
warnings.filterwarnings("ignore", message=".*reward functions were updated.*")

import gymnasium as gym  # noqa: E402

_ROBOTICS_REGISTERED = False


def _register_robotics():
    global _ROBOTICS_REGISTERED
    if not _ROBOTICS_REGISTERED:
        # gymnasium-robotics prints a notice about its changed Adroit rewards on import; darl
        # restores D4RL's rewards itself (D4rlAdroitReward), so the notice is dropped.
        try:
            import farama_notifications

            farama_notifications.notifications.pop("gymnasium_robotics", None)
        except ImportError:
            pass
        import gymnasium_robotics  # noqa: F401  (registers AdroitHand*-v1)

        gym.register_envs(gymnasium_robotics)
        _ROBOTICS_REGISTERED = True


class D4rlAdroitReward(gym.Wrapper):
    """Restores D4RL's (mj_envs v0) Adroit dynamics of reward and termination.

    - gymnasium-robotics >= 1.2.1 writes the approach term of door/hammer/relocate as
      `+0.1 * |palm - target|`; D4RL's is `-0.1 * |palm - target|`. We subtract twice the term,
      computed from the simulator state after the step.
    - D4RL's pen ends the episode when the pen drops (object height < 0.075); gymnasium-robotics
      never terminates. We set `terminated` there. Pen's reward itself is unchanged.
    """

    def __init__(self, env, kind):
        super().__init__(env)
        self.kind = kind

    def _approach_distance(self):
        u = self.env.unwrapped
        d = u.data
        if self.kind == "door":
            palm = d.site_xpos[u.grasp_site_id]
            other = d.site_xpos[u.handle_site_id]
        elif self.kind == "hammer":
            palm = d.site_xpos[u.S_grasp_site_id]
            other = d.xpos[u.obj_body_id]
        else:  # relocate
            palm = d.site_xpos[u.S_grasp_site_id]
            other = d.xpos[u.obj_body_id]
        return float(np.linalg.norm(palm.ravel() - other.ravel()))

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.kind == "pen":
            u = self.env.unwrapped
            if float(u.data.xpos[u.obj_body_id].ravel()[2]) < 0.075:
                terminated = True
        else:
            reward = float(reward) - 0.2 * self._approach_distance()
        return obs, reward, terminated, truncated, info


def make(env_id, max_episode_steps=None, adroit=None, render_mode=None):
    """One environment. `adroit` is None or one of pen/hammer/door/relocate."""
    if adroit is not None or env_id.startswith("AdroitHand"):
        _register_robotics()
    kwargs = {}
    if max_episode_steps is not None:
        kwargs["max_episode_steps"] = int(max_episode_steps)
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    env = gym.make(env_id, **kwargs)
    if adroit in ("pen", "door", "hammer", "relocate"):
        env = D4rlAdroitReward(env, adroit)
    return env


def spec(env_id, max_episode_steps=None, adroit=None):
    """(obs_dim, act_dim, act_low, act_high, max_episode_steps) or raises with a clear message."""
    env = make(env_id, max_episode_steps, adroit)
    try:
        os_, as_ = env.observation_space, env.action_space
        if not isinstance(os_, gym.spaces.Box) or not isinstance(as_, gym.spaces.Box):
            raise TypeError(f"{env_id}: darl needs Box observation and action spaces, got "
                            f"{type(os_).__name__}/{type(as_).__name__}")
        steps = env.spec.max_episode_steps if env.spec is not None else None
        return (int(np.prod(os_.shape)), int(np.prod(as_.shape)),
                as_.low.astype(np.float32).ravel(), as_.high.astype(np.float32).ravel(),
                -1 if steps is None else int(steps))
    finally:
        env.close()


class Batch:
    """N environments stepped together: one Python call per batch step."""

    def __init__(self, env_id, n, max_episode_steps=None, adroit=None, render_mode=None):
        self.envs = [make(env_id, max_episode_steps, adroit, render_mode) for _ in range(int(n))]
        self.obs_dim = int(np.prod(self.envs[0].observation_space.shape))

    def reset(self, seeds):
        out = np.zeros((len(self.envs), self.obs_dim), dtype=np.float32)
        for i, (env, s) in enumerate(zip(self.envs, seeds)):
            obs, _ = env.reset(seed=None if s < 0 else int(s))
            out[i] = np.asarray(obs, dtype=np.float32).ravel()
        return out

    def reset_one(self, i, seed):
        obs, _ = self.envs[i].reset(seed=None if seed < 0 else int(seed))
        return np.asarray(obs, dtype=np.float32).ravel()

    def step(self, actions, active):
        """actions: float32 [n, act_dim]; active: bool [n]. Inactive envs are not stepped."""
        n = len(self.envs)
        obs = np.zeros((n, self.obs_dim), dtype=np.float32)
        rew = np.zeros(n, dtype=np.float64)
        term = np.zeros(n, dtype=bool)
        trunc = np.zeros(n, dtype=bool)
        for i, env in enumerate(self.envs):
            if not active[i]:
                continue
            o, r, te, tr, _ = env.step(actions[i])
            obs[i] = np.asarray(o, dtype=np.float32).ravel()
            rew[i] = float(r)
            term[i] = bool(te)
            trunc[i] = bool(tr)
        return obs, rew, term, trunc

    def states(self):
        """Simulator state of every env: (qpos [n, nq], qvel [n, nv]) as float64."""
        qp = np.stack([np.asarray(e.unwrapped.data.qpos, dtype=np.float64).ravel() for e in self.envs])
        qv = np.stack([np.asarray(e.unwrapped.data.qvel, dtype=np.float64).ravel() for e in self.envs])
        return qp, qv

    def close(self):
        for env in self.envs:
            env.close()


def check_states(env_id, observations, next_observations, actions, qpos, qvel, has_next, step_tol, adroit=None):
    """D4RL's consistency check. For each row i: set (qpos, qvel) and compare the env's
    observation with observations[i]; then, where has_next[i], step actions[i] and compare
    with next_observations[i]. Returns max errors and the fractions within 1e-5 (and, for the
    steps, within step_tol)."""
    env = make(env_id, None, adroit)
    env.reset(seed=0)
    u = env.unwrapped
    n = len(observations)
    obs_err = np.zeros(n)
    step_err = []
    for i in range(n):
        u.set_state(qpos[i], qvel[i])
        o = np.asarray(u._get_obs(), dtype=np.float64)
        obs_err[i] = float(np.max(np.abs(o - observations[i])))
        if has_next[i]:
            o2, *_ = env.step(actions[i])
            step_err.append(float(np.max(np.abs(np.asarray(o2, np.float64) - next_observations[i]))))
    env.close()
    step_err = np.asarray(step_err) if step_err else np.zeros(0)
    return {
        "rows_checked": n,
        "obs_max_err": float(obs_err.max()) if n else 0.0,
        "obs_frac_1e5": float((obs_err <= 1e-5).mean()) if n else 1.0,
        "steps_checked": int(step_err.size),
        "step_max_err": float(step_err.max()) if step_err.size else 0.0,
        "step_frac_1e5": float((step_err <= 1e-5).mean()) if step_err.size else 1.0,
        "step_frac_1e3": float((step_err <= step_tol).mean()) if step_err.size else 1.0,
        "next_source": "",
    }


def registered(env_id):
    """Whether the installed gymnasium (with gymnasium-robotics for Adroit ids) knows env_id.
    gymnasium's `module:Env-vN` form imports `module` first (it registers its envs)."""
    if ":" in env_id:
        module, _, env_id = env_id.partition(":")
        try:
            importlib.import_module(module)
        except ImportError:
            return False
    if env_id.startswith("AdroitHand"):
        _register_robotics()
    return env_id in gym.registry


def time_steps(env_id, n, max_episode_steps=None):
    """Seconds that `n` random-action `env.step` calls take in plain Python (resets excluded):
    the simulator's own cost, against which `darl bench` measures evaluation overhead."""
    import time

    env = make(env_id, max_episode_steps)
    env.reset(seed=0)
    env.action_space.seed(0)
    total = 0.0
    for _ in range(int(n)):
        a = env.action_space.sample()
        t0 = time.perf_counter()
        _, _, term, trunc, _ = env.step(a)
        total += time.perf_counter() - t0
        if term or trunc:
            env.reset()
    env.close()
    return total


def write_video(path, frames, fps):
    """frames: uint8 [T, H, W, 3]. Raises ImportError/ValueError with imageio's own message
    when no writer for the extension is installed (mp4 needs imageio-ffmpeg)."""
    import imageio.v2 as imageio

    imageio.mimwrite(path, frames, fps=fps)
