//! The pack rule, checked once: which runs may train as members of one process
//! ([`Pack::new`]). `train::plan` builds the [`Pack`]; `agents::build` takes it as given.
use super::{differing_keys, knob, Algo, Config, PackRule};

/// Runs that train as one packed process (one member: a single run), in member order.
/// Only [`Pack::new`] makes one, so every `Pack` has passed the pack rule: its members differ
/// only where packing allows ([`Config::pack_conflicts`]) and, when there are several, their
/// algorithm packs ([`Algo::packs`]).
#[derive(Debug, Clone)]
pub struct Pack {
    members: Vec<Config>,
}

/// Why runs cannot train in one process. `first` and `other` are member indices.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PackError {
    #[error("no runs to train")]
    Empty,
    #[error("runs {first} and {other} cannot be packed: they differ in {keys}")]
    Conflict { first: usize, other: usize, keys: String },
    #[error("{0} runs cannot be packed (train them one at a time: --pack 1)")]
    NoPacking(&'static str),
}

impl Pack {
    /// Checks the pack rule on `members` (member 0 against every other).
    pub fn new(members: Vec<Config>) -> Result<Pack, PackError> {
        let first = members.first().ok_or(PackError::Empty)?;
        for (i, c) in members.iter().enumerate().skip(1) {
            let conflicts = first.pack_conflicts(c);
            if !conflicts.is_empty() {
                return Err(PackError::Conflict { first: 0, other: i, keys: conflicts.join(", ") });
            }
        }
        if members.len() > 1 && !first.algo.packs() {
            return Err(PackError::NoPacking(first.algo.name()));
        }
        Ok(Pack { members })
    }

    /// One run alone: always a valid pack.
    pub fn single(cfg: Config) -> Pack {
        Pack { members: vec![cfg] }
    }

    /// The members' configs, in member order (never empty).
    pub fn configs(&self) -> &[Config] {
        &self.members
    }

    /// Member 0's config: the shared hyperparameters are read from it.
    pub fn first(&self) -> &Config {
        &self.members[0]
    }

    pub fn len(&self) -> usize {
        self.members.len()
    }

    /// Never true (a pack has at least one member); for clippy's `len_without_is_empty`.
    pub fn is_empty(&self) -> bool {
        self.members.is_empty()
    }
}

impl Algo {
    /// Whether several runs of this algorithm can train as one packed model (the TD3-style
    /// actor-critics); bc, iql and cql train one run per process.
    pub fn packs(self) -> bool {
        matches!(self, Algo::Darl | Algo::NDarl | Algo::Tqc | Algo::Td3bc)
    }
}

impl Config {
    /// Why this run and `other` cannot train as members of one packed process: the config
    /// keys in which they differ, other than those packing allows to differ: seed, label, the
    /// knobs the table marks [`PackRule::MayDiffer`] (truncation, uncertainty), and the algorithm
    /// among darl / tqc / n-darl. Empty = packable.
    pub fn pack_conflicts(&self, other: &Config) -> Vec<String> {
        differing_keys(&self.to_yaml(), &other.to_yaml())
            .into_iter()
            .filter(|k| match k.as_str() {
                "seed" | "label" => false,
                "algo" => !(self.algo.distributional() && other.algo.distributional()),
                // A whole section present in one and absent in the other (iql:, cql:).
                k => knob(k).is_none_or(|knob| knob.pack == PackRule::Same),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn cfg(yaml: &str) -> Config {
        Config::from_yaml(&format!("task: hopper-medium-v2\n{yaml}"), Path::new("t.yaml")).unwrap()
    }

    /// Seeds and the darl-family algorithm may differ; a batch size may not; bc never packs,
    /// and a lone bc run is still a pack of one.
    #[test]
    fn the_pack_rule_names_the_member_and_key() {
        let ok = Pack::new(vec![
            cfg("algo: darl\nseed: 0\n"),
            cfg("algo: tqc\nseed: 1\ntruncation: {c_min: 10, c_max: 10}\n"),
        ])
        .unwrap();
        assert_eq!(ok.len(), 2);
        assert_eq!(ok.first().seed, 0);
        let err =
            Pack::new(vec![cfg("algo: darl\n"), cfg("algo: darl\n"), cfg("algo: darl\ntrain: {batch_size: 64}\n")])
                .unwrap_err();
        assert_eq!(err, PackError::Conflict { first: 0, other: 2, keys: "train.batch_size".into() });
        let bc = Pack::new(vec![cfg("algo: bc\nseed: 0\n"), cfg("algo: bc\nseed: 1\n")]).unwrap_err();
        assert_eq!(bc, PackError::NoPacking("bc"));
        assert_eq!(Pack::new(vec![cfg("algo: bc\n")]).unwrap().len(), 1);
        assert_eq!(Pack::new(Vec::new()).unwrap_err(), PackError::Empty);
    }
}
