use mpn_sim::*;
fn main() {
    let r = Robot::ur5().unwrap();
    let n: u64 = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(50);
    let cfg = DemoConfig::default();
    let mut ok = 0;
    let (mut td, mut tp, mut tr) = (0.0, 0.0, 0.0);
    let mut fails = std::collections::BTreeMap::<String, usize>::new();
    let mut max_err: f64 = 0.0;
    for seed in 0..n {
        let spec = SceneSpec::default();
        let s = sample_scene(seed, &spec).unwrap();
        let t0 = std::time::Instant::now();
        let d = match demonstrate(&r, &s, &cfg) {
            Ok(d) => d,
            Err(e) => { println!("seed {seed}: demo error {e}"); *fails.entry("demo".into()).or_default() += 1; continue; }
        };
        let t1 = std::time::Instant::now();
        let o = execute(&r, &s, &d.joints, d.dt);
        let t2 = std::time::Instant::now();
        let _img = render(&s, &CameraConfig::default());
        let t3 = std::time::Instant::now();
        td += (t1 - t0).as_secs_f64(); tp += (t2 - t1).as_secs_f64(); tr += (t3 - t2).as_secs_f64();
        if o.success { ok += 1; max_err = max_err.max(o.target_error_cm); } else {
            println!("seed {seed}: {:?}", o);
            *fails.entry(format!("{:?}", o.failure)).or_default() += 1;
        }
    }
    println!("success {ok}/{n}; max err ok {max_err:.2} cm; demo {:.3} ms, physics {:.3} ms, render {:.3} ms", td*1e3/n as f64, tp*1e3/n as f64, tr*1e3/n as f64);
    println!("{fails:?}");
    let s = sample_scene(7, &SceneSpec::default()).unwrap();
    save_png(&render(&s, &CameraConfig::default()), std::path::Path::new("/tmp/scene7.png")).unwrap();
    let o = execute(&r, &s, &demonstrate(&r, &s, &cfg).unwrap().joints, cfg.dt);
    println!("{}", serde_json::to_string(&o).unwrap());
}
