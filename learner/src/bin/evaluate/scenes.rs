//! One scene per environment, drawn from the environment's float64 state, and the GIF of a
//! whole episode in real time.

#[path = "scenes/acrobot.rs"]
pub mod acrobot;
#[path = "scenes/cartpole.rs"]
pub mod cartpole;
#[path = "scenes/mountain_car.rs"]
pub mod mountain_car;
#[path = "scenes/pendulum.rs"]
pub mod pendulum;

use crate::canvas::{frame_delays, frame_steps, write_gif, Canvas};
use crate::episode::Episode;
use anyhow::{bail, Result};
use std::path::Path;

/// What a frame shows.
pub struct Frame<'a> {
    /// The environment's state (`state()`).
    pub state: &'a [f64],
    /// The action that led to this state (none for the reset state), as the environment
    /// took it: an index, or the clipped components.
    pub action: Option<&'a [f32]>,
}

/// A renderer of one environment.
pub trait Scene {
    /// `(width, height)` in pixels.
    fn size(&self) -> (usize, usize);
    /// Seconds of one step, for real-time playback.
    fn dt(&self) -> f64;
    /// Steps between frames.
    fn steps_per_frame(&self) -> usize {
        1
    }
    /// Draws `frame` on the cleared canvas (the progress bar is drawn by the caller).
    fn draw(&self, canvas: &mut Canvas, frame: &Frame);
}

/// The scene of `env_id` and its time limit.
pub fn scene_for(env_id: &str) -> Result<(Box<dyn Scene>, usize)> {
    use proxima_envs as e;
    Ok(match env_id {
        e::CartPole::ID => (
            Box::new(cartpole::CartPoleScene),
            e::cartpole::MAX_EPISODE_STEPS as usize,
        ),
        e::Acrobot::ID => (
            Box::new(acrobot::AcrobotScene),
            e::acrobot::MAX_EPISODE_STEPS as usize,
        ),
        e::MountainCar::ID => (
            Box::new(mountain_car::MountainCarScene::discrete()),
            e::mountain_car::MAX_EPISODE_STEPS as usize,
        ),
        e::MountainCarContinuous::ID => (
            Box::new(mountain_car::MountainCarScene::continuous()),
            e::mountain_car_continuous::MAX_EPISODE_STEPS as usize,
        ),
        e::Pendulum::ID => (
            Box::new(pendulum::PendulumScene),
            e::pendulum::MAX_EPISODE_STEPS as usize,
        ),
        other => bail!("no renderer for {other}"),
    })
}

/// Writes `episode` as a looping animated GIF in real time; returns the number of frames.
pub fn write_episode_gif(path: &Path, episode: &Episode) -> Result<usize> {
    let (scene, max_steps) = scene_for(&episode.env_id)?;
    let steps = frame_steps(episode.states.len(), scene.steps_per_frame());
    let delays = frame_delays(&steps, scene.dt());
    write_gif(path, scene.size(), &steps, &delays, |canvas, step| {
        canvas.progress(step, max_steps);
        let frame = Frame {
            state: &episode.states[step],
            action: step
                .checked_sub(1)
                .and_then(|k| episode.actions.get(k))
                .map(|a| &a[..]),
        };
        scene.draw(canvas, &frame);
    })?;
    Ok(steps.len())
}

/// Draws one frame of `env_id` into a new canvas (for the scenes' tests).
#[cfg(test)]
pub fn draw_one(env_id: &str, state: &[f64], action: Option<&[f32]>) -> Canvas {
    let (scene, _) = scene_for(env_id).unwrap();
    let (w, h) = scene.size();
    let mut c = Canvas::new(w, h);
    scene.draw(&mut c, &Frame { state, action });
    c
}
