//! CartPole-v1: the track with its ±2.4 m limits, the cart, the pole.

use super::{Frame, Scene};
use crate::canvas::{Canvas, BODY, GOAL, GROUND, JOINT, ROD};

pub const WIDTH: usize = 600;
pub const HEIGHT: usize = 400;
/// Pixels per metre: [-2.4, 2.4] (where the episode terminates) spans the width less margins.
pub const SCALE: f64 = (WIDTH as f64 - 60.0) / (2.0 * proxima_envs::cartpole::X_THRESHOLD);
pub const CART_W: f64 = 50.0;
pub const CART_H: f64 = 30.0;
/// Centre line of the cart.
pub const CART_Y: f64 = 290.0;
/// The pole is 1 m long (CartPole's half-length is 0.5 m) and 10 px thick.
pub const POLE_LEN: f64 = SCALE * 2.0 * proxima_envs::cartpole::LENGTH;
pub const POLE_W: f64 = 10.0;
/// Two steps of 0.02 s (tau) a frame: 4/100 s, real time (50 steps per second).
pub const STEPS_PER_FRAME: usize = 2;

pub struct CartPoleScene;

/// Screen x of the track position `x` (metres).
pub fn screen_x(x: f64) -> f64 {
    WIDTH as f64 / 2.0 + x * SCALE
}

impl Scene for CartPoleScene {
    fn size(&self) -> (usize, usize) {
        (WIDTH, HEIGHT)
    }
    fn dt(&self) -> f64 {
        proxima_envs::cartpole::TAU
    }
    fn steps_per_frame(&self) -> usize {
        STEPS_PER_FRAME
    }

    /// The track with its limits, the cart at `x`, the pole at angle `theta` (radians from
    /// upright, positive leaning right).
    fn draw(&self, c: &mut Canvas, f: &Frame) {
        let (x, theta) = (f.state[0], f.state[2]);
        let track_y = CART_Y + CART_H / 2.0;
        c.fill_rect(0.0, track_y, WIDTH as f64, track_y + 2.0, GROUND);
        let limit = proxima_envs::cartpole::X_THRESHOLD;
        for lx in [-limit, limit] {
            let sx = screen_x(lx);
            c.fill_rect(sx - 1.5, track_y - 40.0, sx + 1.5, track_y + 12.0, GOAL);
        }
        let cx = screen_x(x);
        c.fill_rect(
            cx - CART_W / 2.0,
            CART_Y - CART_H / 2.0,
            cx + CART_W / 2.0,
            CART_Y + CART_H / 2.0,
            BODY,
        );
        let axle = (cx, CART_Y - CART_H / 4.0);
        let tip = (
            axle.0 + POLE_LEN * theta.sin(),
            axle.1 - POLE_LEN * theta.cos(),
        );
        c.thick_line(axle, tip, POLE_W, ROD);
        c.disc(axle, POLE_W * 0.4, JOINT);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::canvas::{read_gif, LAST_FRAME_DELAY};
    use crate::episode::Episode;

    #[test]
    fn gif_frames_show_cart_and_pole() {
        // Five states: the cart moving right, the pole leaning right.
        let states: Vec<Vec<f64>> = (0..5)
            .map(|i| vec![0.3 * i as f64, 0.0, 0.05 * i as f64, 0.0])
            .collect();
        let episode = Episode::from_states("CartPole-v1", states);
        let path =
            std::env::temp_dir().join(format!("proxima-cartpole-{}.gif", std::process::id()));
        crate::scenes::write_episode_gif(&path, &episode).unwrap();
        let ((w, h), frames) = read_gif(&path);
        assert_eq!((w, h), (WIDTH as u16, HEIGHT as u16));
        // Steps 0, 2, 4: every 2nd step, 4/100 s each, the last one held longer.
        assert_eq!(frames.len(), 3);
        assert_eq!(frames[0].0, 4);
        assert_eq!(frames[2].0, LAST_FRAME_DELAY);
        let last = &frames[2].1;
        // The cart is drawn where x = 1.2 m puts it.
        let cx = screen_x(1.2) as usize;
        assert_eq!(last[CART_Y as usize * WIDTH + cx], BODY);
        // The pole leans right: its pixels above the cart lie right of the axle.
        let y = (CART_Y - CART_H / 4.0 - POLE_LEN * 0.9) as usize;
        let row = &last[y * WIDTH..(y + 1) * WIDTH];
        let pole_x: Vec<usize> = (0..WIDTH).filter(|&x| row[x] == ROD).collect();
        assert!(!pole_x.is_empty());
        assert!(pole_x.iter().all(|&x| x > cx + 10), "{pole_x:?} vs {cx}");
        std::fs::remove_file(&path).unwrap();
    }
}
