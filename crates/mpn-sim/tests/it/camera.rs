//! Camera: framing, pixel size of bowls, round vs square, projection, markers, PNG.

use mpn_sim::{
    draw_marker, pixels_per_metre, project, render, sample_scene, save_png, Bowl, BowlKind,
    CameraConfig, Color, Marker, Scene, SceneSpec, Shape, Size, HOME_JOINTS, PLACEMENT_X,
    PLACEMENT_Y, TABLE_RGB,
};

fn one_bowl(kind: BowlKind, x: f64, y: f64, yaw: f64) -> Scene {
    Scene {
        bowls: vec![Bowl { kind, x, y, yaw }],
        target: 0,
        start_joints: HOME_JOINTS,
        seed: 0,
    }
}

/// Pixels whose hue is the bowl's (red channel dominant for a red bowl).
fn count_red(img: &image::RgbImage) -> usize {
    img.pixels()
        .filter(|p| p[0] as i32 > p[1] as i32 + 60 && p[0] as i32 > p[2] as i32 + 60)
        .count()
}

#[test]
fn default_camera_frames_the_whole_placement_region() {
    let cam = CameraConfig::default();
    for x in [PLACEMENT_X.0 - 0.0875, PLACEMENT_X.1 + 0.0875] {
        for y in [PLACEMENT_Y.0 - 0.0875, PLACEMENT_Y.1 + 0.0875] {
            assert!(
                project(&cam, [x, y, 0.06]).is_some(),
                "({x}, {y}) out of view"
            );
        }
    }
    // Image up is +x, image right is −y.
    let (u0, v0) = project(&cam, [0.45, 0.0, 0.0]).unwrap();
    let (u1, v1) = project(&cam, [0.55, -0.1, 0.0]).unwrap();
    assert!(u1 > u0 && v1 < v0);
    assert!((u0 - 64.0).abs() < 1e-3 && (v0 - 64.0).abs() < 1e-3);
}

#[test]
fn a_small_bowl_spans_about_18_pixels_and_shapes_differ() {
    let cam = CameraConfig::default();
    let ppm = pixels_per_metre(&cam).unwrap();
    assert!((ppm * 0.125 - 18.3).abs() < 0.5, "{}", ppm * 0.125);
    let sq = render(
        &one_bowl(
            BowlKind::new(Size::Small, Shape::Square, Color::Red),
            0.45,
            0.0,
            0.0,
        ),
        &cam,
    );
    let rd = render(
        &one_bowl(
            BowlKind::new(Size::Small, Shape::Round, Color::Red),
            0.45,
            0.0,
            0.0,
        ),
        &cam,
    );
    let (a_sq, a_rd) = (count_red(&sq), count_red(&rd));
    // Top view of the rim: 18–21 px across (the rim is 5 cm above the table, nearer the camera).
    let side = (a_sq as f64).sqrt();
    assert!(side > 17.0 && side < 22.0, "square side {side} px");
    // Area ratio of square to inscribed disc is 4/π ≈ 1.27.
    let ratio = a_sq as f64 / a_rd as f64;
    assert!(ratio > 1.15 && ratio < 1.5, "{a_sq} vs {a_rd}");
    // The corner pixel of the square's footprint is bowl-coloured only for the square.
    let (u, v) = project(&cam, [0.45 + 0.055, -0.055, 0.05]).unwrap();
    let (p_sq, p_rd) = (
        sq.get_pixel(u as u32, v as u32),
        rd.get_pixel(u as u32, v as u32),
    );
    assert!(p_sq[0] > p_sq[1] + 60, "{p_sq:?}");
    let neutral = p_rd.0.iter().max().unwrap() - p_rd.0.iter().min().unwrap() < 15;
    assert!(
        neutral,
        "round bowl should leave the corner to the table: {p_rd:?}"
    );
}

#[test]
fn bowl_centres_project_onto_their_colour() {
    let cam = CameraConfig::default();
    for seed in 0..20 {
        let s = sample_scene(seed, &SceneSpec::six_bowls(None)).unwrap();
        let img = render(&s, &cam);
        for b in &s.bowls {
            let (u, v) = project(&cam, [b.x, b.y, 0.006]).unwrap();
            let p = img.get_pixel(u as u32, v as u32).0;
            let c = b.kind.color.rgb();
            // Floor facing up: albedo × (ambient + (1 − ambient)·l_z), same hue.
            let dominant = |x: [u8; 3]| (0..3).max_by_key(|&i| x[i]).unwrap();
            assert_eq!(
                dominant(p),
                dominant(c),
                "seed {seed} {b:?}: {p:?} vs {c:?}"
            );
            assert_ne!(p, [TABLE_RGB[0], TABLE_RGB[1], TABLE_RGB[2]]);
        }
    }
}

#[test]
fn markers_and_png_export() {
    let cam = CameraConfig::default();
    let s = sample_scene(7, &SceneSpec::default()).unwrap();
    let mut img = render(&s, &cam);
    let b = s.target_bowl();
    let at = project(&cam, [b.x, b.y, 0.0]).unwrap();
    draw_marker(&mut img, at, Marker::Dot, 2.0, [0, 0, 0]);
    assert_eq!(img.get_pixel(at.0 as u32, at.1 as u32).0, [0, 0, 0]);
    draw_marker(&mut img, (-50.0, 1e9), Marker::Ring, 5.0, [1, 2, 3]); // clipped, no panic
    draw_marker(&mut img, (f32::NAN, 3.0), Marker::Cross, 5.0, [1, 2, 3]);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scene.png");
    save_png(&img, &path).unwrap();
    let back = image::open(&path).unwrap().to_rgb8();
    assert_eq!(back, img);
    assert!(save_png(&img, &dir.path().join("no/such/dir/x.png")).is_err());
}

#[test]
fn resolution_is_configurable() {
    let s = sample_scene(2, &SceneSpec::default()).unwrap();
    let cam = CameraConfig {
        width: 96,
        height: 64,
        ..CameraConfig::default()
    };
    let img = render(&s, &cam);
    assert_eq!(img.dimensions(), (96, 64));
    assert_eq!(mpn_sim::to_hwc(&img).len(), 96 * 64 * 3);
}
