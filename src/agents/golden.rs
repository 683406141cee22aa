//! Shared pieces of the golden tests that check an agent's updates against a PyTorch peer
//! (`bench/peer_pytorch.py` for the DARL family, `bench/peer_offline.py` for IQL and CQL).
use std::collections::BTreeMap;

use tch::{Device, Kind, Tensor};

use crate::data::Batch;

/// A minibatch of `b` dataset pairs with random rewards, 20 % terminals and smoothing
/// noise; next states are the drawn states shifted by one.
pub fn random_batch(s: &Tensor, a: &Tensor, b: i64) -> Batch {
    let cpu = (Kind::Float, Device::Cpu);
    let idx = Tensor::randint(s.size()[0], [b], (Kind::Int64, Device::Cpu));
    Batch {
        obs: s.index_select(0, &idx),
        actions: a.index_select(0, &idx),
        reward: Tensor::randn([b], cpu),
        next_obs: s.index_select(0, &idx.roll([1], [0])),
        terminal: Tensor::rand([b], cpu).lt(0.2).to_kind(Kind::Float),
        noise: Tensor::randn([b, a.size()[1]], cpu),
    }
}

/// Appends update `step`'s minibatch (and `extra` tensors) to the peer's input as
/// `b{step}.{field}`.
pub fn push_batch(npz: &mut Vec<(String, Tensor)>, step: u64, batch: &Batch, extra: &[(&str, &Tensor)]) {
    let fields = [
        ("obs", &batch.obs),
        ("actions", &batch.actions),
        ("reward", &batch.reward),
        ("next_obs", &batch.next_obs),
        ("terminal", &batch.terminal),
    ];
    for (f, t) in fields.iter().chain(extra) {
        npz.push((format!("b{step}.{f}"), t.copy()));
    }
}

/// Runs `bench/SCRIPT MODE IN OUT` on the tensors and returns its weights.
pub fn run_peer(script: &str, mode: &str, npz: &[(String, Tensor)]) -> BTreeMap<String, Tensor> {
    let dir = tempfile::tempdir().unwrap();
    let (inp, out) = (dir.path().join("in.npz"), dir.path().join("out.npz"));
    Tensor::write_npz(&npz.iter().map(|(k, t)| (k.as_str(), t)).collect::<Vec<_>>(), &inp).unwrap();
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("bench").join(script);
    let o = std::process::Command::new(crate::python::interpreter())
        .arg(&script)
        .arg(mode)
        .args([&inp, &out])
        .output()
        .expect("run the .venv interpreter");
    assert!(o.status.success(), "peer {mode}: {}", String::from_utf8_lossy(&o.stderr));
    Tensor::read_npz(&out).unwrap().into_iter().collect()
}

/// Every weight's total update (end − start) equals the peer's within 0.1 % of the step plus
/// 4 float32 ulps of the weight, and every weight moved.
pub fn assert_updates_match(
    start: &BTreeMap<String, Tensor>,
    end: &BTreeMap<String, Tensor>,
    peer: &BTreeMap<String, Tensor>,
) {
    assert_eq!(peer.keys().collect::<Vec<_>>(), end.keys().collect::<Vec<_>>());
    for (k, ours) in end {
        // Compare the updates themselves (end − start), so the check is as tight as the
        // steps are small: Adam moves a weight by ~lr per step.
        let (d_ours, d_peer) = (ours - &start[k], &peer[k] - &start[k]);
        let moved = d_ours.abs().max().double_value(&[]);
        let diff = (&d_ours - &d_peer).abs().max().double_value(&[]);
        // Tolerance: 0.1 % of the step, plus a few float32 ulps of the weights themselves.
        let ulps = 4.0 * f32::EPSILON as f64 * ours.abs().max().double_value(&[]);
        assert!(moved > 0.0, "{k} did not move");
        assert!(diff <= 1e-3 * moved + ulps, "{k}: update differs from PyTorch's by {diff:e} (moved {moved:e})");
    }
}

/// Whether some weight's update differs from the peer's by more than [`assert_updates_match`]
/// allows: the peer run with one setting changed must land here, or the check is blind to it.
pub fn updates_differ(
    start: &BTreeMap<String, Tensor>,
    end: &BTreeMap<String, Tensor>,
    peer: &BTreeMap<String, Tensor>,
) -> bool {
    end.iter().any(|(k, ours)| {
        let (d_ours, d_peer) = (ours - &start[k], &peer[k] - &start[k]);
        let moved = d_ours.abs().max().double_value(&[]);
        let diff = (&d_ours - &d_peer).abs().max().double_value(&[]);
        diff > 1e-3 * moved + 4.0 * f32::EPSILON as f64 * ours.abs().max().double_value(&[])
    })
}

/// The weights of a single-run agent (no optimiser state, no stats, not the evaluation policy
/// IQL and CQL derive from their actor), as copies.
pub fn weights(agent: &dyn crate::agents::Agent) -> BTreeMap<String, Tensor> {
    let policy = format!("{}.", crate::agents::POLICY_PREFIX);
    let is_weight = |k: &str| !k.contains("_opt.") && !k.starts_with("stats.") && !k.starts_with(&policy);
    agent.state(0).into_iter().filter(|(k, _)| is_weight(k)).map(|(k, t)| (k, t.copy())).collect()
}

/// The npz input of a peer run: the weights, the settings as `h.NAME` scalars, and each
/// update's minibatch (noise included) as `b{step}.{field}`.
pub fn peer_input(
    start: &BTreeMap<String, Tensor>,
    settings: &[(&str, f64)],
    batches: &[Batch],
) -> Vec<(String, Tensor)> {
    let mut npz: Vec<(String, Tensor)> = start.iter().map(|(k, t)| (k.clone(), t.shallow_clone())).collect();
    npz.extend(settings.iter().map(|(k, v)| (format!("h.{k}"), Tensor::from(*v))));
    for (i, b) in batches.iter().enumerate() {
        push_batch(&mut npz, i as u64 + 1, b, &[("noise", &b.noise)]);
    }
    npz
}

/// `npz` with setting `key` replaced by `value`.
pub fn with_setting(npz: &[(String, Tensor)], key: &str, value: f64) -> Vec<(String, Tensor)> {
    let name = format!("h.{key}");
    assert!(npz.iter().any(|(k, _)| *k == name), "no setting {key}");
    npz.iter().map(|(k, t)| (k.clone(), if *k == name { Tensor::from(value) } else { t.shallow_clone() })).collect()
}
