//! Renders a seeded scene to PNG with the target centre marked.
//!
//! `cargo run --release -p mpn-sim --example render -- --seed 7 --out scene.png`

use clap::Parser;
use mpn_sim::{
    mark_point, render, sample_scene, save_png, CameraConfig, Condition, Marker, SceneSpec,
};

#[derive(Parser)]
struct Args {
    /// Scene seed.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Output PNG path.
    #[arg(long, default_value = "scene.png")]
    out: std::path::PathBuf,
    /// Image width and height in pixels (default: the training resolution).
    #[arg(long)]
    size: Option<u32>,
    /// Number of bowls (3..=6); default 3–5.
    #[arg(long)]
    bowls: Option<usize>,
    /// Feature condition: color, size or shape.
    #[arg(long)]
    condition: Option<String>,
    /// Draw a ring around the target bowl's centre.
    #[arg(long)]
    mark_target: bool,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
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
    let scene = sample_scene(args.seed, &spec)?;
    let mut cam = CameraConfig::default();
    if let Some(s) = args.size {
        cam.width = s;
        cam.height = s;
    }
    let t = std::time::Instant::now();
    let mut img = render(&scene, &cam);
    let ms = t.elapsed().as_secs_f64() * 1e3;
    if args.mark_target {
        let b = scene.target_bowl();
        mark_point(
            &mut img,
            &cam,
            [b.x, b.y, 0.0],
            Marker::Cross,
            cam.width as f32 / 64.0,
            [0, 0, 0],
        );
    }
    save_png(&img, &args.out)?;
    let target = scene.target_bowl().kind;
    println!(
        "{{\"seed\":{},\"out\":{:?},\"width\":{},\"height\":{},\"render_ms\":{ms:.3},\"bowls\":{},\"target\":{},\"target_kind\":\"{target}\"}}",
        args.seed,
        args.out.display().to_string(),
        cam.width,
        cam.height,
        scene.bowls.len(),
        scene.target
    );
    Ok(())
}
