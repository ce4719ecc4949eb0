use mpn_sim::*;
fn main() {
    let r = Robot::ur5().unwrap();
    let cfg = DemoConfig::default();
    let mut vmax: f64 = 0.0;
    let mut jmax = [0.0f64; 6];
    for seed in 0..2000 {
        let s = sample_scene(seed, &SceneSpec::six_bowls(None)).unwrap();
        let d = demonstrate(&r, &s, &cfg).unwrap();
        for w in d.joints.windows(2) {
            for j in 0..6 {
                let v = ((w[1][j] - w[0][j]) as f64 / d.dt).abs();
                vmax = vmax.max(v);
            }
        }
        for j in 0..6 {
            jmax[j] = jmax[j].max((d.joints.last().unwrap()[j] as f64 - s.start_joints[j]).abs());
        }
    }
    println!("max joint speed {vmax:.3} rad/s; max joint travel {jmax:.3?}");
    // IK stats
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let (mut ok, mut tried, mut maxe, mut local_fail) = (0, 0, 0.0f64, 0);
    let t = std::time::Instant::now();
    while tried < 2000 {
        let q: [f64; 6] = [
            HOME_JOINTS[0] + rng.random_range(-1.2..1.2),
            rng.random_range(-2.6..-0.6),
            rng.random_range(0.3..2.6),
            rng.random_range(-3.0..-0.3),
            rng.random_range(-2.5..-0.6),
            rng.random_range(-3.1..3.1),
        ];
        let p = r.fk(&q);
        let v = p.translation.vector;
        if v.z < 0.02 || v.z > 0.6 || v.xy().norm() < 0.2 || v.xy().norm() > 0.8 {
            continue;
        }
        tried += 1;
        match r.ik(&p, &HOME_JOINTS) {
            Ok(s) => {
                let (pe, _) = r.pose_error(&s, &p);
                maxe = maxe.max(pe);
                if pe < 1e-3 {
                    ok += 1;
                }
            }
            Err(e) => println!("fail {e} q={q:?}"),
        }
        if r.ik_local(&p, &HOME_JOINTS).is_err() {
            local_fail += 1;
        }
    }
    println!("ik {ok}/{tried} max err {maxe:.2e} m; local-from-home failures {local_fail}; {:.3} ms/target", t.elapsed().as_secs_f64() * 1e3 / tried as f64);
}
