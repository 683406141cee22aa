//! A pure-Rust point-mass environment for tests that need no Python: x' = x + 0.1·A·a,
//! reward = 1 − |x − goal|², terminated when |x|∞ > 2, truncated at the time limit.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{Env, EnvError, EnvSpec, Step};

pub struct FakeEnv {
    spec: EnvSpec,
    x: Vec<f32>,
    goal: Vec<f32>,
    t: usize,
}

impl FakeEnv {
    pub const ENV_ID: &'static str = "darl/PointMass-v0";
    /// Sizes of the registered `darl/PointMass-v0` task.
    pub const OBS_DIM: usize = 3;
    pub const ACT_DIM: usize = 2;
    pub const DEFAULT_STEPS: usize = 50;

    pub fn new(obs_dim: usize, act_dim: usize, max_episode_steps: usize) -> Self {
        let spec = EnvSpec {
            env_id: Self::ENV_ID.to_string(),
            obs_dim,
            act_dim,
            act_low: vec![-1.0; act_dim],
            act_high: vec![1.0; act_dim],
            max_episode_steps,
        };
        let goal = (0..obs_dim).map(|i| if i % 2 == 0 { 0.5 } else { -0.5 }).collect();
        FakeEnv { spec, x: vec![0.0; obs_dim], goal, t: 0 }
    }

    /// The action's effect on coordinate i: actions are spread cyclically over the state.
    fn drive(&self, i: usize, a: &[f32]) -> f32 {
        a[i % self.spec.act_dim]
    }
}

impl Env for FakeEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f32>, EnvError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for v in self.x.iter_mut() {
            *v = rng.random_range(-0.1..0.1);
        }
        self.t = 0;
        Ok(self.x.clone())
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        if action.len() != self.spec.act_dim {
            return Err(EnvError::ActionShape {
                got: action.len(),
                expected: self.spec.act_dim,
                n: 1,
                act_dim: self.spec.act_dim,
            });
        }
        let a: Vec<f32> = action.iter().map(|v| v.clamp(-1.0, 1.0)).collect();
        for i in 0..self.x.len() {
            self.x[i] += 0.1 * self.drive(i, &a);
        }
        self.t += 1;
        let d2: f32 = self.x.iter().zip(&self.goal).map(|(x, g)| (x - g) * (x - g)).sum();
        let terminated = self.x.iter().any(|v| v.abs() > 2.0);
        let truncated = !terminated && self.t >= self.spec.max_episode_steps;
        Ok(Step { obs: self.x.clone(), reward: (1.0 - d2) as f64, terminated, truncated })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_reset_is_deterministic() {
        let mut a = FakeEnv::new(3, 2, 10);
        let mut b = FakeEnv::new(3, 2, 10);
        assert_eq!(a.reset(7).unwrap(), b.reset(7).unwrap());
        assert_ne!(a.reset(7).unwrap(), a.reset(8).unwrap());
    }

    #[test]
    fn time_limit_truncates_and_leaving_the_box_terminates() {
        let mut e = FakeEnv::new(2, 1, 5);
        e.reset(0).unwrap();
        let mut last = None;
        for _ in 0..5 {
            last = Some(e.step(&[0.0]).unwrap());
        }
        let s = last.unwrap();
        assert!(s.truncated && !s.terminated);
        e.reset(0).unwrap();
        let mut steps = 0;
        loop {
            steps += 1;
            let s = e.step(&[1.0]).unwrap();
            if s.terminated {
                assert!(!s.truncated);
                break;
            }
            assert!(steps < 100);
        }
        assert!((19..=22).contains(&steps), "{steps}");
    }

    #[test]
    fn wrong_action_length_is_an_error() {
        let mut e = FakeEnv::new(2, 1, 5);
        e.reset(0).unwrap();
        assert!(matches!(e.step(&[0.0, 1.0]), Err(EnvError::ActionShape { .. })));
    }
}
