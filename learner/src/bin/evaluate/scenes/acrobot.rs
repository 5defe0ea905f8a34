//! Acrobot-v1: the double pendulum hanging from its pivot, the goal line one link length
//! above the pivot (the tip must rise above it), the torque on the second joint as an arc.

use super::{Frame, Scene};
use crate::canvas::{Canvas, ACTION, GOAL, JOINT, ROD};
use proxima_envs::acrobot::{AVAIL_TORQUE, DT, LINK_LENGTH_1, LINK_LENGTH_2};
use std::f64::consts::{FRAC_PI_2, PI};

pub const SIZE: usize = 500;
/// Gymnasium's view: ±(l1 + l2 + 0.2) m across the square.
pub const SCALE: f64 = SIZE as f64 / (2.0 * (LINK_LENGTH_1 + LINK_LENGTH_2 + 0.2));
pub const LINK_W: f64 = 0.2 * SCALE;
pub const JOINT_R: f64 = 0.1 * SCALE;
/// The torque arc: radius, thickness, and its sweep at a torque of 1 N m.
pub const ARC_R: f64 = 0.3 * SCALE;
pub const ARC_W: f64 = 5.0;
pub const ARC_SWEEP: f64 = 0.75 * PI;

pub struct AcrobotScene;

/// Screen coordinates of the world point `(x, y)` (metres, y up, the pivot at the centre).
pub fn screen((x, y): (f64, f64)) -> (f64, f64) {
    let c = SIZE as f64 / 2.0;
    (c + x * SCALE, c - y * SCALE)
}

/// The world positions of the first joint and the tip for `[theta1, theta2, ..]`
/// (Gymnasium's render: theta1 = 0 hangs straight down, angles counter-clockwise).
pub fn joints(state: &[f64]) -> ((f64, f64), (f64, f64)) {
    let (t1, t2) = (state[0], state[1]);
    let p1 = (LINK_LENGTH_1 * t1.sin(), -LINK_LENGTH_1 * t1.cos());
    let p2 = (
        p1.0 + LINK_LENGTH_2 * (t1 + t2).sin(),
        p1.1 - LINK_LENGTH_2 * (t1 + t2).cos(),
    );
    (p1, p2)
}

impl Scene for AcrobotScene {
    fn size(&self) -> (usize, usize) {
        (SIZE, SIZE)
    }
    /// 0.2 s a step: one frame a step, 20/100 s each.
    fn dt(&self) -> f64 {
        DT
    }

    fn draw(&self, c: &mut Canvas, f: &Frame) {
        let goal_y = screen((0.0, LINK_LENGTH_1)).1;
        c.fill_rect(0.0, goal_y - 1.0, SIZE as f64, goal_y + 1.0, GOAL);
        let (p1, p2) = joints(f.state);
        let (o, s1, s2) = (screen((0.0, 0.0)), screen(p1), screen(p2));
        c.thick_line(o, s1, LINK_W, ROD);
        c.thick_line(s1, s2, LINK_W, ROD);
        if let Some(a) = f.action {
            let torque = AVAIL_TORQUE[(a[0] as usize).min(2)];
            c.arc(s1, ARC_R, FRAC_PI_2, torque * ARC_SWEEP, ARC_W, ACTION);
        }
        for p in [o, s1] {
            c.disc(p, JOINT_R, JOINT);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::canvas::{read_gif, BG};
    use crate::episode::Episode;
    use crate::scenes::{draw_one, write_episode_gif};

    #[test]
    fn links_joints_goal_and_torque_are_where_the_state_puts_them() {
        // Link 1 horizontal to the right, link 2 straight up from its end.
        let state = [FRAC_PI_2, FRAC_PI_2, 0.0, 0.0];
        let (p1, p2) = joints(&state);
        assert!((p1.0 - 1.0).abs() < 1e-12 && p1.1.abs() < 1e-12);
        assert!((p2.0 - 1.0).abs() < 1e-12 && (p2.1 - 1.0).abs() < 1e-12);
        // Action 2: +1 N m, an arc counter-clockwise from "up" around joint 1: over the
        // left side (where it is drawn over link 1), not the right.
        let c = draw_one("Acrobot-v1", &state, Some(&[2.0]));
        let px = |x, y| {
            let (sx, sy) = screen((x, y));
            c.at(sx, sy)
        };
        assert_eq!(px(0.4, 0.0), ROD, "link 1");
        assert_eq!(px(1.0, 0.6), ROD, "link 2");
        assert_eq!(px(1.0, 0.0), JOINT, "joint");
        assert_eq!(px(1.5, 0.0), BG);
        assert_eq!(px(0.5, 0.6), BG);
        assert_eq!(px(-1.5, 1.0), GOAL, "goal line");
        assert_eq!(px(1.0 - ARC_R / SCALE, 0.0), ACTION, "torque arc");
        assert_eq!(px(1.0 + ARC_R / SCALE, 0.0), BG);
        // Action 0: -1 N m, clockwise, over the right side.
        let c = draw_one("Acrobot-v1", &state, Some(&[0.0]));
        let (sx, sy) = screen((1.0 + ARC_R / SCALE, 0.0));
        assert_eq!(c.at(sx, sy), ACTION);
    }

    #[test]
    fn the_gif_plays_one_frame_per_step_in_real_time() {
        // Hanging down, then swinging the whole pendulum right.
        let states: Vec<Vec<f64>> = (0..3)
            .map(|i| vec![0.5 * i as f64, 0.0, 0.0, 0.0])
            .collect();
        let path = std::env::temp_dir().join(format!("proxima-acrobot-{}.gif", std::process::id()));
        write_episode_gif(&path, &Episode::from_states("Acrobot-v1", states)).unwrap();
        let ((w, h), frames) = read_gif(&path);
        assert_eq!((w, h), (SIZE as u16, SIZE as u16));
        assert_eq!(frames.len(), 3);
        assert_eq!(frames[0].0, 20);
        // Frame 0: the tip hangs 2 m below the pivot.
        let (sx, sy) = screen((0.0, -1.9));
        assert_eq!(frames[0].1[sy as usize * SIZE + sx as usize], ROD);
        // Frame 2: theta1 = 1 rad, the tip at (2 sin 1, -2 cos 1).
        let (sx, sy) = screen((1.9 * 1f64.sin(), -1.9 * 1f64.cos()));
        assert_eq!(frames[2].1[sy as usize * SIZE + sx as usize], ROD);
        assert_eq!(
            frames[2].1[screen((0.0, -1.9)).1 as usize * SIZE + SIZE / 2],
            BG
        );
        std::fs::remove_file(&path).unwrap();
    }
}
