//! The DMP's ceiling: fit K basis functions to scripted demonstrations, roll the fit out and
//! execute it in physics. No policy can do better than its DMP can represent, so this is the
//! success rate a perfect MPN with this basis count would reach.
//!
//! `cargo run --release -p mpn-train --example dmp_ceiling -- [EPISODES] [BASIS] [DEMONSTRATOR]`
//! (DEMONSTRATOR: `retreat`, the default, or `hold`; `demo_target_error_cm` is the
//! demonstrations' own, unfitted).

use candle_core::{DType, Device, Tensor};
use mpn_dmp::{Dmp, DmpConfig};
use mpn_sim::{demonstrate, execute, sample_scene, DemoConfig, Robot, SceneSpec};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(200);
    let k: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(25);
    let robot = Robot::ur5()?;
    let demo_cfg = match args.next() {
        Some(name) => DemoConfig::by_name(&name)?,
        None => DemoConfig::default(),
    };
    let dmp = Dmp::new(
        DmpConfig::new(7, k, demo_cfg.steps, demo_cfg.dt),
        &Device::Cpu,
        DType::F64,
    )?;
    let (mut ok, mut err_sum, mut max_fit) = (0usize, 0.0f64, 0.0f64);
    let mut demo_err_sum = 0.0f64;
    for seed in 0..n as u64 {
        let scene = sample_scene(1_000_000 + seed, &SceneSpec::default())?;
        let demo = demonstrate(&robot, &scene, &demo_cfg)?;
        demo_err_sum += execute(&robot, &scene, &demo.joints, demo.dt).target_error_cm;
        let flat: Vec<f64> = demo.joints.iter().flatten().map(|&v| v as f64).collect();
        let t = Tensor::from_vec(flat.clone(), (1, demo_cfg.steps, 7), &Device::Cpu)?;
        let p = dmp.fit(&t, 1e-8)?;
        let y = dmp.rollout(&p)?.flatten_all()?.to_vec1::<f64>()?;
        let fit_err = y
            .iter()
            .zip(&flat)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        max_fit = max_fit.max(fit_err);
        let traj: Vec<[f32; 7]> = y
            .chunks_exact(7)
            .map(|r| std::array::from_fn(|j| r[j] as f32))
            .collect();
        let out = execute(&robot, &scene, &traj, demo.dt);
        ok += out.success as usize;
        err_sum += out.target_error_cm;
    }
    println!(
        "{{\"episodes\":{n},\"basis\":{k},\"success_rate\":{},\"mean_target_error_cm\":{},\"max_fit_error\":{max_fit},\"demo_target_error_cm\":{}}}",
        ok as f64 / n as f64,
        err_sum / n as f64,
        demo_err_sum / n as f64
    );
    Ok(())
}
