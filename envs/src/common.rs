//! Small pieces the environments share: reset draws and the cold error constructors.

use rand::rngs::StdRng;
use rand::Rng;

use crate::env::EnvError;
use crate::space::Space;

/// Uniform in `[low, high)` from 53 random bits, as numpy's `uniform(low, high)` computes it
/// (`low + (high - low) * u`), rejecting the rare rounding onto `high`.
#[inline]
pub(crate) fn uniform(rng: &mut StdRng, low: f64, high: f64) -> f64 {
    loop {
        let u: f64 = rng.random(); // [0, 1)
        let v = low + (high - low) * u;
        if v < high {
            return v;
        }
    }
}

#[cold]
#[inline(never)]
pub(crate) fn invalid_action(env: &'static str, action: String, space: &Space) -> EnvError {
    EnvError::InvalidAction {
        env,
        action,
        space: space.to_string(),
    }
}

#[cold]
#[inline(never)]
pub(crate) fn needs_reset(env: &'static str) -> EnvError {
    EnvError::NeedsReset { env }
}

/// The `InvalidAction` of a continuous action `a` (one or more components) for `space`.
#[cold]
#[inline(never)]
pub(crate) fn invalid_continuous(env: &'static str, a: &[f32], space: &Space) -> EnvError {
    let action = crate::space::Action::Continuous(a).to_string();
    let space = if a.len() != space.dim() {
        format!("{space} (an action of {} component(s))", space.dim())
    } else {
        space.to_string()
    };
    EnvError::InvalidAction { env, action, space }
}
