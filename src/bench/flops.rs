//! Matrix-multiply FLOPs of one update per algorithm, the numerator of the bench's
//! "of the matmul bound" columns.
use crate::config::{Algo, Config};

/// Matrix-multiply FLOPs of one update as the reference algorithms define it (TD3: the actor
/// step needs Q1 only): target actor + target critics + critics forward, critics backward (dX
/// and dW, 2×), and every `policy_delay` steps actor forward, critic forward, critic dX and
/// actor backward. Elementwise work, the loss and the k-NN query are not counted.
pub fn update_flops(cfg: &Config, obs_dim: i64, act_dim: i64, batch: i64) -> f64 {
    let mlp = |input: i64, hidden: &[i64], out: i64| -> f64 {
        let mut dims = vec![input];
        dims.extend_from_slice(hidden);
        dims.push(out);
        dims.windows(2).map(|w| 2.0 * (batch * w[0] * w[1]) as f64).sum()
    };
    let actor = mlp(obs_dim, &cfg.actor.hidden, act_dim);
    // A forward pass costs 1, a forward and backward 3 (the weight and input gradients).
    let twin = 2.0 * mlp(obs_dim + act_dim, &cfg.critic.hidden, 1);
    match cfg.algo {
        Algo::Bc => 3.0 * actor,
        // Target twin forward, V(s') forward, V(s) and the twin forward + backward, the actor's
        // forward + backward (agents::iql).
        Algo::Iql => 4.0 * twin + 4.0 * mlp(obs_dim, &cfg.critic.hidden, 1) + 3.0 * actor,
        // The actor's step (its sample, the twin through the action, both ways), the target's
        // sample and twin forward, n sampled actions per state for π(·|s) and π(·|s'), and the
        // twin forward + backward on the data and on 3n sampled actions per state (agents::cql).
        Algo::Cql => {
            let n = cfg.cql().n_actions as f64;
            (4.0 + 2.0 * n) * mlp(obs_dim, &cfg.actor.hidden, 2 * act_dim) + (7.0 + 9.0 * n) * twin
        }
        algo => {
            let n_out = if algo == Algo::Td3bc { 1 } else { cfg.critic.n_quantiles };
            let critic = mlp(obs_dim + act_dim, &cfg.critic.hidden, n_out); // one member
            let critics = critic * cfg.critic.n_critics as f64;
            let actor_critic = if algo == Algo::Td3bc { critic } else { critics };
            let delayed = actor + 2.0 * actor_critic + 2.0 * actor;
            actor + 4.0 * critics + delayed / cfg.actor.policy_delay as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn update_flops_of_iql_and_cql_by_hand() {
        // Hopper sizes, batch 256, 3 × 256 hidden everywhere, n = 10 (by hand):
        //   twin critic = 2 · 2·256·(14·256 + 2·256·256 + 256·1)        = 138,149,888
        //   V           = 2·256·(11·256 + 2·256·256 + 256·1)             =  68,681,728
        //   actor (IQL) = 2·256·(11·256 + 2·256·256 + 256·3)             =  68,943,872
        //   actor (CQL, mean and log σ heads) = 2·256·(11·256 + 2·256·256 + 256·6) = 69,337,088
        //   IQL = 4·twin + 4·V + 3·actor                                  = 1,034,158,080
        //   CQL = (4 + 2·10)·actor + (7 + 9·10)·twin                      = 15,064,629,248
        let cfg = |algo: &str| {
            let yaml = format!(
                "algo: {algo}\ntask: hopper-medium-v2\nactor: {{hidden: [256, 256, 256]}}\n\
                 critic: {{n_critics: 2, n_quantiles: 1, hidden: [256, 256, 256]}}\n"
            );
            Config::from_yaml(&yaml, std::path::Path::new("t.yaml")).unwrap()
        };
        assert_eq!(update_flops(&cfg("iql"), 11, 3, 256), 1_034_158_080.0);
        assert_eq!(update_flops(&cfg("cql"), 11, 3, 256), 15_064_629_248.0);
    }

    #[test]
    fn update_flops_by_hand() {
        // TD3+BC at Hopper sizes, batch 256, policy delay 2 (by hand):
        //   actor  = 2·256·(11·256 + 256·256 + 256·3)  = 35,389,440
        //   critic = 2·256·(14·256 + 256·256 + 256·1)  = 35,520,512 per member, 2 members
        //   step   = actor + 4·critics + (3·actor + 2·critic) / 2 = 408,158,208
        let yaml = "algo: td3bc\ntask: hopper-medium-v2\n\
            actor: {hidden: [256, 256], policy_delay: 2}\ncritic: {n_critics: 2, n_quantiles: 1, hidden: [256, 256]}\n";
        let cfg = Config::from_yaml(yaml, std::path::Path::new("t.yaml")).unwrap();
        assert_eq!(update_flops(&cfg, 11, 3, 256), 408_158_208.0);
        // DARL 5 × 25 atoms, 3×256 critics: the actor step backpropagates through all critics.
        //   critic = 2·256·(14·256 + 2·256·256 + 256·25) = 72,220,672 per member, 5 members
        //   step   = 35,389,440 + 4·361,103,360 + (3·35,389,440 + 2·361,103,360) / 2 = 1,893,990,400
        let yaml = "algo: darl\ntask: hopper-medium-v2\n\
            actor: {hidden: [256, 256], policy_delay: 2}\ncritic: {n_critics: 5, n_quantiles: 25, hidden: [256, 256, 256]}\n";
        let cfg = Config::from_yaml(yaml, std::path::Path::new("t.yaml")).unwrap();
        assert_eq!(update_flops(&cfg, 11, 3, 256), 1_893_990_400.0);
    }
}
