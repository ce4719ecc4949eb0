//! nalgebra (public, f64) ↔ glam/parry/rapier (private, f32) conversions, and the bowl
//! geometry shared by physics and the renderer.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use parry3d::math::{Pose, Rotation, Vector};

use crate::robot::LinkShape;
use crate::scene::{Bowl, BOWL_FLOOR, BOWL_WALL};
use crate::{Shape, ROUND_BOWL_SEGMENTS};

/// nalgebra isometry → parry/rapier pose.
pub(crate) fn pose(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

/// parry/rapier pose → nalgebra isometry.
pub(crate) fn iso(p: &Pose) -> Isometry3<f64> {
    let (t, q) = (p.translation, p.rotation);
    Isometry3::from_parts(
        Translation3::new(t.x as f64, t.y as f64, t.z as f64),
        UnitQuaternion::new_normalize(nalgebra::Quaternion::new(
            q.w as f64, q.x as f64, q.y as f64, q.z as f64,
        )),
    )
}

/// parry/rapier vector → array.
pub(crate) fn arr(v: Vector) -> [f64; 3] {
    [v.x as f64, v.y as f64, v.z as f64]
}

/// Rotation taking parry's cylinder axis (local y) to local z.
pub(crate) fn y_to_z() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
    )
}

/// The parry shape of a link primitive and the fix-up to put before it (parry's
/// cylinders run along local y, URDF's along z).
pub(crate) fn link_shape(shape: &LinkShape) -> (parry3d::shape::SharedShape, Isometry3<f64>) {
    use parry3d::shape::SharedShape;
    match *shape {
        LinkShape::Box { half_extents: h } => (
            SharedShape::cuboid(h[0] as f32, h[1] as f32, h[2] as f32),
            Isometry3::identity(),
        ),
        LinkShape::Cylinder {
            radius,
            half_length,
        } => (
            SharedShape::cylinder(half_length as f32, radius as f32),
            y_to_z(),
        ),
        LinkShape::Capsule {
            radius,
            half_length,
        } => (
            SharedShape::capsule_z(half_length as f32, radius as f32),
            Isometry3::identity(),
        ),
        LinkShape::Sphere { radius } => (SharedShape::ball(radius as f32), Isometry3::identity()),
    }
}

/// A primitive of a bowl in the base frame.
#[derive(Clone, Copy, Debug)]
pub(crate) enum PartShape {
    /// Box with half extents.
    Cuboid([f64; 3]),
    /// Cylinder along the part's z axis.
    CylinderZ { radius: f64, half_height: f64 },
}

/// One primitive of a bowl: pose in the base frame and shape.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Part {
    pub pose: Isometry3<f64>,
    pub shape: PartShape,
}

impl Part {
    /// The parry shape and its pose (cylinders rotated onto z).
    pub(crate) fn parry(&self) -> (Pose, parry3d::shape::SharedShape) {
        match self.shape {
            PartShape::Cuboid(h) => (
                pose(&self.pose),
                parry3d::shape::SharedShape::cuboid(h[0] as f32, h[1] as f32, h[2] as f32),
            ),
            PartShape::CylinderZ {
                radius,
                half_height,
            } => (
                pose(&(self.pose * y_to_z())),
                parry3d::shape::SharedShape::cylinder(half_height as f32, radius as f32),
            ),
        }
    }
}

fn local(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
}

/// Walls and floor of a bowl (base frame). Round bowls: a ring of
/// [`ROUND_BOWL_SEGMENTS`] wall boxes whose outer faces are tangent to the circle of
/// diameter `edge`, and a cylindrical floor; square bowls: four wall boxes and a box floor.
pub(crate) fn bowl_parts(b: &Bowl) -> Vec<Part> {
    let r = b.edge() / 2.0;
    let h = b.height();
    let t = BOWL_WALL;
    let at = b.pose();
    let mut parts = Vec::new();
    match b.kind.shape {
        Shape::Round => {
            let n = ROUND_BOWL_SEGMENTS;
            let half_len = r * (std::f64::consts::PI / n as f64).tan();
            for k in 0..n {
                let th = std::f64::consts::TAU * k as f64 / n as f64;
                let rc = r - t / 2.0;
                parts.push(Part {
                    pose: at * local(rc * th.cos(), rc * th.sin(), h / 2.0, th),
                    shape: PartShape::Cuboid([t / 2.0, half_len, h / 2.0]),
                });
            }
            parts.push(Part {
                pose: at * local(0.0, 0.0, BOWL_FLOOR / 2.0, 0.0),
                shape: PartShape::CylinderZ {
                    radius: r - t / 2.0,
                    half_height: BOWL_FLOOR / 2.0,
                },
            });
        }
        Shape::Square => {
            for s in [-1.0, 1.0] {
                parts.push(Part {
                    pose: at * local(s * (r - t / 2.0), 0.0, h / 2.0, 0.0),
                    shape: PartShape::Cuboid([t / 2.0, r, h / 2.0]),
                });
                parts.push(Part {
                    pose: at * local(0.0, s * (r - t / 2.0), h / 2.0, 0.0),
                    shape: PartShape::Cuboid([r - t, t / 2.0, h / 2.0]),
                });
            }
            parts.push(Part {
                pose: at * local(0.0, 0.0, BOWL_FLOOR / 2.0, 0.0),
                shape: PartShape::Cuboid([r - t / 2.0, r - t / 2.0, BOWL_FLOOR / 2.0]),
            });
        }
    }
    parts
}
