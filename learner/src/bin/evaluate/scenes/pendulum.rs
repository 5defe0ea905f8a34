//! Pendulum-v1: the rod around its pivot (upright at theta = 0, as Gymnasium draws it) and
//! the torque as an arc from the rod, counter-clockwise for a positive torque, its length
//! proportional to the torque.

use super::{Frame, Scene};
use crate::canvas::{Canvas, ACTION, JOINT, ROD};
use proxima_envs::pendulum::{DT, L, MAX_TORQUE};
use std::f64::consts::{FRAC_PI_2, PI};

pub const SIZE: usize = 500;
/// Gymnasium's view: ±2.2 m across the square.
pub const SCALE: f64 = SIZE as f64 / 4.4;
pub const ROD_W: f64 = 0.2 * SCALE;
pub const PIVOT_R: f64 = 0.05 * SCALE;
/// The torque arc: radius, thickness, and its sweep at the largest torque (2 N m).
pub const ARC_R: f64 = 0.4 * SCALE;
pub const ARC_W: f64 = 6.0;
pub const ARC_SWEEP: f64 = 0.75 * PI;

pub struct PendulumScene;

/// Screen coordinates of the world point `(x, y)` (metres, y up, the pivot at the centre).
pub fn screen((x, y): (f64, f64)) -> (f64, f64) {
    let c = SIZE as f64 / 2.0;
    (c + x * SCALE, c - y * SCALE)
}

/// The rod's screen direction for angle `theta`: upright at 0, counter-clockwise positive
/// (its end is at `L * (-sin theta, cos theta)`).
pub fn rod_angle(theta: f64) -> f64 {
    theta + FRAC_PI_2
}

impl Scene for PendulumScene {
    fn size(&self) -> (usize, usize) {
        (SIZE, SIZE)
    }
    /// 0.05 s a step: one frame a step, 5/100 s each.
    fn dt(&self) -> f64 {
        DT
    }

    fn draw(&self, c: &mut Canvas, f: &Frame) {
        let a = rod_angle(f.state[0]);
        let pivot = screen((0.0, 0.0));
        let end = screen((L * a.cos(), L * a.sin()));
        c.thick_line(pivot, end, ROD_W, ROD);
        if let Some(u) = f.action {
            let sweep = (u[0] as f64 / MAX_TORQUE).clamp(-1.0, 1.0) * ARC_SWEEP;
            c.arc(pivot, ARC_R, a, sweep, ARC_W, ACTION);
        }
        c.disc(pivot, PIVOT_R, JOINT);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::canvas::{read_gif, BG};
    use crate::episode::Episode;
    use crate::scenes::{draw_one, write_episode_gif};

    fn at(c: &Canvas, p: (f64, f64)) -> u8 {
        let (x, y) = screen(p);
        c.at(x, y)
    }

    #[test]
    fn rod_and_torque_are_where_the_state_puts_them() {
        let r = ARC_R / SCALE;
        // Upright, full positive torque: an arc counter-clockwise from the rod, over the
        // left side.
        let c = draw_one("Pendulum-v1", &[0.0, 0.0], Some(&[2.0]));
        assert_eq!(at(&c, (0.0, 0.8)), ROD);
        assert_eq!(at(&c, (0.0, -0.8)), BG);
        assert_eq!(at(&c, (0.0, 0.0)), JOINT);
        assert_eq!(at(&c, (-r, 0.0)), ACTION);
        assert_eq!(at(&c, (r, 0.0)), BG);
        // theta = pi/2: the rod points left; torque -1 (half the range, clockwise): the
        // arc runs from the rod up to 67.5 degrees from it.
        let c = draw_one("Pendulum-v1", &[FRAC_PI_2, 0.0], Some(&[-1.0]));
        assert_eq!(at(&c, (-0.8, 0.0)), ROD);
        assert_eq!(at(&c, (0.8, 0.0)), BG);
        let d = r * std::f64::consts::FRAC_1_SQRT_2;
        assert_eq!(at(&c, (-d, d)), ACTION);
        assert_eq!(at(&c, (-d, -d)), BG);
        assert_eq!(at(&c, (0.0, r)), BG, "past the end of a half-torque arc");
        // No action (the reset frame): no arc.
        let c = draw_one("Pendulum-v1", &[0.0, 0.0], None);
        assert!(!c.buf.contains(&ACTION));
    }

    #[test]
    fn the_gif_plays_one_frame_per_step_in_real_time() {
        // Hanging down, then swinging up to the right (theta = pi -> -pi/2... -> 0).
        let states = vec![vec![PI, 0.0], vec![-FRAC_PI_2, 1.0], vec![0.0, 0.0]];
        let mut episode = Episode::from_states("Pendulum-v1", states);
        episode.actions = vec![vec![-2.0], vec![0.5]];
        let path =
            std::env::temp_dir().join(format!("proxima-pendulum-{}.gif", std::process::id()));
        write_episode_gif(&path, &episode).unwrap();
        let ((w, h), frames) = read_gif(&path);
        assert_eq!((w, h), (SIZE as u16, SIZE as u16));
        assert_eq!(frames.len(), 3);
        assert_eq!(frames[0].0, 5);
        let px = |k: usize, p| {
            let (x, y) = screen(p);
            frames[k].1[y as usize * SIZE + x as usize]
        };
        assert_eq!(px(0, (0.0, -0.8)), ROD, "hanging");
        assert!(
            !frames[0].1.contains(&ACTION),
            "no action before the first step"
        );
        assert_eq!(px(1, (0.8, 0.0)), ROD, "theta = -pi/2 points right");
        assert!(frames[1].1.contains(&ACTION));
        assert_eq!(px(2, (0.0, 0.8)), ROD, "upright");
        std::fs::remove_file(&path).unwrap();
    }
}
