//! MountainCar-v0 and MountainCarContinuous-v0: the hill `y = 0.45 sin(3x) + 0.55` (Gymnasium's
//! drawing of the `sin(3x)` landscape), the flag at the goal (0.5, or 0.45 for the
//! continuous task), the car on the curve, tilted with its slope, and the push as a bar
//! under the hill (left or right from the centre tick; full length at full force).

use super::{Frame, Scene};
use crate::canvas::{Canvas, ACTION, BODY, GOAL, GROUND, JOINT};
use proxima_envs::mountain_car::{MAX_POSITION, MIN_POSITION};

pub const WIDTH: usize = 600;
pub const HEIGHT: usize = 400;
/// Pixels per unit of position (and of height): the track's 1.8 units span the width.
pub const SCALE: f64 = WIDTH as f64 / (MAX_POSITION - MIN_POSITION);
pub const CAR_W: f64 = 40.0;
pub const CAR_H: f64 = 20.0;
/// The body's underside above the curve, along the curve's normal.
pub const CLEARANCE: f64 = 10.0;
pub const WHEEL_R: f64 = CAR_H / 2.5;
pub const FLAG_H: f64 = 50.0;
/// The push bar: half its full length, and its rows.
pub const BAR_HALF: f64 = 120.0;
pub const BAR_Y: (f64, f64) = (HEIGHT as f64 - 16.0, HEIGHT as f64 - 8.0);
/// Gymnasium renders MountainCar at 30 frames per second, one step a frame.
pub const DT: f64 = 1.0 / 30.0;

pub struct MountainCarScene {
    goal: f64,
    continuous: bool,
}

impl MountainCarScene {
    pub fn discrete() -> Self {
        Self {
            goal: proxima_envs::mountain_car::GOAL_POSITION,
            continuous: false,
        }
    }
    pub fn continuous() -> Self {
        Self {
            goal: proxima_envs::mountain_car_continuous::GOAL_POSITION,
            continuous: true,
        }
    }
}

/// The hill's height at position `x` (Gymnasium's `_height`).
pub fn height(x: f64) -> f64 {
    (3.0 * x).sin() * 0.45 + 0.55
}

/// The hill point at position `x` in pixels, y up from the bottom edge.
pub fn hill(x: f64) -> (f64, f64) {
    ((x - MIN_POSITION) * SCALE, height(x) * SCALE)
}

/// Pixels with y up to screen pixels.
pub fn screen((x, y): (f64, f64)) -> (f64, f64) {
    (x, HEIGHT as f64 - y)
}

/// The car at position `x`: the middle of its underside (y up) and the unit tangent and
/// normal of the curve there (the slope is `1.35 cos(3x)` in both units and pixels).
pub fn car_frame(x: f64) -> ((f64, f64), (f64, f64), (f64, f64)) {
    let a = (1.35 * (3.0 * x).cos()).atan();
    let (u, n) = ((a.cos(), a.sin()), (-a.sin(), a.cos()));
    let p = hill(x);
    ((p.0 + n.0 * CLEARANCE, p.1 + n.1 * CLEARANCE), u, n)
}

/// The middle of the car's body (y up; for tests).
#[cfg(test)]
pub fn car_centre(x: f64) -> (f64, f64) {
    let (b, _, n) = car_frame(x);
    (b.0 + n.0 * CAR_H / 2.0, b.1 + n.1 * CAR_H / 2.0)
}

impl Scene for MountainCarScene {
    fn size(&self) -> (usize, usize) {
        (WIDTH, HEIGHT)
    }
    fn dt(&self) -> f64 {
        DT
    }

    fn draw(&self, c: &mut Canvas, f: &Frame) {
        let s = |p| screen(p);
        // The hill.
        let n = 120;
        let xs = |i: usize| MIN_POSITION + (MAX_POSITION - MIN_POSITION) * i as f64 / n as f64;
        for i in 0..n {
            c.thick_line(s(hill(xs(i))), s(hill(xs(i + 1))), 3.0, GROUND);
        }
        // The flag.
        let (gx, gy) = hill(self.goal);
        c.thick_line(s((gx, gy)), s((gx, gy + FLAG_H)), 2.0, BODY);
        c.convex_polygon(
            &[
                s((gx, gy + FLAG_H)),
                s((gx, gy + FLAG_H - 10.0)),
                s((gx + 25.0, gy + FLAG_H - 5.0)),
            ],
            GOAL,
        );
        // The car.
        let (b, u, nv) = car_frame(f.state[0]);
        let at = |du: f64, dn: f64| s((b.0 + u.0 * du + nv.0 * dn, b.1 + u.1 * du + nv.1 * dn));
        let half = CAR_W / 2.0;
        c.convex_polygon(
            &[
                at(-half, 0.0),
                at(half, 0.0),
                at(half, CAR_H),
                at(-half, CAR_H),
            ],
            BODY,
        );
        for du in [-CAR_W / 4.0, CAR_W / 4.0] {
            c.disc(at(du, 0.0), WHEEL_R, JOINT);
        }
        // The push: -1 (left) .. 1 (right).
        let mid = WIDTH as f64 / 2.0;
        c.fill_rect(mid - 1.0, BAR_Y.0 - 4.0, mid + 1.0, BAR_Y.1 + 4.0, GROUND);
        if let Some(a) = f.action {
            let push = if self.continuous {
                a[0] as f64
            } else {
                a[0] as f64 - 1.0
            }
            .clamp(-1.0, 1.0);
            let end = mid + push * BAR_HALF;
            c.fill_rect(mid.min(end), BAR_Y.0, mid.max(end), BAR_Y.1, ACTION);
        }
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

    /// The valley's bottom: 3x = -pi/2, the curve flat.
    const VALLEY: f64 = -std::f64::consts::FRAC_PI_6;

    #[test]
    fn car_flag_and_push_are_where_the_state_puts_them() {
        for (id, goal, other) in [
            ("MountainCar-v0", 0.5, 0.45),
            ("MountainCarContinuous-v0", 0.45, 0.5),
        ] {
            // In the valley, flat: the body straight above the curve, pushing right.
            let push: f32 = if id == "MountainCar-v0" { 2.0 } else { 1.0 };
            let c = draw_one(id, &[VALLEY, 0.0], Some(&[push]));
            let (px, py) = hill(VALLEY);
            assert_eq!(at(&c, (px, py)), GROUND, "{id}: the hill");
            assert_eq!(at(&c, car_centre(VALLEY)), BODY, "{id}: the car");
            assert!((car_centre(VALLEY).0 - px).abs() < 0.5);
            assert_eq!(
                at(&c, (px, py + CLEARANCE + CAR_H + 4.0)),
                BG,
                "{id}: above the car"
            );
            let (b, u, _) = car_frame(VALLEY);
            assert_eq!(
                at(&c, (b.0 + u.0 * CAR_W / 4.0, b.1 + u.1 * CAR_W / 4.0)),
                JOINT
            );
            // The flag pole at the goal, not at the other task's goal.
            let (gx, gy) = hill(goal);
            assert_eq!(at(&c, (gx, gy + FLAG_H / 2.0)), BODY, "{id}: flag pole");
            assert_eq!(at(&c, (gx + 12.0, gy + FLAG_H - 5.0)), GOAL, "{id}: flag");
            let (ox, _) = hill(other);
            assert_eq!(
                at(&c, (ox, gy + FLAG_H / 2.0)),
                BG,
                "{id}: no pole at {other}"
            );
            // Full push right: the bar's right half, not its left.
            let y = (BAR_Y.0 + BAR_Y.1) / 2.0;
            assert_eq!(c.at(WIDTH as f64 / 2.0 + BAR_HALF - 3.0, y), ACTION, "{id}");
            assert_eq!(c.at(WIDTH as f64 / 2.0 - 10.0, y), BG, "{id}");
            // On the slope at x = 0 (53 degrees): the body sits along the normal, tilted.
            let c = draw_one(id, &[0.0, 0.0], None);
            let (cx, cy) = car_centre(0.0);
            let (_, u, _) = car_frame(0.0);
            assert_eq!(at(&c, (cx, cy)), BODY, "{id}");
            assert!(
                cx < hill(0.0).0 - 10.0,
                "the body leans back from the up-slope"
            );
            assert_eq!(
                at(&c, (cx + u.0 * 18.0, cy + u.1 * 18.0)),
                BODY,
                "{id}: along the slope"
            );
            assert_ne!(at(&c, (cx + 18.0, cy)), BODY, "{id}: not level");
            assert!(!c.buf.contains(&ACTION), "no action, no bar");
        }
    }

    #[test]
    fn the_gif_plays_at_gymnasiums_30_frames_per_second() {
        let states: Vec<Vec<f64>> = (0..4).map(|i| vec![-0.5 + 0.3 * i as f64, 0.0]).collect();
        let mut episode = Episode::from_states("MountainCarContinuous-v0", states);
        episode.actions = vec![vec![-1.0], vec![0.0], vec![1.0]];
        let path = std::env::temp_dir().join(format!("proxima-mcar-{}.gif", std::process::id()));
        write_episode_gif(&path, &episode).unwrap();
        let ((w, h), frames) = read_gif(&path);
        assert_eq!((w, h), (WIDTH as u16, HEIGHT as u16));
        let delays: Vec<u16> = frames.iter().map(|f| f.0).collect();
        assert_eq!(delays, [3, 4, 3, crate::canvas::LAST_FRAME_DELAY]);
        for (k, (_, buf)) in frames.iter().enumerate() {
            let (x, y) = screen(car_centre(-0.5 + 0.3 * k as f64));
            assert_eq!(buf[y as usize * WIDTH + x as usize], BODY, "frame {k}");
        }
        // Frame 1 pushes left (-1): the bar left of the centre.
        let y = ((BAR_Y.0 + BAR_Y.1) / 2.0) as usize;
        assert_eq!(frames[1].1[y * WIDTH + WIDTH / 2 - 100], ACTION);
        assert_eq!(frames[3].1[y * WIDTH + WIDTH / 2 + 100], ACTION);
        std::fs::remove_file(&path).unwrap();
    }
}
