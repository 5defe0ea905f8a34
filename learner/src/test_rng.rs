//! One test at a time draws from libtorch's global random generator.
//!
//! Why: tests run on threads of one process and `tch::manual_seed` seeds the one generator
//! they all share, so a test's "seeded" weights and minibatches would depend on what the
//! tests beside it drew meanwhile (a comparison of two gradient paths over several updates
//! then sees other numbers on some runs). Every test that makes a policy or draws random
//! tensors holds this lock for its whole body.

use std::sync::{Mutex, MutexGuard};

static GLOBAL_GENERATOR: Mutex<()> = Mutex::new(());

/// Held for a test's whole body (a test that failed holding it leaves it usable).
pub fn exclusive() -> MutexGuard<'static, ()> {
    GLOBAL_GENERATOR
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}
