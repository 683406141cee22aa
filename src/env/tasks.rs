//! Task names → environments: D4RL locomotion `-v2` names run on the MuJoCo `-v4` envs (the
//! D4RL v2 physics), Adroit `-v1` names on gymnasium-robotics with D4RL's episode lengths.
use serde::Serialize;

use super::EnvError;
use crate::scores::Family;

/// A resolved task: what to build and how to score it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Task {
    /// What the user typed (e.g. `hopper-medium-v2`, `Swimmer-v4`).
    pub name: String,
    pub env_id: String,
    pub family: Option<Family>,
    /// Overrides the env's registered limit (Adroit pen: D4RL uses 100, gymnasium-robotics 200).
    pub max_episode_steps: Option<usize>,
    /// D4RL reward fix-up for Adroit (see py/darl_env.py).
    pub adroit: Option<&'static str>,
}

pub const LOCOMOTION_DATASETS: [&str; 6] =
    ["random", "medium", "expert", "medium-replay", "medium-expert", "full-replay"];
pub const ADROIT_DATASETS: [&str; 3] = ["human", "cloned", "expert"];

fn locomotion_env(f: Family) -> &'static str {
    match f {
        Family::Hopper => "Hopper-v4",
        Family::HalfCheetah => "HalfCheetah-v4",
        Family::Walker2d => "Walker2d-v4",
        Family::Pen => "AdroitHandPen-v1",
        Family::Hammer => "AdroitHandHammer-v1",
        Family::Door => "AdroitHandDoor-v1",
        Family::Relocate => "AdroitHandRelocate-v1",
    }
}

fn is_adroit(f: Family) -> bool {
    matches!(f, Family::Pen | Family::Hammer | Family::Door | Family::Relocate)
}

/// A list of known task names for error messages.
pub fn known_tasks() -> String {
    let loco = ["hopper", "halfcheetah", "walker2d"]
        .iter()
        .map(|e| format!("{e}-{{{}}}-v2", LOCOMOTION_DATASETS.join(",")))
        .collect::<Vec<_>>();
    let adroit = format!("{{pen,hammer,door,relocate}}-{{{}}}-v1", ADROIT_DATASETS.join(","));
    format!("{}, {adroit}, bare family names (hopper, pen, …), and generated `<env>-<level>-gen-v2`", loco.join(", "))
}

/// Resolves a darl task name without consulting gymnasium. Returns `Ok(None)` when the name
/// is not a darl task (the caller may then try it as a raw gymnasium id).
pub fn resolve_known(name: &str) -> Option<Task> {
    if name == super::FakeEnv::ENV_ID {
        return Some(Task {
            name: name.to_string(),
            env_id: name.to_string(),
            family: None,
            max_episode_steps: Some(super::FakeEnv::DEFAULT_STEPS),
            adroit: None,
        });
    }
    let lower = name.to_ascii_lowercase();
    let (fam_str, rest) = match lower.split_once('-') {
        Some((f, r)) => (f, Some(r)),
        None => (lower.as_str(), None),
    };
    let family = Family::from_name(fam_str)?;
    let adroit = is_adroit(family);
    let ok = match rest {
        None => true,
        Some(r) => {
            let (dataset, version) = r.rsplit_once('-')?;
            let dataset = dataset.strip_suffix("-gen").unwrap_or(dataset);
            if adroit {
                version == "v1" && ADROIT_DATASETS.contains(&dataset)
            } else {
                version == "v2" && LOCOMOTION_DATASETS.contains(&dataset)
            }
        }
    };
    if !ok {
        return None;
    }
    Some(Task {
        name: name.to_string(),
        env_id: locomotion_env(family).to_string(),
        family: Some(family),
        max_episode_steps: match family {
            Family::Pen => Some(100),
            Family::Hammer | Family::Door | Family::Relocate => Some(200),
            _ => None,
        },
        adroit: match family {
            Family::Pen => Some("pen"),
            Family::Hammer => Some("hammer"),
            Family::Door => Some("door"),
            Family::Relocate => Some("relocate"),
            _ => None,
        },
    })
}

/// MuJoCo ids that gymnasium registers but cannot run (they need mujoco-py).
fn is_mujoco_py_id(id: &str) -> Option<String> {
    let (base, ver) = id.rsplit_once("-v")?;
    let mujoco = [
        "Ant",
        "HalfCheetah",
        "Hopper",
        "Humanoid",
        "HumanoidStandup",
        "InvertedDoublePendulum",
        "InvertedPendulum",
        "Pusher",
        "Reacher",
        "Swimmer",
        "Walker2d",
    ];
    (mujoco.contains(&base) && (ver == "2" || ver == "3")).then(|| format!("{base}-v4"))
}

/// Resolves a task name: a darl task, or any id that the installed gymnasium registers.
/// `registered` answers whether gymnasium knows an id (a closure so tests need no Python).
pub fn resolve(name: &str, registered: impl Fn(&str) -> bool) -> Result<Task, EnvError> {
    if let Some(t) = resolve_known(name) {
        return Ok(t);
    }
    if let Some(v4) = is_mujoco_py_id(name) {
        return Err(EnvError::Make {
            env_id: name.to_string(),
            detail: format!("needs mujoco-py, which gymnasium 1.x cannot run; use {v4}"),
        });
    }
    if name.contains("-v") && registered(name) {
        return Ok(Task {
            name: name.to_string(),
            env_id: name.to_string(),
            family: None,
            max_episode_steps: None,
            adroit: None,
        });
    }
    Err(EnvError::UnknownTask { name: name.to_string(), known: known_tasks() })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn none(_: &str) -> bool {
        false
    }

    #[test]
    fn locomotion_v2_maps_to_v4() {
        for (n, id) in [
            ("hopper-medium-v2", "Hopper-v4"),
            ("halfcheetah-medium-replay-v2", "HalfCheetah-v4"),
            ("walker2d-medium-expert-v2", "Walker2d-v4"),
            ("walker2d-random-gen-v2", "Walker2d-v4"),
            ("hopper", "Hopper-v4"),
        ] {
            let t = resolve(n, none).unwrap();
            assert_eq!(t.env_id, id, "{n}");
            assert!(t.family.is_some());
            assert_eq!(t.max_episode_steps, None);
        }
    }

    #[test]
    fn never_walker_v5() {
        assert_eq!(resolve("walker2d-expert-v2", none).unwrap().env_id, "Walker2d-v4");
    }

    #[test]
    fn adroit_episode_lengths_follow_d4rl() {
        let pen = resolve("pen-human-v1", none).unwrap();
        assert_eq!(pen.env_id, "AdroitHandPen-v1");
        assert_eq!(pen.max_episode_steps, Some(100));
        for n in ["hammer-cloned-v1", "door-human-v1", "relocate-expert-v1"] {
            assert_eq!(resolve(n, none).unwrap().max_episode_steps, Some(200), "{n}");
        }
    }

    #[test]
    fn raw_gym_ids_are_accepted_unscored() {
        let t = resolve("Swimmer-v4", |id| id == "Swimmer-v4").unwrap();
        assert_eq!(t.family, None);
        assert_eq!(t.env_id, "Swimmer-v4");
    }

    #[test]
    fn mujoco_py_ids_point_to_v4() {
        let e = resolve("Hopper-v3", |_| true).unwrap_err().to_string();
        assert!(e.contains("Hopper-v4"), "{e}");
    }

    #[test]
    fn unknown_names_list_known_ones() {
        for n in ["hopper-medium-v1", "ant-medium-v2", "nonsense", "pen-medium-v1"] {
            let e = resolve(n, none).unwrap_err().to_string();
            assert!(e.contains("unknown task") && e.contains("hopper-{"), "{n}: {e}");
        }
    }
}
