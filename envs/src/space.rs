//! Observation and action spaces, and the action type passed to [`crate::Env::step`].

use std::fmt;

/// A Gymnasium-style space. Only the two kinds the classic-control environments need.
#[derive(Clone, Debug, PartialEq)]
pub enum Space {
    /// Integers `0..n`.
    Discrete { n: usize },
    /// A box of `low.len()` floats, component `i` in `[low[i], high[i]]`.
    /// `low` and `high` have the same length (the shape is `(low.len(),)`).
    Box { low: Vec<f32>, high: Vec<f32> },
}

impl Space {
    /// Number of `f32`/`i64` values one element of this space takes in a flat buffer:
    /// 1 for `Discrete` (one action index), `low.len()` for `Box`.
    #[inline]
    pub fn dim(&self) -> usize {
        match self {
            Space::Discrete { .. } => 1,
            Space::Box { low, .. } => low.len(),
        }
    }

    /// Whether the space is `Discrete`.
    #[inline]
    pub fn is_discrete(&self) -> bool {
        matches!(self, Space::Discrete { .. })
    }

    /// `n` of a `Discrete(n)` (0 for a `Box`).
    #[inline]
    pub fn n(&self) -> u64 {
        match self {
            Space::Discrete { n } => *n as u64,
            Space::Box { .. } => 0,
        }
    }

    /// Whether `a` is an element of this space (`0 <= a < n`); always false for `Box`.
    #[inline]
    pub fn contains_discrete(&self, a: i64) -> bool {
        match self {
            Space::Discrete { n } => a >= 0 && (a as u64) < *n as u64,
            Space::Box { .. } => false,
        }
    }

    /// Whether `a` is an element of this space (right length, every component within its
    /// bounds, no NaN); always false for `Discrete`.
    pub fn contains_continuous(&self, a: &[f32]) -> bool {
        match self {
            Space::Discrete { .. } => false,
            Space::Box { low, high } => {
                a.len() == low.len()
                    && a.iter()
                        .zip(low.iter().zip(high))
                        .all(|(&v, (&lo, &hi))| lo <= v && v <= hi)
            }
        }
    }

    /// Whether `action` is an element of this space.
    pub fn contains(&self, action: &Action<'_>) -> bool {
        match *action {
            Action::Discrete(a) => self.contains_discrete(a),
            Action::Continuous(a) => self.contains_continuous(a),
        }
    }
}

/// `Discrete(2) (an integer in 0..=1)` or `Box(shape=(4,), low=[..], high=[..])`.
impl fmt::Display for Space {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Space::Discrete { n: 0 } => write!(f, "Discrete(0) (empty)"),
            Space::Discrete { n } => write!(f, "Discrete({n}) (an integer in 0..={})", n - 1),
            Space::Box { low, high } => {
                write!(f, "Box(shape=({},), low={low:?}, high={high:?})", low.len())
            }
        }
    }
}

/// One action, borrowed for the duration of a step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Action<'a> {
    /// For `Space::Discrete`.
    Discrete(i64),
    /// For `Space::Box`.
    Continuous(&'a [f32]),
}

/// `3` for a discrete action, `continuous [0.5, -1.0]` for a continuous one.
impl fmt::Display for Action<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Action::Discrete(a) => write!(f, "{a}"),
            Action::Continuous(a) => write!(f, "continuous {a:?}"),
        }
    }
}

/// One component of a Box action typed the way Gymnasium's `step` received it. Gymnasium does
/// not cast actions, and numpy 2 computes in the precision of what it is given (NEP 50: a
/// numpy float32 combined with a Python float stays float32, with a numpy float64 it becomes
/// float64), so the same value can step to states that differ in the last bit. The
/// continuous environments' `step_unbounded` takes one of these; [`Action::Continuous`]'s
/// `f32` values (and `VecEnv::step_continuous`'s) mean [`ActionScalar::F32`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ActionScalar {
    /// An element of a float32 array: the Box's own dtype, what `action_space.sample()` and
    /// float32 policies give.
    F32(f32),
    /// An element of a float64 array (numpy's default dtype).
    F64(f64),
    /// A Python float, e.g. an action given as a list `[0.3]` (how the committed golden
    /// episodes in `envs/golden/` were recorded).
    PyFloat(f64),
}

impl ActionScalar {
    /// The value as a float64 (exact).
    #[inline]
    pub fn value(self) -> f64 {
        match self {
            ActionScalar::F32(v) => v as f64,
            ActionScalar::F64(v) | ActionScalar::PyFloat(v) => v,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dims_and_membership() {
        let d = Space::Discrete { n: 2 };
        assert_eq!(d.dim(), 1);
        assert!(d.contains_discrete(0) && d.contains_discrete(1));
        assert!(
            !d.contains_discrete(2) && !d.contains_discrete(-1) && !d.contains_discrete(i64::MIN)
        );
        assert!(!d.contains_continuous(&[0.0]));
        let b = Space::Box {
            low: vec![-1.0, -2.0],
            high: vec![1.0, 2.0],
        };
        assert_eq!(b.dim(), 2);
        assert!(!b.contains_discrete(0));
        assert!(b.contains(&Action::Continuous(&[1.0, -2.0])));
        assert!(!b.contains(&Action::Continuous(&[1.5, 0.0])));
        assert!(!b.contains(&Action::Continuous(&[f32::NAN, 0.0])));
        assert!(!b.contains(&Action::Continuous(&[0.0])));
        assert_eq!(d.to_string(), "Discrete(2) (an integer in 0..=1)");
        assert_eq!(
            b.to_string(),
            "Box(shape=(2,), low=[-1.0, -2.0], high=[1.0, 2.0])"
        );
    }
}
