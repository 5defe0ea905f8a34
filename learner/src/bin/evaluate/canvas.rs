//! The drawing surface of the GIFs: an indexed-colour buffer, a few shapes drawn by hand
//! (rectangles, thick segments with round ends, discs, convex polygons, arcs), and the
//! writer of a looping animated GIF played in real time.

use anyhow::Result;
use std::path::Path;

/// Colour indices of [`PALETTE`], shared by every scene.
pub const BG: u8 = 0;
/// Track, ground, hill.
pub const GROUND: u8 = 1;
/// Cart, car body.
pub const BODY: u8 = 2;
/// Pole, links, rod.
pub const ROD: u8 = 3;
/// Axle, joints, pivot, wheels.
pub const JOINT: u8 = 4;
/// Limits, goal line, flag.
pub const GOAL: u8 = 5;
/// Progress bar (steps out of the episode's limit).
pub const PROGRESS: u8 = 6;
/// The action: torque arcs, thrust bars.
pub const ACTION: u8 = 7;

pub const PALETTE: [u8; 24] = [
    255, 255, 255, // background
    90, 90, 90, // track, ground
    40, 40, 40, // cart, car
    202, 152, 101, // pole, links, rod
    129, 132, 203, // axle, joints, pivot, wheels
    214, 39, 40, // limits, goal, flag
    170, 200, 230, // progress bar
    44, 160, 44, // the action (torque, thrust)
];

/// The last frame stays up a second before the animation loops (1/100 s).
pub const LAST_FRAME_DELAY: u16 = 100;
/// Height of the progress bar at the top of every frame.
pub const PROGRESS_H: f64 = 8.0;

/// A `width x height` indexed image, row-major.
pub struct Canvas {
    pub width: usize,
    pub height: usize,
    pub buf: Vec<u8>,
}

impl Canvas {
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            buf: vec![BG; width * height],
        }
    }

    /// The colour at pixel `(x, y)` (for tests).
    #[cfg(test)]
    pub fn at(&self, x: f64, y: f64) -> u8 {
        self.buf[y as usize * self.width + x as usize]
    }

    pub fn clear(&mut self) {
        self.buf.fill(BG);
    }

    /// The progress bar: `step` out of `max_steps`, across the top.
    pub fn progress(&mut self, step: usize, max_steps: usize) {
        let frac = (step as f64 / max_steps.max(1) as f64).min(1.0);
        let w = self.width as f64;
        self.fill_rect(0.0, 0.0, w * frac, PROGRESS_H, PROGRESS);
    }

    pub fn fill_rect(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, color: u8) {
        let (w, h) = (self.width as f64, self.height as f64);
        let xa = x0.round().clamp(0.0, w) as usize;
        let xb = x1.round().clamp(0.0, w) as usize;
        let ya = y0.round().clamp(0.0, h) as usize;
        let yb = y1.round().clamp(0.0, h) as usize;
        if xa >= xb {
            return;
        }
        for y in ya..yb {
            self.buf[y * self.width + xa..y * self.width + xb].fill(color);
        }
    }

    /// Calls `inside(px, py)` for the centre of every pixel of the box `[x0, x1] x [y0, y1]`
    /// (clipped to the canvas) and paints the pixels where it is true.
    fn paint_where(
        &mut self,
        (x0, y0, x1, y1): (f64, f64, f64, f64),
        color: u8,
        inside: impl Fn(f64, f64) -> bool,
    ) {
        let lo_x = x0.floor().max(0.0) as usize;
        let hi_x = (x1.ceil().max(0.0) as usize).min(self.width);
        let lo_y = y0.floor().max(0.0) as usize;
        let hi_y = (y1.ceil().max(0.0) as usize).min(self.height);
        for y in lo_y..hi_y {
            for x in lo_x..hi_x {
                if inside(x as f64 + 0.5, y as f64 + 0.5) {
                    self.buf[y * self.width + x] = color;
                }
            }
        }
    }

    /// A segment of thickness `w` from `a` to `b` with round ends: every pixel whose centre
    /// is within `w / 2` of the segment.
    pub fn thick_line(&mut self, (ax, ay): (f64, f64), (bx, by): (f64, f64), w: f64, color: u8) {
        let r = w / 2.0;
        let (dx, dy) = (bx - ax, by - ay);
        let len2 = (dx * dx + dy * dy).max(1e-12);
        let bbox = (
            ax.min(bx) - r,
            ay.min(by) - r,
            ax.max(bx) + r,
            ay.max(by) + r,
        );
        self.paint_where(bbox, color, |px, py| {
            let t = (((px - ax) * dx + (py - ay) * dy) / len2).clamp(0.0, 1.0);
            let (ex, ey) = (px - ax - t * dx, py - ay - t * dy);
            ex * ex + ey * ey <= r * r
        });
    }

    /// A filled disc of radius `r` centred on `c`.
    pub fn disc(&mut self, c: (f64, f64), r: f64, color: u8) {
        self.thick_line(c, c, 2.0 * r, color);
    }

    /// A filled convex polygon (its corners in either winding order).
    pub fn convex_polygon(&mut self, pts: &[(f64, f64)], color: u8) {
        let x0 = pts.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
        let x1 = pts.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
        let y0 = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let y1 = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        let n = pts.len();
        self.paint_where((x0, y0, x1, y1), color, |px, py| {
            let mut sign = 0.0f64;
            for i in 0..n {
                let (ax, ay) = pts[i];
                let (bx, by) = pts[(i + 1) % n];
                let cross = (bx - ax) * (py - ay) - (by - ay) * (px - ax);
                if cross != 0.0 {
                    if sign == 0.0 {
                        sign = cross.signum();
                    } else if cross.signum() != sign {
                        return false;
                    }
                }
            }
            true
        });
    }

    /// An arc of thickness `w` around `c` at radius `r`, from the screen angle `start` to
    /// `start + sweep` (radians, counter-clockwise as seen on screen, 0 pointing right), with
    /// a disc at its end as the arrow head. Nothing for a zero sweep.
    pub fn arc(&mut self, c: (f64, f64), r: f64, start: f64, sweep: f64, w: f64, color: u8) {
        if sweep == 0.0 {
            return;
        }
        let point = |a: f64| (c.0 + r * a.cos(), c.1 - r * a.sin());
        // Segments of at most ~3 px.
        let n = ((sweep.abs() * r / 3.0).ceil() as usize).max(1);
        let mut prev = point(start);
        for i in 1..=n {
            let p = point(start + sweep * i as f64 / n as f64);
            self.thick_line(prev, p, w, color);
            prev = p;
        }
        self.disc(prev, w, color);
    }
}

/// The steps whose states become frames: every `steps_per_frame`-th state and the last one.
pub fn frame_steps(num_states: usize, steps_per_frame: usize) -> Vec<usize> {
    let last = num_states.saturating_sub(1);
    let mut steps: Vec<usize> = (0..=last).step_by(steps_per_frame.max(1)).collect();
    if steps.last() != Some(&last) {
        steps.push(last);
    }
    steps
}

/// The delay of each frame in 1/100 s, so that frame `k` (showing step `steps[k]`) appears
/// at `round(steps[k] * dt * 100)`: real time, the rounding never accumulating (steps of
/// 1/30 s get 3, 3, 4, 3, 3, 4, ...). The last frame stays up [`LAST_FRAME_DELAY`].
pub fn frame_delays(steps: &[usize], dt: f64) -> Vec<u16> {
    let at = |s: usize| (s as f64 * dt * 100.0).round() as i64;
    (0..steps.len())
        .map(|k| match steps.get(k + 1) {
            Some(&next) => (at(next) - at(steps[k])).clamp(1, u16::MAX as i64) as u16,
            None => LAST_FRAME_DELAY,
        })
        .collect()
}

/// Writes a looping animated GIF of `width x height` frames: `draw(canvas, step)` paints the
/// frame of each of `steps`, shown for `delays` (1/100 s).
pub fn write_gif(
    path: &Path,
    (width, height): (usize, usize),
    steps: &[usize],
    delays: &[u16],
    mut draw: impl FnMut(&mut Canvas, usize),
) -> Result<()> {
    let file = std::fs::File::create(path)?;
    let mut encoder = gif::Encoder::new(
        std::io::BufWriter::new(file),
        width as u16,
        height as u16,
        &PALETTE,
    )?;
    encoder.set_repeat(gif::Repeat::Infinite)?;
    let mut canvas = Canvas::new(width, height);
    for (&step, &delay) in steps.iter().zip(delays) {
        canvas.clear();
        draw(&mut canvas, step);
        let mut frame =
            gif::Frame::from_indexed_pixels(width as u16, height as u16, &canvas.buf[..], None);
        frame.delay = delay;
        encoder.write_frame(&frame)?;
    }
    encoder
        .into_inner()?
        .into_inner()
        .map_err(|e| e.into_error())?
        .sync_all()?;
    Ok(())
}

/// A decoded GIF: `(width, height)` and `(delay, indexed pixels)` per frame.
#[cfg(test)]
pub type DecodedGif = ((u16, u16), Vec<(u16, Vec<u8>)>);

/// The frames of a GIF written by [`write_gif`] (for tests).
#[cfg(test)]
pub fn read_gif(path: &Path) -> DecodedGif {
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::Indexed);
    let mut decoder = options
        .read_info(std::fs::File::open(path).unwrap())
        .unwrap();
    let size = (decoder.width(), decoder.height());
    let mut frames = Vec::new();
    while let Some(f) = decoder.read_next_frame().unwrap() {
        assert_eq!((f.width, f.height), size, "every frame is a whole one");
        frames.push((f.delay, f.buffer.to_vec()));
    }
    (size, frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_follow_real_time_without_drift() {
        // MountainCar: 1/30 s a step, one step a frame.
        let steps = frame_steps(7, 1);
        assert_eq!(steps, [0, 1, 2, 3, 4, 5, 6]);
        let d = frame_delays(&steps, 1.0 / 30.0);
        assert_eq!(d, [3, 4, 3, 3, 4, 3, LAST_FRAME_DELAY]);
        // CartPole: 0.02 s, two steps a frame, the odd last step still shown.
        let steps = frame_steps(6, 2);
        assert_eq!(steps, [0, 2, 4, 5]);
        assert_eq!(frame_delays(&steps, 0.02), [4, 4, 2, LAST_FRAME_DELAY]);
    }

    #[test]
    fn shapes_cover_the_pixels_they_should() {
        let mut c = Canvas::new(100, 100);
        c.convex_polygon(
            &[(10.0, 10.0), (30.0, 10.0), (30.0, 20.0), (10.0, 20.0)],
            BODY,
        );
        assert_eq!(c.at(20.0, 15.0), BODY);
        assert_eq!(c.at(35.0, 15.0), BG);
        // A quarter arc from "right" to "up" around (50, 50), radius 20.
        c.arc(
            (50.0, 50.0),
            20.0,
            0.0,
            std::f64::consts::FRAC_PI_2,
            4.0,
            ACTION,
        );
        let d = 20.0 * std::f64::consts::FRAC_1_SQRT_2;
        assert_eq!(c.at(50.0 + d, 50.0 - d), ACTION);
        assert_eq!(c.at(50.0 - d, 50.0 + d), BG);
    }
}
