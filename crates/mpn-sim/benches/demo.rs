//! Seeded benchmarks of one demonstration: scripted trajectory + render (what dataset
//! generation needs), the physics success check alone (whole trajectories, and the same
//! through the steppable world with contact tracking), and everything together.
//!
//! `cargo bench -p mpn-sim --bench demo`

#![allow(missing_docs)] // criterion's macros generate undocumented items

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use mpn_sim::{
    demonstrate, execute, render, sample_scene, CameraConfig, DemoConfig, Robot, SceneSpec, World,
};

fn bench(c: &mut Criterion) {
    let robot = Robot::ur5().unwrap();
    let cfg = DemoConfig::default();
    let cam = CameraConfig::default();
    let spec = SceneSpec::default();
    let scenes: Vec<_> = (0..64).map(|s| sample_scene(s, &spec).unwrap()).collect();
    let demos: Vec<_> = scenes
        .iter()
        .map(|s| demonstrate(&robot, s, &cfg).unwrap())
        .collect();

    let mut i = 0usize;
    c.bench_function("sample+demonstrate+render", |b| {
        b.iter(|| {
            i = (i + 1) % 64;
            let s = sample_scene(i as u64, &spec).unwrap();
            let d = demonstrate(&robot, &s, &cfg).unwrap();
            black_box((d, render(&s, &cam)))
        })
    });
    let mut i = 0usize;
    c.bench_function("render", |b| {
        b.iter(|| {
            i = (i + 1) % 64;
            black_box(render(&scenes[i], &cam))
        })
    });
    let cam96 = CameraConfig {
        width: 96,
        height: 96,
        ..CameraConfig::default()
    };
    let mut i = 0usize;
    c.bench_function("render_96x96", |b| {
        b.iter(|| {
            i = (i + 1) % 64;
            black_box(render(&scenes[i], &cam96))
        })
    });
    let mut i = 0usize;
    c.bench_function("physics_execute", |b| {
        b.iter(|| {
            i = (i + 1) % 64;
            black_box(execute(&robot, &scenes[i], &demos[i].joints, demos[i].dt))
        })
    });
    let mut i = 0usize;
    c.bench_function("physics_world_step", |b| {
        b.iter(|| {
            i = (i + 1) % 64;
            let mut world = World::new(&robot, &scenes[i], demos[i].dt).unwrap();
            for row in &demos[i].joints {
                if world.step(&row.map(f64::from)).unwrap().is_ended() {
                    break;
                }
            }
            black_box(world.finish())
        })
    });
    let mut i = 0usize;
    c.bench_function("full_demonstration", |b| {
        b.iter(|| {
            i = (i + 1) % 64;
            let s = sample_scene(i as u64, &spec).unwrap();
            let d = demonstrate(&robot, &s, &cfg).unwrap();
            let img = render(&s, &cam);
            let o = execute(&robot, &s, &d.joints, d.dt);
            assert!(o.success);
            black_box((img, o))
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default();
    targets = bench
}
criterion_main!(benches);
