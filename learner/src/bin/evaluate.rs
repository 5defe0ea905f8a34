//! `evaluate`: loads a saved policy and plays greedy episodes with it; optionally renders one
//! episode as an animated GIF and (re)writes a run's plots.

use anyhow::{bail, Context, Result};
use clap::Parser;
use proxima_envs::CartPole;
use proxima_learner::evaluate::evaluate_greedy;
use proxima_learner::Policy;
use proxima_policy::checkpoint::{read_policy, PolicyFile, POLICY_ARCH_FILE, POLICY_FORMAT};
use proxima_policy::Activation;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tch::Device;

/// Evaluates a saved proxima policy: N greedy episodes (argmax of the logits, dropout off),
/// stepped together, then their mean, standard deviation, min and max. Exit code: 0 on
/// success, 1 on any error (missing or corrupt checkpoint, unwritable output), 2 on bad
/// arguments.
#[derive(Parser)]
#[command(name = "evaluate", version)]
struct Args {
    /// Checkpoint directory (holding policy.json and policy.safetensors) or a run directory
    /// (its checkpoint/ is used)
    #[arg(long, value_name = "DIR", required_unless_present = "plots")]
    checkpoint: Option<PathBuf>,
    /// Greedy episodes to play
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    episodes: u64,
    /// Seed of the first episode; episode i is seeded with SEED + i
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also render one greedy episode (seeded with SEED, the evaluation's episode 0) as an
    /// animated GIF of the cart and pole (CartPole-v1 only)
    #[arg(long, value_name = "FILE")]
    gif: Option<PathBuf>,
    /// (Re)write train_returns.png, test_returns.png and losses.png of this run directory
    /// from its metrics.csv
    #[arg(long, value_name = "RUN_DIR")]
    plots: Option<PathBuf>,
    /// Threshold line of the plots (default: reward_threshold of RUN_DIR/config.toml, else 475)
    #[arg(long)]
    reward_threshold: Option<f64>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    tch::set_num_threads(1);
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the context chain joined by ": ".
            eprintln!("evaluate: error: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn run(args: &Args) -> Result<()> {
    if let Some(dir) = &args.checkpoint {
        let dir = checkpoint_dir(dir)?;
        let (file, policy) = load(&dir)?;
        let a = &file.arch;
        let activation = match a.activation {
            Activation::Relu => "relu",
            Activation::Tanh => "tanh",
        };
        println!(
            "checkpoint: {} ({}, {}-{}-{}-{} {}{}, {}, {} parameters)",
            dir.display(),
            file.env_id,
            a.obs_dim,
            a.hidden,
            a.hidden,
            a.action.head_outputs(),
            activation,
            if a.shared_backbone {
                ", shared backbone"
            } else {
                ""
            },
            a.action,
            policy.num_params(),
        );
        let eval = evaluate_greedy(
            &policy,
            &file.env_id,
            args.episodes as usize,
            args.seed,
            None,
        )
        .map_err(anyhow::Error::msg)
        .context("evaluation failed")?;
        println!(
            "greedy episodes: {} (seeds {}..={})",
            eval.returns.len(),
            args.seed,
            args.seed.wrapping_add(args.episodes - 1)
        );
        println!("mean return: {:.2}", eval.mean);
        println!("std:         {:.2}", eval.std);
        println!("min:         {:.0}", eval.min);
        println!("max:         {:.0}", eval.max);
        if let Some(gif_path) = &args.gif {
            if file.env_id != CartPole::ID {
                bail!(
                    "--gif renders {} only, this policy is for {}",
                    CartPole::ID,
                    file.env_id
                );
            }
            let states = play_episode(&policy, args.seed)?;
            write_gif(gif_path, &states)
                .with_context(|| format!("writing {}", gif_path.display()))?;
            println!(
                "gif: {} ({} steps, seed {})",
                gif_path.display(),
                states.len() - 1,
                args.seed
            );
        }
    } else if args.gif.is_some() {
        bail!("--gif needs --checkpoint");
    }
    if let Some(run_dir) = &args.plots {
        if !run_dir.is_dir() {
            bail!("{}: no such run directory", run_dir.display());
        }
        let threshold = match args.reward_threshold {
            Some(t) => t,
            None => threshold_of_run(run_dir)?,
        };
        for p in
            proxima_learner::plots::write_plots(run_dir, threshold).map_err(anyhow::Error::msg)?
        {
            println!("plot: {}", p.display());
        }
    }
    Ok(())
}

/// `dir` itself when it holds policy.json, else `dir/checkpoint` when that does.
fn checkpoint_dir(dir: &Path) -> Result<PathBuf> {
    if !dir.is_dir() {
        bail!("{}: no such directory", dir.display());
    }
    if dir.join(POLICY_ARCH_FILE).is_file() {
        return Ok(dir.to_path_buf());
    }
    let inner = dir.join("checkpoint");
    if inner.join(POLICY_ARCH_FILE).is_file() {
        return Ok(inner);
    }
    bail!(
        "{}: no {POLICY_ARCH_FILE} here nor in its checkpoint/ (give a run directory or a checkpoint directory)",
        dir.display()
    )
}

fn load(dir: &Path) -> Result<(PolicyFile, Policy)> {
    let (file, flat) = read_policy(dir)?;
    if file.format != POLICY_FORMAT {
        bail!(
            "{}: format '{}', expected '{POLICY_FORMAT}'",
            dir.join(POLICY_ARCH_FILE).display(),
            file.format
        );
    }
    file.arch
        .validate()
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("{}", dir.join(POLICY_ARCH_FILE).display()))?;
    let mut policy = Policy::new(&file.arch, Device::Cpu)?;
    policy.load_flat(&flat)?;
    Ok((file, policy))
}

/// The `[x, x_dot, theta, theta_dot]` states of one greedy CartPole-v1 episode seeded with
/// `seed`: the reset state, then one per step.
fn play_episode(policy: &Policy, seed: u64) -> Result<Vec<[f64; 4]>> {
    let mut env = CartPole::new();
    let mut obs = env.reset_array(Some(seed));
    let mut states = vec![env.state()];
    let dist = policy.arch().action;
    let mut params = vec![0f32; dist.param_dim()];
    let mut action = vec![0f32; dist.action_dim()];
    let mut value = [0f32];
    loop {
        policy.infer_host(&obs, 1, false, &mut params, &mut value)?;
        dist.greedy(&params, &mut action);
        let action = action[0] as i64;
        let (next, _reward, terminated, truncated) = env.step_discrete(action)?;
        states.push(env.state());
        obs = next;
        if terminated || truncated {
            return Ok(states);
        }
    }
}

/// The reward threshold that a run trained against, from its config.toml (475, CartPole-v1's,
/// when the file or the key is missing).
fn threshold_of_run(run_dir: &Path) -> Result<f64> {
    let path = run_dir.join(proxima_learner::config::files::CONFIG_FILE);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(475.0);
    };
    let table: toml::Table = text
        .parse()
        .with_context(|| format!("{}: not valid TOML", path.display()))?;
    match table.get("reward_threshold") {
        None => Ok(475.0),
        Some(v) => v
            .as_float()
            .or_else(|| v.as_integer().map(|i| i as f64))
            .with_context(|| format!("{}: reward_threshold is not a number", path.display())),
    }
}

// ---- The GIF: drawn by hand into an indexed buffer, one frame every 2nd step. ----

const WIDTH: usize = 600;
const HEIGHT: usize = 400;
/// Pixels per metre: [-2.4, 2.4] (where the episode terminates) spans the width less margins.
const SCALE: f64 = (WIDTH as f64 - 60.0) / (2.0 * 2.4);
const CART_W: f64 = 50.0;
const CART_H: f64 = 30.0;
/// Centre line of the cart.
const CART_Y: f64 = 290.0;
/// The pole is 1 m long (CartPole's half-length is 0.5 m) and 10 px thick.
const POLE_LEN: f64 = SCALE * 1.0;
const POLE_W: f64 = 10.0;
/// Steps per frame and the delay of each frame in 1/100 s: CartPole's tau is 0.02 s, so
/// 2 steps per 4/100 s plays the episode in real time (50 steps per second).
const STEPS_PER_FRAME: usize = 2;
const FRAME_DELAY: u16 = 4;
/// The last frame stays up a second before the animation loops.
const LAST_FRAME_DELAY: u16 = 100;
const MAX_STEPS: f64 = 500.0;

const BG: u8 = 0;
const TRACK: u8 = 1;
const CART: u8 = 2;
const POLE: u8 = 3;
const AXLE: u8 = 4;
const LIMIT: u8 = 5;
const PROGRESS: u8 = 6;
const PALETTE: [u8; 24] = [
    255, 255, 255, // background
    90, 90, 90, // track
    40, 40, 40, // cart
    202, 152, 101, // pole
    129, 132, 203, // axle
    214, 39, 40, // the x = ±2.4 limits
    170, 200, 230, // progress bar (steps out of 500)
    0, 0, 0, // unused
];

fn fill_rect(buf: &mut [u8], x0: f64, y0: f64, x1: f64, y1: f64, color: u8) {
    let xa = x0.round().clamp(0.0, WIDTH as f64) as usize;
    let xb = x1.round().clamp(0.0, WIDTH as f64) as usize;
    let ya = y0.round().clamp(0.0, HEIGHT as f64) as usize;
    let yb = y1.round().clamp(0.0, HEIGHT as f64) as usize;
    for y in ya..yb {
        buf[y * WIDTH + xa..y * WIDTH + xb].fill(color);
    }
}

/// A segment of thickness `w` from `(ax, ay)` to `(bx, by)` with round ends: every pixel
/// whose centre is within `w / 2` of the segment.
fn thick_line(buf: &mut [u8], (ax, ay): (f64, f64), (bx, by): (f64, f64), w: f64, color: u8) {
    let r = w / 2.0;
    let (dx, dy) = (bx - ax, by - ay);
    let len2 = (dx * dx + dy * dy).max(1e-12);
    let lo_x = (ax.min(bx) - r).floor().max(0.0) as usize;
    let hi_x = ((ax.max(bx) + r).ceil().max(0.0) as usize).min(WIDTH);
    let lo_y = (ay.min(by) - r).floor().max(0.0) as usize;
    let hi_y = ((ay.max(by) + r).ceil().max(0.0) as usize).min(HEIGHT);
    for y in lo_y..hi_y {
        for x in lo_x..hi_x {
            let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
            let t = (((px - ax) * dx + (py - ay) * dy) / len2).clamp(0.0, 1.0);
            let (ex, ey) = (px - ax - t * dx, py - ay - t * dy);
            if ex * ex + ey * ey <= r * r {
                buf[y * WIDTH + x] = color;
            }
        }
    }
}

/// Screen x of the track position `x` (metres).
fn screen_x(x: f64) -> f64 {
    WIDTH as f64 / 2.0 + x * SCALE
}

/// One frame: the track with its limits, the cart at `x`, the pole at angle `theta`
/// (radians from upright, positive leaning right), a progress bar of `step` out of 500.
fn draw_frame(buf: &mut [u8], state: &[f64; 4], step: usize) {
    buf.fill(BG);
    let [x, _, theta, _] = *state;
    fill_rect(
        buf,
        0.0,
        0.0,
        WIDTH as f64 * (step as f64 / MAX_STEPS).min(1.0),
        8.0,
        PROGRESS,
    );
    let track_y = CART_Y + CART_H / 2.0;
    fill_rect(buf, 0.0, track_y, WIDTH as f64, track_y + 2.0, TRACK);
    for limit in [-2.4, 2.4] {
        let sx = screen_x(limit);
        fill_rect(
            buf,
            sx - 1.5,
            track_y - 40.0,
            sx + 1.5,
            track_y + 12.0,
            LIMIT,
        );
    }
    let cx = screen_x(x);
    fill_rect(
        buf,
        cx - CART_W / 2.0,
        CART_Y - CART_H / 2.0,
        cx + CART_W / 2.0,
        CART_Y + CART_H / 2.0,
        CART,
    );
    let axle = (cx, CART_Y - CART_H / 4.0);
    let tip = (
        axle.0 + POLE_LEN * theta.sin(),
        axle.1 - POLE_LEN * theta.cos(),
    );
    thick_line(buf, axle, tip, POLE_W, POLE);
    thick_line(buf, axle, axle, POLE_W * 0.8, AXLE);
}

/// Writes the episode `states` (reset state first) as a looping animated GIF.
fn write_gif(path: &Path, states: &[[f64; 4]]) -> Result<()> {
    let file = std::fs::File::create(path)?;
    let mut encoder = gif::Encoder::new(
        std::io::BufWriter::new(file),
        WIDTH as u16,
        HEIGHT as u16,
        &PALETTE,
    )?;
    encoder.set_repeat(gif::Repeat::Infinite)?;
    let mut buf = vec![BG; WIDTH * HEIGHT];
    let last = states.len().saturating_sub(1);
    let mut steps: Vec<usize> = (0..=last).step_by(STEPS_PER_FRAME).collect();
    if steps.last() != Some(&last) {
        steps.push(last);
    }
    for &step in &steps {
        draw_frame(&mut buf, &states[step], step);
        let mut frame =
            gif::Frame::from_indexed_pixels(WIDTH as u16, HEIGHT as u16, &buf[..], None);
        frame.delay = if step == last {
            LAST_FRAME_DELAY
        } else {
            FRAME_DELAY
        };
        encoder.write_frame(&frame)?;
    }
    encoder
        .into_inner()?
        .into_inner()
        .map_err(|e| e.into_error())?
        .sync_all()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gif_frames_show_cart_and_pole() {
        // Five states: the cart moving right, the pole leaning right.
        let states: Vec<[f64; 4]> = (0..5)
            .map(|i| [0.3 * i as f64, 0.0, 0.05 * i as f64, 0.0])
            .collect();
        let path =
            std::env::temp_dir().join(format!("proxima-evaluate-{}.gif", std::process::id()));
        write_gif(&path, &states).unwrap();
        let mut options = gif::DecodeOptions::new();
        options.set_color_output(gif::ColorOutput::Indexed);
        let mut decoder = options
            .read_info(std::fs::File::open(&path).unwrap())
            .unwrap();
        assert_eq!(
            (decoder.width(), decoder.height()),
            (WIDTH as u16, HEIGHT as u16)
        );
        let mut frames = Vec::new();
        while let Some(f) = decoder.read_next_frame().unwrap() {
            frames.push((f.delay, f.buffer.to_vec()));
        }
        // Steps 0, 2, 4: every 2nd step, the last one held longer.
        assert_eq!(frames.len(), 3);
        assert_eq!(frames[0].0, FRAME_DELAY);
        assert_eq!(frames[2].0, LAST_FRAME_DELAY);
        let last = &frames[2].1;
        // The cart is drawn where x = 1.2 m puts it.
        let cx = screen_x(1.2) as usize;
        assert_eq!(last[CART_Y as usize * WIDTH + cx], CART);
        // The pole leans right: its pixels above the cart lie right of the axle.
        let y = (CART_Y - CART_H / 4.0 - POLE_LEN * 0.9) as usize;
        let row = &last[y * WIDTH..(y + 1) * WIDTH];
        let pole_x: Vec<usize> = (0..WIDTH).filter(|&x| row[x] == POLE).collect();
        assert!(!pole_x.is_empty());
        assert!(pole_x.iter().all(|&x| x > cx + 10), "{pole_x:?} vs {cx}");
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn checkpoint_dir_errors_are_clear() {
        let missing = Path::new("/nonexistent/proxima-run");
        let e = checkpoint_dir(missing).unwrap_err().to_string();
        assert!(e.contains("no such directory"), "{e}");
        let empty = std::env::temp_dir().join(format!("proxima-evaluate-{}", std::process::id()));
        std::fs::create_dir_all(&empty).unwrap();
        let e = checkpoint_dir(&empty).unwrap_err().to_string();
        assert!(e.contains("no policy.json"), "{e}");
        std::fs::remove_dir_all(&empty).unwrap();
    }
}
