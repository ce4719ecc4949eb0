//! Runs the scripted demonstration of seeded scenes in physics.
//!
//! `cargo run --release -p mpn-sim --example demo -- --seed 7` prints one JSON line
//! `{"seed":7,"target":…,"landed_in":…,"target_error_cm":…}`. With `--count N` it runs the
//! seeds `seed..seed+N`, prints a line for every failure and a final summary line with the
//! success rate and timings (this is how the success rate in the crate docs is measured).

use clap::Parser;
use mpn_sim::{
    demonstrate, execute, mark_point, render, sample_scene, save_png, CameraConfig, Condition,
    DemoConfig, Marker, Robot, SceneSpec,
};

#[derive(Parser)]
struct Args {
    /// First scene seed.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Number of consecutive seeds to run.
    #[arg(long, default_value_t = 1)]
    count: u64,
    /// Number of bowls (1..=6); default 3–5.
    #[arg(long)]
    bowls: Option<usize>,
    /// Feature condition: color, size or shape.
    #[arg(long)]
    condition: Option<String>,
    /// Trajectory samples T.
    #[arg(long)]
    steps: Option<usize>,
    /// Write the scene render with the target centre (ring) and the landing point (cross)
    /// marked to this PNG (only with `--count 1`).
    #[arg(long)]
    out: Option<std::path::PathBuf>,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let robot = Robot::ur5()?;
    let condition = match args.condition.as_deref() {
        None => None,
        Some(c) => Some(
            Condition::ALL
                .into_iter()
                .find(|k| k.name() == c)
                .ok_or_else(|| anyhow::anyhow!("unknown condition `{c}` (color, size, shape)"))?,
        ),
    };
    let mut spec = SceneSpec {
        condition,
        ..SceneSpec::default()
    };
    if let Some(n) = args.bowls {
        spec.bowls = n..=n;
    }
    let mut cfg = DemoConfig::default();
    if let Some(t) = args.steps {
        cfg.steps = t;
    }
    let (mut ok, mut demo_s, mut phys_s, mut max_err) = (0u64, 0.0, 0.0, 0.0f64);
    for seed in args.seed..args.seed + args.count {
        let scene = sample_scene(seed, &spec)?;
        let t0 = std::time::Instant::now();
        let demo = match demonstrate(&robot, &scene, &cfg) {
            Ok(d) => d,
            Err(e) => {
                println!(
                    "{{\"seed\":{seed},\"target\":{},\"error\":{:?}}}",
                    scene.target,
                    e.to_string()
                );
                continue;
            }
        };
        let t1 = std::time::Instant::now();
        let out = execute(&robot, &scene, &demo.joints, demo.dt);
        let t2 = std::time::Instant::now();
        demo_s += (t1 - t0).as_secs_f64();
        phys_s += (t2 - t1).as_secs_f64();
        if out.success {
            ok += 1;
            max_err = max_err.max(out.target_error_cm);
        }
        if let (Some(path), 1) = (&args.out, args.count) {
            let cam = CameraConfig::default();
            let mut img = render(&scene, &cam);
            let b = scene.target_bowl();
            mark_point(
                &mut img,
                &cam,
                [b.x, b.y, 0.0],
                Marker::Ring,
                3.0,
                [255, 255, 255],
            );
            mark_point(&mut img, &cam, out.landing, Marker::Cross, 3.0, [0, 0, 0]);
            save_png(&img, path)?;
        }
        if args.count == 1 || !out.success {
            let landed = out.landed_in.map_or("null".to_string(), |i| i.to_string());
            let failure = out
                .failure
                .as_ref()
                .map_or("null".to_string(), |f| format!("{:?}", f.to_string()));
            println!(
                "{{\"seed\":{seed},\"target\":{},\"landed_in\":{landed},\"target_error_cm\":{:.3},\"success\":{},\"time_to_rest\":{:.3},\"failure\":{failure}}}",
                scene.target, out.target_error_cm, out.success, out.time_to_rest
            );
        }
    }
    if args.count > 1 {
        let n = args.count as f64;
        println!(
            "{{\"scenes\":{},\"successes\":{ok},\"success_rate\":{:.4},\"max_target_error_cm\":{max_err:.3},\"demo_ms\":{:.4},\"physics_ms\":{:.3}}}",
            args.count,
            ok as f64 / n,
            demo_s * 1e3 / n,
            phys_s * 1e3 / n
        );
    }
    Ok(())
}
