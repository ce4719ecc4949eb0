//! A fixed pinhole camera above the table; ray-cast rendering of the scene with Lambertian
//! shading, projection of world points, and markers for reports.

use std::path::Path;

use image::{Rgb, RgbImage};
use nalgebra::{Isometry3, Point3, Vector3};
use parry3d::bounding_volume::{Aabb, BoundingVolume};
use parry3d::math::{Pose, Vector};
use parry3d::query::{Ray, RayCast};
use parry3d::shape::SharedShape;
use serde::{Deserialize, Serialize};

use crate::convert::{bowl_parts, link_shape, pose};
use crate::outcome::{CUBE_EDGE, TABLE_X, TABLE_Y};
use crate::{Robot, Scene, SimError};

/// Albedo of the table top (neutral light grey).
pub const TABLE_RGB: [u8; 3] = [170, 168, 162];
/// Colour where a ray misses the table.
pub const BACKGROUND_RGB: [u8; 3] = [40, 40, 44];
/// Albedo of the cube in [`crate::World::render`] (light wood).
pub const CUBE_RGB: [u8; 3] = [200, 150, 90];
/// Albedo of the arm in [`crate::World::render`] (dark grey).
pub const ARM_RGB: [u8; 3] = [95, 100, 110];

/// Camera placement and image size. The default is the training camera: 128 × 128 px,
/// 1.2 m above the point (0.45, 0, 0) looking straight down, image up = +x (away from the
/// robot), image right = −y, 40° field of view, which frames 0.87 m × 0.87 m of the table
/// (6.8 mm per pixel at the table: a small bowl spans about 18 px, a large one 26 px).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraConfig {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Camera centre, base frame, metres.
    pub eye: [f64; 3],
    /// Point the optical axis passes through.
    pub look_at: [f64; 3],
    /// Direction that appears upward in the image (must not be parallel to the view axis).
    pub up: [f64; 3],
    /// Vertical field of view, degrees (the horizontal one follows from the aspect ratio).
    pub fov_y_deg: f64,
    /// Direction towards the light (normalised internally).
    pub light_dir: [f64; 3],
    /// Ambient fraction of the shading, `0..=1`.
    pub ambient: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            width: 128,
            height: 128,
            eye: [0.45, 0.0, 1.2],
            look_at: [0.45, 0.0, 0.0],
            up: [1.0, 0.0, 0.0],
            fov_y_deg: 40.0,
            light_dir: [0.35, 0.25, 1.0],
            ambient: 0.35,
        }
    }
}

/// Orthonormal camera frame and tangent scales.
struct Frame {
    eye: Vector3<f64>,
    fwd: Vector3<f64>,
    right: Vector3<f64>,
    up: Vector3<f64>,
    tan_x: f64,
    tan_y: f64,
    w: f64,
    h: f64,
}

impl Frame {
    fn new(cam: &CameraConfig) -> Option<Frame> {
        let eye = Vector3::from(cam.eye);
        let fwd = (Vector3::from(cam.look_at) - eye).try_normalize(1e-12)?;
        let right = fwd.cross(&Vector3::from(cam.up)).try_normalize(1e-12)?;
        let up = right.cross(&fwd);
        let (w, h) = (cam.width.max(1) as f64, cam.height.max(1) as f64);
        let fov = cam.fov_y_deg.to_radians();
        if !(fov.is_finite() && fov > 0.0 && fov < std::f64::consts::PI) {
            return None;
        }
        let tan_y = (fov / 2.0).tan();
        Some(Frame {
            eye,
            fwd,
            right,
            up,
            tan_x: tan_y * w / h,
            tan_y,
            w,
            h,
        })
    }

    /// The unit direction of the ray through the centre of pixel `(i, j)`.
    fn ray_dir(&self, i: u32, j: u32) -> Vector3<f64> {
        let x = 2.0 * (i as f64 + 0.5) / self.w - 1.0;
        let y = 1.0 - 2.0 * (j as f64 + 0.5) / self.h;
        (self.fwd + self.right * (x * self.tan_x) + self.up * (y * self.tan_y)).normalize()
    }

    /// Image coordinates `(u, v)` of a base-frame point (see [`project`]; not clipped to
    /// the image), or `None` when it is not in front of the camera.
    fn image_coords(&self, p: Vector3<f64>) -> Option<(f64, f64)> {
        let d = p - self.eye;
        let z = d.dot(&self.fwd);
        if z.is_nan() || z <= 1e-9 {
            return None;
        }
        let x = d.dot(&self.right) / z / self.tan_x;
        let y = d.dot(&self.up) / z / self.tan_y;
        Some(((x + 1.0) / 2.0 * self.w, (1.0 - y) / 2.0 * self.h))
    }

    /// The pixels whose rays can meet `aabb`: every point of a box in front of the camera
    /// projects inside the hull of its corners' projections, so a pixel outside their
    /// bounding rectangle (widened by a pixel against rounding) cannot see the box. A box
    /// reaching behind the camera gets every pixel.
    fn pixel_rect(&self, aabb: &Aabb) -> PixelRect {
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for c in aabb.vertices() {
            let uv = self.image_coords(Vector3::new(c.x as f64, c.y as f64, c.z as f64));
            // Pixel `(i, j)`'s ray passes through `(u, v) = (i + ½, j + ½)`.
            let Some((i, j)) = uv
                .map(|(u, v)| (u - 0.5, v - 0.5))
                .filter(|(i, j)| i.is_finite() && j.is_finite())
            else {
                return PixelRect::EVERY;
            };
            lo = [lo[0].min(i.floor() - 1.0), lo[1].min(j.floor() - 1.0)];
            hi = [hi[0].max(i.ceil() + 1.0), hi[1].max(j.ceil() + 1.0)];
        }
        // Whole numbers (or ±∞ for no corner, which `as` saturates): exact as integers.
        PixelRect {
            lo: lo.map(|v| v as i64),
            hi: hi.map(|v| v as i64),
        }
    }
}

/// The pixels `lo ≤ (i, j) ≤ hi` whose rays can meet a box (see [`Frame::pixel_rect`]).
#[derive(Clone, Copy, Debug)]
struct PixelRect {
    lo: [i64; 2],
    hi: [i64; 2],
}

impl PixelRect {
    /// Every pixel.
    const EVERY: PixelRect = PixelRect {
        lo: [i64::MIN; 2],
        hi: [i64::MAX; 2],
    };

    /// The smallest rectangle holding all of `rects` (an empty one for none).
    fn union(rects: &[PixelRect]) -> PixelRect {
        rects.iter().fold(
            PixelRect {
                lo: [i64::MAX; 2],
                hi: [i64::MIN; 2],
            },
            |u, r| PixelRect {
                lo: [u.lo[0].min(r.lo[0]), u.lo[1].min(r.lo[1])],
                hi: [u.hi[0].max(r.hi[0]), u.hi[1].max(r.hi[1])],
            },
        )
    }

    /// The columns and rows of a `width × height` image inside the rectangle.
    fn clip(&self, width: u32, height: u32) -> (std::ops::Range<u32>, std::ops::Range<u32>) {
        let axis = |lo: i64, hi: i64, n: u32| {
            let start = lo.clamp(0, i64::from(n));
            let end = hi.saturating_add(1).clamp(start, i64::from(n));
            start as u32..end as u32
        };
        (
            axis(self.lo[0], self.hi[0], width),
            axis(self.lo[1], self.hi[1], height),
        )
    }

    fn contains(&self, i: u32, j: u32) -> bool {
        let (i, j) = (i64::from(i), i64::from(j));
        i >= self.lo[0] && i <= self.hi[0] && j >= self.lo[1] && j <= self.hi[1]
    }
}

/// Pixel coordinates `(u, v)` of a base-frame point (`u` rightwards, `v` downwards; pixel
/// `(i, j)` covers `[i, i+1) × [j, j+1)`), or `None` when it is behind the camera or outside
/// the image.
pub fn project(cam: &CameraConfig, p: [f64; 3]) -> Option<(f32, f32)> {
    let f = Frame::new(cam)?;
    let (u, v) = f.image_coords(Vector3::from(p))?;
    (u >= 0.0 && u < f.w && v >= 0.0 && v < f.h).then_some((u as f32, v as f32))
}

/// One part of a [`Solid`].
struct Part {
    pose: Pose,
    shape: SharedShape,
    /// The part's own bounding box, for cuboids only (the bowls' walls and square floors,
    /// the cube): their ray casts are exact, so a pixel that cannot see the box cannot see
    /// the part. A cylinder's ray cast (GJK) can report hits millimetres outside its
    /// box, so cylinders are tested wherever their solid is.
    cull: Option<Aabb>,
}

/// Something the renderer draws: parts of one albedo, tested only when a ray hits their
/// common bounding box, and each part only for the pixels that can see its own box.
struct Solid {
    aabb: Aabb,
    parts: Vec<Part>,
    albedo: [f64; 3],
}

impl Solid {
    fn new(parts: Vec<(Pose, SharedShape)>, rgb: [u8; 3]) -> Solid {
        let mut aabb = Aabb::new_invalid();
        let parts: Vec<_> = parts
            .into_iter()
            .map(|(pose, shape)| {
                let own = shape.compute_aabb(&pose);
                aabb.merge(&own);
                let cull = shape.as_cuboid().is_some().then_some(own);
                Part { pose, shape, cull }
            })
            .collect();
        Solid {
            aabb,
            parts,
            albedo: rgb.map(f64::from),
        }
    }
}

/// The bowls of a scene, one solid each.
fn solids_of_bowls(scene: &Scene) -> Vec<Solid> {
    scene
        .bowls
        .iter()
        .map(|b| {
            let parts = bowl_parts(b).iter().map(|p| p.parry()).collect();
            Solid::new(parts, b.kind.color.rgb())
        })
        .collect()
}

/// [`render`] plus the arm at `joints` (6 angles and the gripper channel; its collision
/// shapes) and the cube at `cube`.
pub(crate) fn render_state(
    robot: &Robot,
    scene: &Scene,
    joints: &[f64; 7],
    cube: &Isometry3<f64>,
    cam: &CameraConfig,
) -> RgbImage {
    let mut solids = solids_of_bowls(scene);
    let q: [f64; 6] = std::array::from_fn(|i| joints[i]);
    for (i, link) in robot.link_poses(&q, joints[6]).iter().enumerate() {
        let parts: Vec<_> = robot
            .link_colliders(i)
            .iter()
            .map(|(local, shape)| {
                let (s, fix) = link_shape(shape);
                (pose(&(link * local * fix)), s)
            })
            .collect();
        if !parts.is_empty() {
            solids.push(Solid::new(parts, ARM_RGB));
        }
    }
    let h = (CUBE_EDGE / 2.0) as f32;
    solids.push(Solid::new(
        vec![(pose(cube), SharedShape::cuboid(h, h, h))],
        CUBE_RGB,
    ));
    render_solids(&solids, cam)
}

/// Renders the scene (table and bowls; the arm and the cube are not drawn:
/// [`crate::World::render`] draws them too) as one ray per pixel against the bowls' parry
/// shapes and the table plane would: rays are cast only from pixels that can see a bowl's
/// bounding box, each box-shaped part only from pixels that can see its own box, and every
/// other pixel takes the camera's empty-table image. Lambertian shading
/// `albedo · (ambient + (1 − ambient) · max(0, n·l))`. Deterministic: same scene and
/// camera, same bytes. A degenerate camera (zero-length view axis, `up` parallel to it,
/// bad field of view) gives a background-coloured image.
pub fn render(scene: &Scene, cam: &CameraConfig) -> RgbImage {
    render_solids(&solids_of_bowls(scene), cam)
}

/// [`render`] for any solids above the table.
fn render_solids(solids: &[Solid], cam: &CameraConfig) -> RgbImage {
    let Some(f) = Frame::new(cam) else {
        return RgbImage::from_pixel(cam.width, cam.height, Rgb(BACKGROUND_RGB));
    };
    let shading = Shading::new(cam);
    // A pixel outside every solid's rectangle sees the empty table: start from that image
    // and cast rays only inside the rectangles.
    let mut img = empty_table(cam, &f, &shading);
    let origin = Vector::new(f.eye.x as f32, f.eye.y as f32, f.eye.z as f32);
    let rects: Vec<PixelRect> = solids.iter().map(|s| f.pixel_rect(&s.aabb)).collect();
    // A round bowl is 25 parts, of which a pixel's ray can meet only the few whose boxes
    // it sees: the others are skipped before their ray casts.
    let part_rects: Vec<Vec<Option<PixelRect>>> = solids
        .iter()
        .map(|s| {
            s.parts
                .iter()
                .map(|p| p.cull.map(|a| f.pixel_rect(&a)))
                .collect()
        })
        .collect();
    let (cols, rows) = PixelRect::union(&rects).clip(cam.width, cam.height);
    for j in rows {
        for i in cols.clone() {
            if !rects.iter().any(|r| r.contains(i, j)) {
                continue;
            }
            let d = f.ray_dir(i, j);
            let ray = Ray::new(origin, Vector::new(d.x as f32, d.y as f32, d.z as f32));
            let mut best = f32::MAX;
            let mut hit: Option<(usize, Vector)> = None;
            for (bi, ((b, r), prs)) in solids.iter().zip(&rects).zip(&part_rects).enumerate() {
                if !r.contains(i, j) || b.aabb.cast_local_ray(&ray, best, true).is_none() {
                    continue;
                }
                for (p, pr) in b.parts.iter().zip(prs) {
                    if pr.as_ref().is_some_and(|r| !r.contains(i, j)) {
                        continue;
                    }
                    if let Some(h) = p.shape.cast_ray_and_get_normal(&p.pose, &ray, best, true) {
                        best = h.time_of_impact;
                        hit = Some((bi, h.normal));
                    }
                }
            }
            // No hit: the pixel keeps the empty table's colour.
            if let Some((bi, n)) = hit {
                let mut n = Vector3::new(n.x as f64, n.y as f64, n.z as f64);
                if n.dot(&d) > 0.0 {
                    n = -n;
                }
                img.put_pixel(i, j, shading.shade(&solids[bi].albedo, n));
            }
        }
    }
    img
}

/// The camera's light and ambient fraction: Lambertian shading
/// `albedo · (ambient + (1 − ambient) · max(0, n·l))`.
struct Shading {
    light: Vector3<f64>,
    ambient: f64,
}

impl Shading {
    fn new(cam: &CameraConfig) -> Shading {
        let light = Vector3::from(cam.light_dir)
            .try_normalize(1e-12)
            .unwrap_or_else(Vector3::z);
        let ambient = if cam.ambient.is_finite() {
            cam.ambient.clamp(0.0, 1.0)
        } else {
            0.35
        };
        Shading { light, ambient }
    }

    fn shade(&self, albedo: &[f64; 3], n: Vector3<f64>) -> Rgb<u8> {
        let k = self.ambient + (1.0 - self.ambient) * n.dot(&self.light).max(0.0);
        Rgb(std::array::from_fn(|i| {
            (albedo[i] * k).round().clamp(0.0, 255.0) as u8
        }))
    }
}

/// Cameras whose empty-table image each thread keeps (evaluation, data generation and the
/// reports use one or two).
const EMPTY_TABLE_CACHE: usize = 4;

thread_local! {
    static EMPTY_TABLES: std::cell::RefCell<Vec<(CameraConfig, RgbImage)>> =
        const { std::cell::RefCell::new(Vec::new()) };
}

/// What the camera sees with nothing on the table: the table top (the plane z = 0 within
/// the table's extent, one flat shade) and the background. It depends on the camera only,
/// so each thread keeps it for the last few cameras.
fn empty_table(cam: &CameraConfig, f: &Frame, shading: &Shading) -> RgbImage {
    let cached = EMPTY_TABLES.with(|c| {
        c.borrow()
            .iter()
            .find(|(k, _)| k == cam)
            .map(|(_, img)| img.clone())
    });
    if let Some(img) = cached {
        return img;
    }
    let table = TABLE_RGB.map(f64::from);
    let table_px = shading.shade(&table, Vector3::z());
    let img = RgbImage::from_fn(cam.width, cam.height, |i, j| {
        let d = f.ray_dir(i, j);
        if d.z < 0.0 {
            let t = -f.eye.z / d.z;
            let p = f.eye + d * t;
            if p.x >= TABLE_X.0 && p.x <= TABLE_X.1 && p.y >= TABLE_Y.0 && p.y <= TABLE_Y.1 {
                return table_px;
            }
        }
        Rgb(BACKGROUND_RGB)
    });
    EMPTY_TABLES.with(|c| {
        let mut c = c.borrow_mut();
        if c.len() >= EMPTY_TABLE_CACHE {
            c.remove(0);
        }
        c.push((cam.clone(), img.clone()));
    });
    img
}

/// Marker styles for [`draw_marker`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Marker {
    /// An `×` with arms of the given half-size.
    Cross,
    /// A circle outline.
    Ring,
    /// A filled disc.
    Dot,
}

/// Draws a marker of `size` pixels (half-size / radius) centred at `at` (as returned by
/// [`project`]); parts outside the image are clipped.
pub fn draw_marker(img: &mut RgbImage, at: (f32, f32), marker: Marker, size: f32, color: [u8; 3]) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    if !(at.0.is_finite() && at.1.is_finite() && size.is_finite()) {
        return;
    }
    let r = size.clamp(0.0, 4096.0);
    let (cx, cy) = (at.0 - 0.5, at.1 - 0.5);
    let (x0, x1) = ((cx - r - 1.0).floor() as i64, (cx + r + 1.0).ceil() as i64);
    let (y0, y1) = ((cy - r - 1.0).floor() as i64, (cy + r + 1.0).ceil() as i64);
    for y in y0.max(0)..=y1.min(h - 1) {
        for x in x0.max(0)..=x1.min(w - 1) {
            let (dx, dy) = (x as f32 - cx, y as f32 - cy);
            let on = match marker {
                Marker::Cross => {
                    dx.abs() <= r && ((dx - dy).abs() <= 0.75 || (dx + dy).abs() <= 0.75)
                }
                Marker::Ring => ((dx * dx + dy * dy).sqrt() - r).abs() <= 0.75,
                Marker::Dot => dx * dx + dy * dy <= r * r,
            };
            if on {
                img.put_pixel(x as u32, y as u32, Rgb(color));
            }
        }
    }
}

/// Projects `p` and draws a marker there if it is in view; returns whether it was drawn.
pub fn mark_point(
    img: &mut RgbImage,
    cam: &CameraConfig,
    p: [f64; 3],
    marker: Marker,
    size: f32,
    color: [u8; 3],
) -> bool {
    match project(cam, p) {
        Some(at) => {
            draw_marker(img, at, marker, size, color);
            true
        }
        None => false,
    }
}

/// Pixel footprint of a bowl edge length `edge` at table level at the image centre.
pub fn pixels_per_metre(cam: &CameraConfig) -> Option<f64> {
    let f = Frame::new(cam)?;
    let centre = Point3::from(cam.look_at);
    let dist = (centre.coords - f.eye).norm();
    Some(f.h / (2.0 * dist * f.tan_y))
}

/// The image as `H × W × 3` bytes, row-major (what `RgbImage::into_raw` gives).
pub fn to_hwc(img: &RgbImage) -> Vec<u8> {
    img.as_raw().clone()
}

/// Writes the image as PNG.
pub fn save_png(img: &RgbImage, path: &Path) -> Result<(), SimError> {
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| SimError::Image {
            file: path.to_path_buf(),
            message: e.to_string(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        /// The culling rectangle is exact: no pixel outside it sees the box.
        #[test]
        fn every_pixel_that_sees_a_box_is_in_its_rect(
            c in (0.15f32..0.75, -0.3f32..0.3, 0.0f32..0.4),
            h in (0.005f32..0.3, 0.005f32..0.3, 0.005f32..0.3),
            size in prop_oneof![Just(32u32), Just(96), Just(128)],
        ) {
            let cam = CameraConfig { width: size, height: size, ..CameraConfig::default() };
            let f = Frame::new(&cam).unwrap();
            let aabb = Aabb::new(
                Vector::new(c.0 - h.0, c.1 - h.1, c.2 - h.2),
                Vector::new(c.0 + h.0, c.1 + h.1, c.2 + h.2),
            );
            let rect = f.pixel_rect(&aabb);
            let origin = Vector::new(f.eye.x as f32, f.eye.y as f32, f.eye.z as f32);
            let mut seen = 0;
            for j in 0..size {
                for i in 0..size {
                    let d = f.ray_dir(i, j);
                    let ray = Ray::new(origin, Vector::new(d.x as f32, d.y as f32, d.z as f32));
                    if aabb.cast_local_ray(&ray, f32::MAX, true).is_some() {
                        seen += 1;
                        prop_assert!(rect.contains(i, j), "pixel ({i}, {j}) sees the box");
                    }
                }
            }
            prop_assert!(seen > 0, "the box is in view");
        }
    }

    /// Renders that start from a kept empty-table image equal the first render with each
    /// camera, whichever cameras were kept or evicted in between.
    #[test]
    fn kept_empty_tables_give_the_images_of_fresh_ones() {
        let scene = crate::sample_scene(3, &crate::SceneSpec::default()).unwrap();
        let cams: Vec<CameraConfig> = (0..EMPTY_TABLE_CACHE as u32 + 2)
            .map(|k| CameraConfig {
                width: 40 + 8 * k,
                height: 36 + 4 * k,
                ambient: 0.2 + 0.1 * f64::from(k),
                ..CameraConfig::default()
            })
            .collect();
        let fresh: Vec<RgbImage> = cams.iter().map(|c| render(&scene, c)).collect();
        for round in 0..2 {
            for (c, img) in cams.iter().zip(&fresh).rev() {
                assert!(render(&scene, c) == *img, "round {round}, {c:?}");
            }
        }
    }

    /// What skipping parts by their own rectangles relies on: a cuboid part's ray cast
    /// hits only from pixels inside the part's rectangle (checked on every pixel of sampled
    /// scenes, three image sizes, the training camera and an oblique one), and parts of
    /// other shapes are never skipped.
    #[test]
    fn cuboid_parts_are_hit_only_from_pixels_in_their_rects() {
        let spec = crate::SceneSpec::default();
        let oblique = CameraConfig {
            eye: [-0.1, -0.5, 0.8],
            up: [0.0, 0.0, 1.0],
            fov_y_deg: 55.0,
            ..CameraConfig::default()
        };
        for seed in 0..12 {
            let scene = crate::sample_scene(seed, &spec).unwrap();
            let solids = solids_of_bowls(&scene);
            for (size, view) in [48u32, 96, 128]
                .into_iter()
                .flat_map(|s| [(s, CameraConfig::default()), (s, oblique.clone())])
            {
                let cam = CameraConfig {
                    width: size,
                    height: size,
                    ..view
                };
                let f = Frame::new(&cam).unwrap();
                let origin = Vector::new(f.eye.x as f32, f.eye.y as f32, f.eye.z as f32);
                let mut hits = 0;
                for part in solids.iter().flat_map(|s| &s.parts) {
                    let Some(aabb) = part.cull else {
                        assert!(part.shape.as_cuboid().is_none());
                        continue;
                    };
                    assert!(part.shape.as_cuboid().is_some());
                    let rect = f.pixel_rect(&aabb);
                    for j in 0..size {
                        for i in 0..size {
                            let d = f.ray_dir(i, j);
                            let ray =
                                Ray::new(origin, Vector::new(d.x as f32, d.y as f32, d.z as f32));
                            if part
                                .shape
                                .cast_ray(&part.pose, &ray, f32::MAX, true)
                                .is_some()
                            {
                                hits += 1;
                                assert!(rect.contains(i, j), "seed {seed}, {size} px: ({i}, {j})");
                            }
                        }
                    }
                }
                assert!(hits > 0, "seed {seed}: the walls are in view");
            }
        }
    }
}
