//! D4RL normalised scores: 100 × (return − REF_MIN) / (REF_MAX − REF_MIN), per environment family.
use serde::Serialize;

/// The environment families that D4RL publishes reference returns for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Family {
    Hopper,
    HalfCheetah,
    Walker2d,
    Pen,
    Hammer,
    Door,
    Relocate,
}

impl Family {
    pub const ALL: [Family; 7] = [
        Family::Hopper,
        Family::HalfCheetah,
        Family::Walker2d,
        Family::Pen,
        Family::Hammer,
        Family::Door,
        Family::Relocate,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Family::Hopper => "hopper",
            Family::HalfCheetah => "halfcheetah",
            Family::Walker2d => "walker2d",
            Family::Pen => "pen",
            Family::Hammer => "hammer",
            Family::Door => "door",
            Family::Relocate => "relocate",
        }
    }

    pub fn from_name(s: &str) -> Option<Family> {
        Family::ALL.into_iter().find(|f| f.name() == s)
    }

    /// D4RL's (REF_MIN_SCORE, REF_MAX_SCORE): random and expert policy returns (d4rl/infos.py).
    pub fn reference(self) -> (f64, f64) {
        match self {
            Family::Hopper => (-20.272305, 3234.3),
            Family::HalfCheetah => (-280.178953, 12135.0),
            Family::Walker2d => (1.629008, 4592.3),
            Family::Pen => (96.262799, 3076.8331017826877),
            Family::Hammer => (-274.856578, 12794.134825156867),
            Family::Door => (-56.512833, 2880.5693087298737),
            Family::Relocate => (-6.425911, 4233.877797728884),
        }
    }

    /// Normalised score of one episode's return.
    pub fn normalize(self, ret: f64) -> f64 {
        let (lo, hi) = self.reference();
        100.0 * (ret - lo) / (hi - lo)
    }
}

/// Mean and population std (ddof = 0, as numpy's default that D4RL/CORL report).
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// Summary of a set of episode returns: raw mean/std and, with a family, the mean/std of the
/// per-episode normalised scores (the std is that of the scaled returns, never shifted).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ScoreSummary {
    pub return_mean: f64,
    pub return_std: f64,
    pub score_mean: Option<f64>,
    pub score_std: Option<f64>,
}

pub fn summarize(returns: &[f64], family: Option<Family>) -> ScoreSummary {
    let (return_mean, return_std) = mean_std(returns);
    let (score_mean, score_std) = match family {
        Some(f) => {
            let scores: Vec<f64> = returns.iter().map(|&r| f.normalize(r)).collect();
            let (m, s) = mean_std(&scores);
            (Some(m), Some(s))
        }
        None => (None, None),
    };
    ScoreSummary { return_mean, return_std, score_mean, score_std }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn references_map_to_zero_and_hundred() {
        for f in Family::ALL {
            let (lo, hi) = f.reference();
            assert!(f.normalize(lo).abs() < 1e-12, "{f:?}");
            assert!((f.normalize(hi) - 100.0).abs() < 1e-9, "{f:?}");
        }
    }

    #[test]
    fn hopper_golden_value() {
        // 100 * (1000 - (-20.272305)) / (3234.3 - (-20.272305)) = 31.3488...
        let s = Family::Hopper.normalize(1000.0);
        assert!((s - 31.348_88).abs() < 1e-3, "{s}");
    }

    #[test]
    fn std_is_of_scaled_returns_not_shifted() {
        let rets = [100.0, 300.0];
        let s = summarize(&rets, Some(Family::HalfCheetah));
        let (lo, hi) = Family::HalfCheetah.reference();
        let scale = 100.0 / (hi - lo);
        assert!((s.return_std - 100.0).abs() < 1e-12);
        assert!((s.score_std.unwrap() - 100.0 * scale).abs() < 1e-12);
        assert!((s.score_mean.unwrap() - Family::HalfCheetah.normalize(200.0)).abs() < 1e-12);
    }

    #[test]
    fn unknown_family_has_no_score() {
        let s = summarize(&[1.0, 2.0, 3.0], None);
        assert_eq!(s.score_mean, None);
        assert!((s.return_mean - 2.0).abs() < 1e-12);
        assert!((s.return_std - (2.0f64 / 3.0).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn names_round_trip() {
        for f in Family::ALL {
            assert_eq!(Family::from_name(f.name()), Some(f));
        }
        assert_eq!(Family::from_name("ant"), None);
    }
}
