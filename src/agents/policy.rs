//! A trained actor as a policy the rollout module can run ([`crate::eval::Policy`]).

/// A trained deterministic actor as an evaluation policy: states are normalised with the
/// dataset statistics, one batched forward for all active envs.
pub struct ActorPolicy<'a> {
    pub actor: &'a super::Actor,
    /// `[1, obs_dim]` mean and std (std already includes the epsilon).
    pub mean: tch::Tensor,
    pub std: tch::Tensor,
    pub obs_dim: usize,
    pub label: String,
}

impl crate::eval::Policy for ActorPolicy<'_> {
    fn name(&self) -> String {
        self.label.clone()
    }
    fn act(&mut self, obs: &[f32], episodes: &[usize]) -> Result<Vec<f32>, crate::eval::EvalError> {
        let device = self.mean.device();
        let x = crate::data::tensor2(obs, episodes.len(), self.obs_dim, device);
        let a = tch::no_grad(|| self.actor.forward(&((x - &self.mean) / &self.std)));
        let a = a.to_device(tch::Device::Cpu).contiguous().flatten(0, -1);
        Vec::<f32>::try_from(&a).map_err(|e| crate::eval::EvalError::policy(&self.label, e))
    }
}
