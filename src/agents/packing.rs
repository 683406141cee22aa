//! Tests: packed members train exactly as single runs, and their checkpoints hold only their own
//! data (the `Pack` the members come in is checked by `config::Pack`).
use super::*;
use tch::Kind;

/// Serialises the tests here that draw from torch's global generator after seeding it.
static SEED_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn pack(cfgs: &[Config]) -> Pack {
    Pack::new(cfgs.to_vec()).unwrap()
}

fn cfg(yaml: &str) -> Config {
    let mut text =
        format!("task: hopper-medium-v2\ntrain: {{steps: 30, batch_size: 32}}\nactor: {{hidden: [16, 16]}}\n{yaml}");
    if !yaml.contains("critic:") {
        text.push_str("critic: {n_critics: 3, n_quantiles: 5, hidden: [16, 16]}\n");
    }
    if !yaml.contains("truncation:") {
        text.push_str("truncation: {c_min: 1, c_max: 8}\n");
    }
    Config::from_yaml(&text, std::path::Path::new("t.yaml")).unwrap()
}

/// Members of a packed agent train exactly as single runs: after 30 updates every tensor
/// of every member's checkpoint state is bit-identical to its single run's, and the logged
/// stats agree. Members differ in seed, algo (darl / tqc / n-darl), η and the query point.
fn check(cfgs: &[Config]) {
    let cpu = (Kind::Float, Device::Cpu);
    let (m, od, ad, b) = (3000i64, 5i64, 2i64, 32i64);
    let s = Tensor::randn([m, od], cpu);
    let a = Tensor::randn([m, ad], cpu) * 0.1; // narrow behaviour: fresh policies are partly OOD
    let reward = Tensor::randn([m], cpu);
    let mut packed = build(&pack(cfgs), od, ad, 1.0, &s, &a, Device::Cpu).unwrap();
    assert_eq!(packed.members(), cfgs.len());
    // Each single run starts from its member's state (the global torch generator is
    // shared with tests on other threads; the CLI test checks the start itself).
    let mut singles: Vec<Box<dyn Agent>> = cfgs
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let mut one = build(&Pack::single(c.clone()), od, ad, 1.0, &s, &a, Device::Cpu).unwrap();
            one.load_state(0, &packed.state(i).into_iter().collect()).unwrap();
            one
        })
        .collect();
    let start: BTreeMap<String, Tensor> = packed.state(0).into_iter().map(|(k, t)| (k, t.copy())).collect();
    let mut drop_means = Vec::new();
    for step in 1..=30u64 {
        let parts: Vec<Batch> = (0..cfgs.len())
            .map(|i| {
                let idx = Tensor::randint(m, [b], (Kind::Int64, Device::Cpu));
                Batch {
                    obs: s.index_select(0, &idx),
                    actions: a.index_select(0, &idx),
                    reward: reward.index_select(0, &idx) * (i + 1) as f64,
                    next_obs: s.index_select(0, &idx.roll([1], [0])),
                    terminal: (Tensor::rand([b], cpu) * 0.0 + 0.0),
                    noise: Tensor::randn([b, ad], cpu),
                }
            })
            .collect();
        let log = step % 5 == 0;
        let mut single_stats = Vec::new();
        for (one, p) in singles.iter_mut().zip(&parts) {
            let copy = Batch::concat(vec![Batch {
                obs: p.obs.copy(),
                actions: p.actions.copy(),
                reward: p.reward.copy(),
                next_obs: p.next_obs.copy(),
                terminal: p.terminal.copy(),
                noise: p.noise.copy(),
            }]);
            single_stats.push(one.update(&copy, step, log));
        }
        let packed_stats = packed.update(&Batch::concat(parts), step, log);
        if log {
            let ps = packed_stats.unwrap();
            drop_means.push(ps[0].drop_mean);
            for (i, st) in single_stats.into_iter().enumerate() {
                let st = &st.unwrap()[0];
                for (name, x, y) in [
                    ("critic_loss", st.critic_loss, ps[i].critic_loss),
                    ("actor_loss", st.actor_loss, ps[i].actor_loss),
                    ("q_mean", st.q_mean, ps[i].q_mean),
                    ("drop_mean", st.drop_mean, ps[i].drop_mean),
                    ("u_p95", st.u_p95, ps[i].u_p95),
                ] {
                    assert!(x == y || (x.is_nan() && y.is_nan()), "member {i} step {step} {name}: {x} vs {y}");
                }
            }
        }
    }
    for (i, one) in singles.iter().enumerate() {
        let want: BTreeMap<String, Tensor> = one.state(0).into_iter().collect();
        let got: BTreeMap<String, Tensor> = packed.state(i).into_iter().collect();
        assert_eq!(want.keys().collect::<Vec<_>>(), got.keys().collect::<Vec<_>>());
        for (k, w) in &want {
            assert!(w.equal(&got[k]), "member {i}: {k} differs from the single run's");
        }
        let a0 = one.actor(0).vs.variables()["actor.l0.weight"].shallow_clone();
        assert_eq!(a0.size(), vec![16, od]);
    }
    // Not vacuous: training moved the weights, and a darl member's drop counts adapted.
    let end: BTreeMap<String, Tensor> = packed.state(0).into_iter().collect();
    assert!(!start["critic.critic.w0"].equal(&end["critic.critic.w0"]));
    assert!(!start["actor.actor.l0.weight"].equal(&end["actor.actor.l0.weight"]));
    if cfgs[0].algo == Algo::Darl {
        let c_min = cfgs[0].truncation.c_min as f64;
        assert!(drop_means.iter().any(|d| *d > c_min), "drop means {drop_means:?}");
    }
}

#[test]
fn packed_darl_family_members_equal_single_runs() {
    check(&[
        cfg("algo: darl\nseed: 0\ntruncation: {eta: 10.0, c_min: 1, c_max: 10}\n"),
        cfg("algo: tqc\nseed: 1\ntruncation: {eta: 10.0, c_min: 2, c_max: 2}\n"),
        cfg("algo: darl\nseed: 0\ntruncation: {eta: 100.0, c_min: 1, c_max: 12}\nuncertainty: {query: target}\n"),
        cfg("algo: n-darl\nseed: 3\n"),
    ]);
}

#[test]
fn packed_td3bc_members_equal_single_runs() {
    let td3 = "critic: {n_critics: 2, n_quantiles: 1, hidden: [16, 16]}\ntruncation: {c_min: 0, c_max: 0}\n";
    check(&[cfg(&format!("algo: td3bc\nseed: 0\n{td3}")), cfg(&format!("algo: td3bc\nseed: 5\n{td3}"))]);
}

/// A one-member packed actor draws the same initial weights as the single `Actor` from the
/// same torch seed, and its parameters come in the same order with the same shapes, so
/// Adam's `m{i}`/`v{i}` of checkpoints written by single runs (before packing) line up.
///
/// Torch's generator is global: a test on another thread that draws between the two seeded
/// constructions perturbs one of them (seen once on a 2-thread run). So the seeded pair is
/// drawn up to 5 times and one attempt must agree in every variable; a real difference in
/// order, shape or init disagrees on every attempt.
#[test]
fn a_packed_actor_is_laid_out_like_a_single_one() {
    let _guard = SEED_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let draw = || {
        tch::manual_seed(5);
        let single = Actor::new(7, 3, &[16, 16], 1.0, Device::Cpu);
        tch::manual_seed(5);
        (single, PackedActor::new(1, 7, 3, &[16, 16], 1.0, Device::Cpu))
    };
    let differing = |single: &Actor, packed: &PackedActor| -> Vec<String> {
        let member = packed.member(0).vs.variables();
        single.vs.variables().into_iter().filter(|(k, v)| !v.equal(&member[k])).map(|(k, _)| k).collect()
    };
    let mut attempts = Vec::new();
    let (single, packed) = loop {
        let (single, packed) = draw();
        let bad = differing(&single, &packed);
        if bad.is_empty() {
            break (single, packed);
        }
        attempts.push(bad);
        assert!(attempts.len() < 5, "initial weights differ on every attempt: {attempts:?}");
    };
    let shapes = |vs: &nn::VarStore| -> Vec<Vec<i64>> {
        vs.trainable_variables().iter().map(|t| t.size().into_iter().filter(|d| *d != 1).collect()).collect()
    };
    assert_eq!(shapes(&single.vs), shapes(&packed.vs));
    let x = Tensor::randn([4, 7], (Kind::Float, Device::Cpu));
    let d = (single.forward(&x) - packed.forward(&x)).abs().max().double_value(&[]);
    assert!(d < 1e-6, "{d}");
}

/// A packed member's checkpoint holds only its own data: at S = 1, 2 and 8 every member's
/// serialised state is the size of a single run's (within 1 %), and the same bytes as a
/// single run holding the same tensors. (Views of the packed tensors would carry the whole
/// pack: S² growth on disk.) The single runs load the member's state rather than redraw it
/// from a seed, so another test's draws from torch's global generator cannot interfere.
#[test]
fn member_checkpoints_are_the_size_of_a_single_run() {
    let cpu = (Kind::Float, Device::Cpu);
    let (s, a) = (Tensor::randn([500, 5], cpu), Tensor::randn([500, 2], cpu));
    let path = std::path::Path::new("model.pt");
    let bytes = |t: &[(String, Tensor)]| crate::checkpoint::tensors_to_bytes(t, path).unwrap();
    let seeds: Vec<Config> = (0..8).map(|i| cfg(&format!("algo: darl\nseed: {i}\n"))).collect();
    for n in [1usize, 2, 8] {
        let packed = build(&pack(&seeds[..n]), 5, 2, 1.0, &s, &a, Device::Cpu).unwrap();
        for (i, c) in seeds.iter().enumerate().take(n) {
            let state = packed.state(i);
            let mut single = build(&Pack::single(c.clone()), 5, 2, 1.0, &s, &a, Device::Cpu).unwrap();
            single.load_state(0, &state.iter().map(|(k, t)| (k.clone(), t.shallow_clone())).collect()).unwrap();
            let (member, one) = (bytes(&state), bytes(&single.state(0)));
            let ratio = member.len() as f64 / one.len() as f64;
            assert!((ratio - 1.0).abs() < 0.01, "S = {n}, member {i}: {} bytes, single {}", member.len(), one.len());
            assert!(member == one, "S = {n}, member {i}: checkpoint bytes differ from the single run's");
        }
    }
}

#[test]
fn loading_a_mismatched_checkpoint_names_the_key() {
    let cpu = (Kind::Float, Device::Cpu);
    let (s, a) = (Tensor::randn([500, 5], cpu), Tensor::randn([500, 2], cpu));
    let small = cfg("algo: tqc\nseed: 0\ncritic: {n_critics: 2, n_quantiles: 5, hidden: [16, 16]}\ntruncation: {c_min: 1, c_max: 1}\n");
    let big = cfg("algo: tqc\nseed: 0\ntruncation: {c_min: 1, c_max: 1}\n");
    let from = build(&Pack::single(small), 5, 2, 1.0, &s, &a, Device::Cpu).unwrap();
    let mut to = build(&Pack::single(big), 5, 2, 1.0, &s, &a, Device::Cpu).unwrap();
    let t: BTreeMap<String, Tensor> = from.state(0).into_iter().collect();
    match to.load_state(0, &t) {
        Err(StateError::Shape { key, found, want }) => {
            assert!(key.starts_with("critic"), "{key}");
            assert_eq!((found[0], want[0]), (2, 3));
        }
        other => panic!("{other:?}"),
    }
    let mut partial: BTreeMap<String, Tensor> = t.iter().map(|(k, v)| (k.clone(), v.shallow_clone())).collect();
    partial.remove("actor_opt.step");
    let mut same = build(&Pack::single(cfg("algo: tqc\nseed: 0\ncritic: {n_critics: 2, n_quantiles: 5, hidden: [16, 16]}\ntruncation: {c_min: 1, c_max: 1}\n")), 5, 2, 1.0, &s, &a, Device::Cpu).unwrap();
    assert_eq!(same.load_state(0, &partial).err(), Some(StateError::Missing("actor_opt.step".into())));
}

/// `build` takes the pack as checked: the conflicts it used to check itself are refused by
/// `Pack::new`, naming the key.
#[test]
fn unpackable_runs_are_refused_by_key() {
    let bad = vec![cfg("algo: darl\nseed: 0\n"), cfg("algo: darl\nseed: 1\ncritic: {n_critics: 2, n_quantiles: 5, hidden: [16, 16]}\ntruncation: {c_min: 1, c_max: 8}\n")];
    let err = Pack::new(bad).unwrap_err().to_string();
    assert!(err.contains("critic.n_critics"), "{err}");
    let td3 =
        "algo: td3bc\ncritic: {n_critics: 2, n_quantiles: 1, hidden: [16, 16]}\ntruncation: {c_min: 0, c_max: 0}\n";
    let mixed = vec![cfg("algo: darl\nseed: 0\n"), cfg(td3)];
    let err = Pack::new(mixed).unwrap_err().to_string();
    assert!(err.contains("algo"), "{err}");
}
