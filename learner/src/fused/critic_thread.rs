//! The critic's thread of a two-thread [`super::FusedStep`]: the critic's half of each
//! gradient step beside the actor's, and the hand-over between the two threads.

use super::{lock, AdamStep, Lent, LossScalars, Net};
use crossbeam::channel::{bounded, unbounded, Receiver, Sender, TryRecvError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the critic's thread is asked to do for one step: the minibatch size (the
/// observations are in the shared work buffer), the columns it reads, the loss's scalars.
pub(super) struct CriticJob {
    pub b: usize,
    pub returns: Lent,
    pub old_values: Lent,
    pub loss: LossScalars,
    pub measure: bool,
}

impl CriticJob {
    /// The critic's half of the job's step on `net` (on whichever thread took the job).
    pub fn run(&self, net: &Net) -> CriticDone {
        // SAFETY: the actor's thread keeps the minibatch's columns alive until it has the
        // `CriticDone` (from this thread or its own).
        let (ret, old) = unsafe {
            (
                self.returns.range(0, self.b),
                self.old_values.range(0, self.b),
            )
        };
        CriticDone {
            value_loss_sum: net.value_half(self.b, ret, old, &self.loss, self.measure),
            squared_norm: net.squared_norm(),
        }
    }
}

/// The critic's half of a step, done: its squared gradient norm and (when measured) the
/// sum of the value loss.
pub(super) struct CriticDone {
    pub squared_norm: f64,
    pub value_loss_sum: f64,
}

/// The thread that runs the critic's half of a step: for each job it is told of, it takes
/// the job from the slot (unless the actor's thread took it back first), sends back its
/// squared norm, waits for the step's Adam coefficients (none when the norm was not
/// finite), and takes that Adam step on the critic while the actor's thread goes on.
///
/// The actor's thread takes a job back when this thread has not started it by the time the
/// actor's half is done: on a machine whose second core is busy (or held back by the
/// hypervisor) a step then costs what it costs on one thread, instead of waiting for a
/// thread that is not running.
pub(super) struct CriticThread {
    /// The job of the step in progress, until one of the two threads takes it.
    pub slot: Arc<Mutex<Option<CriticJob>>>,
    /// One message per job posted; `None` once closed (which ends the thread's loop).
    pub posted: Option<Sender<()>>,
    pub done: Receiver<CriticDone>,
    pub adam: Sender<Option<AdamStep>>,
    handle: Option<std::thread::JoinHandle<()>>,
    /// Tests hold the thread off jobs, as a thread that is not running would be.
    #[cfg(test)]
    pub held: Arc<std::sync::atomic::AtomicBool>,
}

/// How long a waiting half spins before it sleeps: the other half of a step is usually a
/// few microseconds away, and a thread that sleeps takes tens of microseconds to wake;
/// between updates (milliseconds) the critic's thread sleeps.
const SPIN: Duration = Duration::from_micros(200);

/// The next message on `rx`, spinning for up to [`SPIN`] before blocking; `None` when the
/// sender is gone.
pub(super) fn wait_for<T>(rx: &Receiver<T>) -> Option<T> {
    let start = Instant::now();
    loop {
        for _ in 0..64 {
            match rx.try_recv() {
                Ok(v) => return Some(v),
                Err(TryRecvError::Disconnected) => return None,
                Err(TryRecvError::Empty) => std::hint::spin_loop(),
            }
        }
        if start.elapsed() > SPIN {
            return rx.recv().ok();
        }
    }
}

/// The job in `slot`, taken (`None` when the other thread took it).
pub(super) fn take_job(slot: &Mutex<Option<CriticJob>>) -> Option<CriticJob> {
    slot.lock().unwrap_or_else(|p| p.into_inner()).take()
}

impl CriticThread {
    pub fn start(critic: Arc<Mutex<Net>>) -> Self {
        let slot = Arc::new(Mutex::new(None));
        let (posted, posted_rx) = unbounded::<()>();
        let (done_tx, done) = bounded::<CriticDone>(1);
        let (adam, adam_rx) = bounded::<Option<AdamStep>>(1);
        let job_slot = slot.clone();
        #[cfg(test)]
        let held = Arc::new(std::sync::atomic::AtomicBool::new(false));
        #[cfg(test)]
        let held_here = held.clone();
        let handle = std::thread::Builder::new()
            .name("critic-update".into())
            .spawn(move || {
                let _guard = tch::no_grad_guard();
                while wait_for(&posted_rx).is_some() {
                    #[cfg(test)]
                    if held_here.load(std::sync::atomic::Ordering::SeqCst) {
                        continue;
                    }
                    let Some(job) = take_job(&job_slot) else {
                        continue; // taken back by the actor's thread
                    };
                    // Held until the critic's Adam is done: whoever locks it next (the next
                    // step, `settle`) sees the step finished.
                    let net = lock(&critic);
                    let sent = done_tx.send(job.run(&net));
                    let Some(step) = sent.ok().and_then(|_| wait_for(&adam_rx)) else {
                        return;
                    };
                    if let Some(step) = step {
                        net.adam(&step);
                    }
                }
            })
            .expect("starting the critic's update thread");
        Self {
            slot,
            posted: Some(posted),
            done,
            adam,
            handle: Some(handle),
            #[cfg(test)]
            held,
        }
    }
}

impl Drop for CriticThread {
    fn drop(&mut self) {
        // Both channels the thread may wait on are closed first: a step that panicked
        // between the critic's `CriticDone` and its Adam coefficients leaves the thread
        // waiting for those, and the join would wait for ever.
        drop(self.posted.take());
        let (closed, _) = bounded(1);
        drop(std::mem::replace(&mut self.adam, closed));
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
