//! The knob table's machinery: each config key is declared once, in a [`section!`] of
//! `sections.rs`, with its doc, default, range ([`Check`]), pack rule ([`PackRule`]) and, where
//! it is left out of `config.yaml` at its default, the predicate that says so. The section
//! structs, their `Default`s, the range checks ([`check_ranges`]), the pack-conflict list and the
//! docs that errors quote ([`knob`]) all come from that one declaration.

/// A knob's allowed values (ints are compared as f64; NaN fails every bound).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Check {
    /// Every value its type can hold.
    Any,
    /// ≥ the bound.
    AtLeast(f64),
    /// > the bound.
    Above(f64),
    /// Finite and ≥ the bound.
    FiniteAtLeast(f64),
    /// In (lo, hi].
    OpenClosed(f64, f64),
    /// In (lo, hi).
    Open(f64, f64),
    /// In [lo, hi).
    ClosedOpen(f64, f64),
    /// Exactly this value.
    Exactly(f64),
    /// A list of layer widths: at least one, each ≥ 1.
    Widths,
}

impl Check {
    /// Why `v` is out of range (`None` when it is in).
    fn number(self, v: f64) -> Option<String> {
        let ok = match self {
            Check::Any | Check::Widths => true,
            Check::AtLeast(lo) => v >= lo,
            Check::Above(lo) => v > lo,
            Check::FiniteAtLeast(lo) => v.is_finite() && v >= lo,
            Check::OpenClosed(lo, hi) => v > lo && v <= hi,
            Check::Open(lo, hi) => v > lo && v < hi,
            Check::ClosedOpen(lo, hi) => v >= lo && v < hi,
            Check::Exactly(x) => v == x,
        };
        (!ok).then(|| format!("must be {}, got {v}", self.describe()))
    }

    /// The range in words, as errors and `darl train --help`-style listings show it.
    pub fn describe(self) -> String {
        match self {
            Check::Any => "any value of its type".into(),
            Check::AtLeast(lo) => format!("≥ {lo}"),
            Check::Above(lo) => format!("> {lo}"),
            Check::FiniteAtLeast(lo) => format!("≥ {lo} and finite"),
            Check::OpenClosed(lo, hi) => format!("in ({lo}, {hi}]"),
            Check::Open(lo, hi) => format!("in ({lo}, {hi})"),
            Check::ClosedOpen(lo, hi) => format!("in [{lo}, {hi})"),
            Check::Exactly(x) => format!("exactly {x}"),
            Check::Widths => "≥ 1 layer width, each ≥ 1".into(),
        }
    }
}

/// Whether packed members (one process, one model) may differ in a knob.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PackRule {
    /// Every member must hold the same value (a shared shape or schedule).
    Same,
    /// Each member may hold its own (its truncation, its own estimator).
    MayDiffer,
}

/// One config key as the table declares it.
#[derive(Debug)]
pub struct Knob {
    /// `section.field`, as `--set` and errors name it.
    pub key: &'static str,
    /// The field's doc comment, lines joined.
    pub doc: &'static str,
    pub check: Check,
    pub pack: PackRule,
}

impl Knob {
    /// The doc as one trimmed sentence run (doc comment lines joined by spaces).
    pub fn doc_text(&self) -> String {
        self.doc.split_whitespace().collect::<Vec<_>>().join(" ")
    }
}

/// A value a [`Check`] can judge.
pub trait Checked {
    fn violation(&self, check: Check) -> Option<String>;
}

macro_rules! checked_numbers {
    ($($t:ty),*) => {$(
        impl Checked for $t {
            fn violation(&self, check: Check) -> Option<String> {
                check.number(*self as f64)
            }
        }
    )*};
}
checked_numbers!(u64, i64, usize, f64);

impl Checked for Vec<i64> {
    fn violation(&self, check: Check) -> Option<String> {
        match check {
            Check::Widths if self.is_empty() || self.iter().any(|&h| h < 1) => {
                Some(format!("needs ≥ 1 positive layer width, got {self:?}"))
            }
            _ => None,
        }
    }
}

/// Flags and choices: every value their type parses to is valid.
macro_rules! checked_any {
    ($($t:ty),*) => {$(
        impl Checked for $t {
            fn violation(&self, _check: Check) -> Option<String> {
                None
            }
        }
    )*};
}
checked_any!(
    bool,
    super::Precision,
    super::TimeLimits,
    super::LossNorm,
    super::DropRule,
    super::FeatureNetKind,
    super::Calibration,
    super::QueryPoint
);

/// A config section declared by the knob table.
pub trait Section {
    /// Its knobs in declaration (and serialisation) order.
    const KNOBS: &'static [Knob];
    /// Its values in the same order.
    fn values(&self) -> Vec<&dyn Checked>;
}

/// The first knob of `s` whose value is out of its range, and why.
pub fn check_ranges<S: Section>(s: &S) -> Result<(), (&'static Knob, String)> {
    for (knob, v) in S::KNOBS.iter().zip(s.values()) {
        if let Some(why) = v.violation(knob.check) {
            return Err((knob, why));
        }
    }
    Ok(())
}

/// Declares a config section: the struct (with `deny_unknown_fields` and section-wide
/// defaults), its `Default`, and its [`Section`] table. One line per knob:
///
/// ```text
/// /// Doc.
/// field: Type = default, Check, PackRule [, skip = "predicate"];
/// ```
///
/// `skip` leaves the field out of `config.yaml` where the predicate holds (its default), so the
/// resolved configs of runs made before the knob existed read back byte-identically.
macro_rules! section {
    (
        $(#[doc = $sdoc:literal])*
        $name:ident in $prefix:literal {
            $(
                $(#[doc = $doc:literal])*
                $field:ident : $ty:ty = $default:expr, $check:expr, $pack:ident $(, skip = $skip:literal)? ;
            )*
        }
    ) => {
        $(#[doc = $sdoc])*
        #[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct $name {
            $(
                $(#[doc = $doc])*
                $(#[serde(skip_serializing_if = $skip)])?
                pub $field: $ty,
            )*
        }

        impl Default for $name {
            fn default() -> Self {
                $name { $($field: $default,)* }
            }
        }

        impl $crate::config::knobs::Section for $name {
            const KNOBS: &'static [$crate::config::knobs::Knob] = &[$(
                $crate::config::knobs::Knob {
                    key: concat!($prefix, ".", stringify!($field)),
                    doc: concat!($($doc, "\n",)*),
                    check: $check,
                    pack: $crate::config::knobs::PackRule::$pack,
                },
            )*];

            fn values(&self) -> Vec<&dyn $crate::config::knobs::Checked> {
                vec![$(&self.$field as &dyn $crate::config::knobs::Checked,)*]
            }
        }
    };
}
pub(crate) use section;

/// Every knob of every section, in `config.yaml` order.
pub fn all() -> impl Iterator<Item = &'static Knob> {
    use super::*;
    [
        TrainConfig::KNOBS,
        ActorConfig::KNOBS,
        CriticConfig::KNOBS,
        TruncationConfig::KNOBS,
        UncertaintyConfig::KNOBS,
        IqlConfig::KNOBS,
        CqlConfig::KNOBS,
    ]
    .into_iter()
    .flatten()
}

/// The knob with this key (`section.field`), if the table declares it.
pub fn knob(key: &str) -> Option<&'static Knob> {
    all().find(|k| k.key == key)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every knob has a doc, a unique key, and a default inside its own range.
    #[test]
    fn every_knob_is_documented_unique_and_defaults_in_range() {
        use super::super::*;
        let keys: Vec<&str> = all().map(|k| k.key).collect();
        assert!(keys.len() >= 60, "{}", keys.len());
        for k in all() {
            assert!(!k.doc_text().is_empty(), "{} has no doc", k.key);
            assert_eq!(keys.iter().filter(|o| **o == k.key).count(), 1, "{} declared twice", k.key);
        }
        check_ranges(&TrainConfig::default()).unwrap();
        check_ranges(&ActorConfig::default()).unwrap();
        check_ranges(&CriticConfig::default()).unwrap();
        check_ranges(&TruncationConfig::default()).unwrap();
        check_ranges(&UncertaintyConfig::default()).unwrap();
        check_ranges(&IqlConfig::default()).unwrap();
        check_ranges(&CqlConfig::default()).unwrap();
    }

    /// Each check refuses just outside its bound and accepts on it (NaN never passes).
    #[test]
    fn checks_bound_where_they_say() {
        assert!(Check::AtLeast(1.0).number(1.0).is_none() && Check::AtLeast(1.0).number(0.0).is_some());
        assert!(Check::Above(0.0).number(0.0).is_some() && Check::Above(0.0).number(1e-9).is_none());
        assert!(Check::OpenClosed(0.0, 1.0).number(1.0).is_none() && Check::OpenClosed(0.0, 1.0).number(0.0).is_some());
        assert!(Check::Open(0.0, 1.0).number(1.0).is_some() && Check::ClosedOpen(0.0, 1.0).number(0.0).is_none());
        assert!(Check::FiniteAtLeast(0.0).number(f64::INFINITY).is_some());
        for c in [Check::AtLeast(0.0), Check::Above(0.0), Check::OpenClosed(0.0, 1.0), Check::Exactly(8.0)] {
            assert!(c.number(f64::NAN).is_some(), "{c:?} passed NaN");
        }
        assert!(
            vec![256i64, 0].violation(Check::Widths).is_some() && Vec::<i64>::new().violation(Check::Widths).is_some()
        );
        assert_eq!(Check::AtLeast(1.0).number(0.0).unwrap(), "must be ≥ 1, got 0");
    }
}
