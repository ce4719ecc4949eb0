//! Figures: captions wrap inside their image, the target marker shows on every bowl
//! colour, the rollout animation is the scene camera's view of the stepped world, picture
//! names match their format, and failed episodes are animated and listed in the report.

use std::path::Path;

use image::AnimationDecoder;
use mpn_data::NoProgress;
use mpn_eval::figures::{resized, FAILURES_DIR};
use mpn_eval::{
    annotated_scene, evaluate, failure_gifs, rollout_gif, scene_figure, write_report_with, Action,
    EvalCondition, EvalOptions, FailureGifOptions, Observation, Policy, SceneMarks, GIF_FRAMES,
};
use mpn_sim::{
    demonstrate, render, sample_scene, CameraConfig, Color, DemoConfig, Robot, SceneSpec, World,
};

fn big() -> CameraConfig {
    resized(&CameraConfig::default(), 256)
}

fn gif_frames(path: &Path) -> Vec<image::Frame> {
    let f = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    image::codecs::gif::GifDecoder::new(f)
        .unwrap()
        .into_frames()
        .collect_frames()
        .unwrap()
}

/// Mean absolute difference per channel over the top `h` rows, leaving out the top-left
/// corner (the time label) and pixels within `skip` of a bowl label.
fn mean_diff(a: &image::RgbaImage, b: &image::RgbImage) -> f64 {
    let (mut sum, mut n) = (0.0, 0.0);
    for (x, y, p) in b.enumerate_pixels() {
        if x < 80 && y < 30 {
            continue;
        }
        let q = a.get_pixel(x, y);
        for c in 0..3 {
            sum += (p.0[c] as f64 - q.0[c] as f64).abs();
            n += 1.0;
        }
    }
    sum / n
}

#[test]
fn long_captions_wrap_inside_the_image() {
    let scene = sample_scene(7, &SceneSpec::default()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let long = "heldout_words #3: \"the brick goes into the quadrilateral reddish dish, \
                slowly and carefully, then let go of it\""
        .to_string();
    let path = dir.path().join("scene.png");
    let caption = [
        long.clone(),
        "missed bowls, 16.2 cm from the target centre".into(),
    ];
    scene_figure(&path, &scene, &big(), &SceneMarks::default(), &caption).unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    // As wide as the camera image, however long the caption: it wraps, it is not cut.
    assert_eq!(img.width(), 256);
    let short = dir.path().join("short.png");
    scene_figure(
        &short,
        &scene,
        &big(),
        &SceneMarks::default(),
        &caption[1..],
    )
    .unwrap();
    let short_h = image::open(&short).unwrap().height();
    assert!(
        img.height() >= short_h + 3 * 14,
        "{} vs {short_h}",
        img.height()
    );
    // Ink stays off the right margin.
    let inked = (256..img.height()).any(|y| (251..256).any(|x| img.get_pixel(x, y).0[0] < 200));
    assert!(!inked);
    // Same inputs, same bytes.
    let again = dir.path().join("again.png");
    scene_figure(&again, &scene, &big(), &SceneMarks::default(), &caption).unwrap();
    assert_eq!(
        std::fs::read(&path).unwrap(),
        std::fs::read(&again).unwrap()
    );
}

#[test]
fn the_target_marker_shows_on_every_bowl_colour() {
    let cam = big();
    for color in Color::ALL {
        let scene = (0..500)
            .filter_map(|s| sample_scene(s, &SceneSpec::default()).ok())
            .find(|s| s.bowls[s.target].kind.color == color)
            .expect("a scene whose target has this colour");
        let plain = render(&scene, &cam);
        let marks = SceneMarks {
            target: Some(scene.target),
            landing: None,
        };
        let marked = annotated_scene(&scene, &cam, &marks);
        let (mut white, mut black) = (0, 0);
        for (p, q) in plain.pixels().zip(marked.pixels()) {
            if p != q {
                white += usize::from(q.0 == [255; 3]);
                black += usize::from(q.0 == [0; 3]);
            }
        }
        // A white band for dark bowls and black outlines for light ones, both drawn.
        assert!(
            white > 100 && black > 100,
            "{color:?}: white {white}, black {black}"
        );
    }
}

#[test]
fn the_rollout_is_the_scene_cameras_view_of_the_stepped_world() {
    let robot = Robot::ur5().unwrap();
    let scene = sample_scene(7, &SceneSpec::default()).unwrap();
    let demo = demonstrate(&robot, &scene, &DemoConfig::default()).unwrap();
    let cam = big();
    let dir = tempfile::tempdir().unwrap();
    let gif = dir.path().join("rollout.gif");
    let marks = SceneMarks {
        target: Some(scene.target),
        landing: None,
    };
    let caption = [
        "\"put the cube in the green bowl\"".to_string(),
        "success".into(),
    ];
    let write = |path: &Path| {
        rollout_gif(
            path,
            &robot,
            &scene,
            &cam,
            &demo.joints,
            demo.dt,
            &marks,
            &caption,
        )
        .unwrap()
    };
    write(&gif);
    let frames = gif_frames(&gif);
    assert_eq!(frames.len(), GIF_FRAMES);
    let first = frames[0].buffer();
    assert_eq!(first.width(), 256);
    assert!(first.height() > 256, "the caption is below the image");
    // The first frame is the world at its start, as the scene camera sees it (up to the
    // GIF palette and the marks); the last shows the cube elsewhere.
    let start = World::new(&robot, &scene, demo.dt).unwrap().render(&cam);
    let d0 = mean_diff(first, &start);
    let d_end = mean_diff(frames[GIF_FRAMES - 1].buffer(), &start);
    assert!(
        d0 < 6.0,
        "first frame differs from the scene camera's view by {d0}"
    );
    assert!(d_end > d0, "{d_end} vs {d0}");
    let (last, other) = (frames[GIF_FRAMES - 1].delay(), frames[1].delay());
    assert!(last.numer_denom_ms() > other.numer_denom_ms());
    // Deterministic.
    let again = dir.path().join("again.gif");
    write(&again);
    assert_eq!(std::fs::read(&gif).unwrap(), std::fs::read(&again).unwrap());
}

#[test]
fn pictures_are_written_in_the_format_their_name_says() {
    let robot = Robot::ur5().unwrap();
    let scene = sample_scene(7, &SceneSpec::default()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let jpg = dir.path().join("scene.jpg");
    let e = scene_figure(&jpg, &scene, &big(), &SceneMarks::default(), &[]).unwrap_err();
    assert!(e.to_string().contains(".png"), "{e}");
    assert!(!jpg.exists());
    let traj = vec![[0.0f32; 7]; 4];
    let png = dir.path().join("rollout.png");
    let e = rollout_gif(
        &png,
        &robot,
        &scene,
        &big(),
        &traj,
        0.05,
        &SceneMarks::default(),
        &[],
    )
    .unwrap_err();
    assert!(e.to_string().contains(".gif"), "{e}");
    assert!(!png.exists());
}

/// Holds the start pose with the cube in hand: every episode fails (never released).
struct Frozen {
    size: (usize, usize),
}

impl Policy for Frozen {
    fn image_size(&self) -> (usize, usize) {
        self.size
    }

    fn act(&self, obs: &[Observation<'_>]) -> mpn_eval::Result<Vec<Action>> {
        Ok(obs
            .iter()
            .map(|o| {
                let q = o.start_joints.map(|v| v as f32);
                let row = [q[0], q[1], q[2], q[3], q[4], q[5], 1.0];
                Action {
                    trajectory: vec![row; 20],
                    dt: 0.05,
                    goal: row,
                    ..Action::default()
                }
            })
            .collect())
    }

    fn sample_goals(
        &self,
        obs: &[Observation<'_>],
        passes: usize,
    ) -> mpn_eval::Result<Vec<Vec<[f32; 7]>>> {
        Ok(self
            .act(obs)?
            .into_iter()
            .map(|a| vec![a.goal; passes])
            .collect())
    }
}

#[test]
fn failed_episodes_are_animated_and_listed() {
    let opts = EvalOptions {
        checkpoint: "frozen".into(),
        episodes: 3,
        seed: 5,
        mc_samples: 0,
        camera: resized(&CameraConfig::default(), 48),
        conditions: vec![EvalCondition::Color, EvalCondition::SixBowls],
        ..EvalOptions::default()
    };
    let policy = Frozen { size: (48, 48) };
    let report = evaluate(&policy, &opts, &NoProgress).unwrap();
    assert!(report.episodes.iter().all(|e| !e.success));
    let dir = tempfile::tempdir().unwrap();
    let gif_opts = FailureGifOptions {
        per_condition: 2,
        total: 3,
        size: 96,
        ..FailureGifOptions::default()
    };
    let gifs = failure_gifs(&policy, &report, dir.path(), &gif_opts).unwrap();
    let picked: Vec<(EvalCondition, u64)> = gifs.iter().map(|g| (g.condition, g.index)).collect();
    assert_eq!(
        picked,
        [
            (EvalCondition::Color, 0),
            (EvalCondition::Color, 1),
            (EvalCondition::SixBowls, 0)
        ]
    );
    for g in &gifs {
        assert!(g.file.starts_with(FAILURES_DIR));
        assert_eq!(gif_frames(&dir.path().join(&g.file)).len(), GIF_FRAMES);
        assert_eq!(g.failure.as_deref(), Some("never_released"));
        assert!(g.replayed.starts_with("never released"), "{}", g.replayed);
    }
    let files = write_report_with(&report, dir.path(), &gifs).unwrap();
    assert_eq!(files.failure_gifs.len(), 3);
    let md = std::fs::read_to_string(&files.markdown).unwrap();
    for g in &gifs {
        assert!(md.contains(&g.file), "{md}");
        assert!(md.contains(&format!(
            "cargo xtask run --condition {} --index {} --seed 5",
            g.condition, g.index
        )));
    }
    // None asked for, none made.
    let none = FailureGifOptions {
        total: 0,
        ..gif_opts
    };
    assert!(failure_gifs(&policy, &report, dir.path(), &none)
        .unwrap()
        .is_empty());
}
