//! The arm: a 6-joint serial chain with a parallel gripper read from URDF ([`urdf`]),
//! forward kinematics ([`kinematics`]) and damped least-squares inverse kinematics
//! ([`ik`]), on nalgebra.

mod ik;
mod kinematics;
mod urdf;

use std::path::Path;

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::SimError;

/// The built-in robot description (`assets/robots/ur5.urdf`), embedded at compile time.
pub const UR5_URDF: &str = include_str!("../../../../assets/robots/ur5.urdf");

/// Name used in errors for the embedded URDF.
const EMBEDDED_NAME: &str = "<embedded assets/robots/ur5.urdf>";

/// The link whose frame is the tool centre point (TCP).
pub const TCP_LINK: &str = "tcp";

/// Home configuration of the UR5 (radians): tool pointing straight down with the fingers
/// along −y, TCP at (0.45, 0.00, 0.33) m in the base frame, elbow up, above the middle of
/// the placement region. Start states are sampled around it (see
/// [`crate::START_JOINT_NOISE`]).
pub const HOME_JOINTS: [f64; 6] = [
    -0.244999,
    -1.686012,
    1.772905,
    -1.657690,
    -std::f64::consts::FRAC_PI_2,
    -0.244999,
];

/// IK succeeds when the TCP position error is below this, metres.
pub const IK_POSITION_TOLERANCE: f64 = 1e-4;
/// IK succeeds when the TCP orientation error is below this, radians.
pub const IK_ORIENTATION_TOLERANCE: f64 = 1e-3;

/// A collision primitive of a link, in the link frame (URDF conventions: cylinders and
/// capsules along their local z axis).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum LinkShape {
    /// Box with the given half extents, metres.
    Box {
        /// Half extents along x, y, z.
        half_extents: [f64; 3],
    },
    /// Cylinder along local z.
    Cylinder {
        /// Radius, metres.
        radius: f64,
        /// Half of the length, metres.
        half_length: f64,
    },
    /// Capsule along local z (length excludes the caps).
    Capsule {
        /// Radius, metres.
        radius: f64,
        /// Half of the cylindrical part's length, metres.
        half_length: f64,
    },
    /// Sphere.
    Sphere {
        /// Radius, metres.
        radius: f64,
    },
}

/// One revolute joint of the arm chain.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmJoint {
    /// URDF joint name.
    pub name: String,
    /// Fixed transform from the previous joint's (rotated) frame to this joint's frame,
    /// including any fixed joints in between.
    pub origin: Isometry3<f64>,
    /// Rotation axis in this joint's frame (unit).
    pub axis: Unit<Vector3<f64>>,
    /// Lower position limit, radians (`-inf` for a continuous joint).
    pub lower: f64,
    /// Upper position limit, radians (`+inf` for a continuous joint).
    pub upper: f64,
    /// Velocity limit from the URDF, rad/s (informational).
    pub max_velocity: f64,
}

/// A prismatic gripper joint between a link and the chain.
#[derive(Clone, Debug, PartialEq)]
struct Prismatic {
    axis: Unit<Vector3<f64>>,
    /// Position when closed (gripper channel 1.0).
    lower: f64,
    /// Position when open (gripper channel 0.0).
    upper: f64,
}

/// Where a link sits: `frames[frame] * pre * slide(prismatic) * post`.
#[derive(Clone, Debug, PartialEq)]
struct Placement {
    frame: usize,
    pre: Isometry3<f64>,
    prismatic: Option<Prismatic>,
    post: Isometry3<f64>,
}

impl Placement {
    /// The root link: the base frame itself.
    fn root() -> Self {
        Placement {
            frame: 0,
            pre: Isometry3::identity(),
            prismatic: None,
            post: Isometry3::identity(),
        }
    }
}

/// A link: its placement on the chain and its collision primitives.
#[derive(Clone, Debug, PartialEq)]
struct LinkInfo {
    name: String,
    place: Placement,
    colliders: Vec<(Isometry3<f64>, LinkShape)>,
}

/// A link collider placed in the base frame by [`Robot::colliders`].
#[derive(Clone, Debug, PartialEq)]
pub struct PlacedCollider {
    /// Index of the link (stable across calls; one rigid body per link).
    pub link: usize,
    /// Pose of the link frame in the base frame.
    pub link_pose: Isometry3<f64>,
    /// Pose of the primitive in the link frame.
    pub local: Isometry3<f64>,
    /// The primitive.
    pub shape: LinkShape,
}

/// A 6-DoF serial arm with a parallel gripper, read from URDF.
///
/// The chain is the path of joints from the URDF root link to the link named
/// [`TCP_LINK`]; it must contain exactly six revolute (or continuous) joints plus any number
/// of fixed joints. Links off that path may hang from it through fixed joints and at most one
/// prismatic joint (the gripper fingers, driven by the gripper channel).
///
/// Besides the constructors below, `Robot::try_from(&urdf_rs::Robot)` builds one from an
/// already parsed description (its errors name the robot instead of a file).
#[derive(Clone, Debug, PartialEq)]
pub struct Robot {
    name: String,
    joints: Vec<ArmJoint>,
    tcp: Isometry3<f64>,
    links: Vec<LinkInfo>,
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl Robot {
    /// The built-in UR5 with its parallel gripper (`assets/robots/ur5.urdf`, embedded).
    pub fn ur5() -> Result<Self, SimError> {
        Self::from_urdf_str(UR5_URDF, EMBEDDED_NAME)
    }

    /// Reads a robot from a URDF file. Errors name the file and the offending element.
    pub fn from_urdf_file(path: &Path) -> Result<Self, SimError> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::UrdfIo {
            file: path.to_path_buf(),
            source,
        })?;
        Self::from_urdf_str(&text, &path.display().to_string())
    }

    /// Parses URDF text; `file` is used in error messages only.
    pub fn from_urdf_str(text: &str, file: &str) -> Result<Self, SimError> {
        let parsed = urdf_rs::read_from_string(text).map_err(|e| SimError::UrdfParse {
            file: file.to_string(),
            element: urdf::locate_bad_element(text),
            message: e.to_string(),
        })?;
        urdf::build(&parsed, file)
    }

    /// Robot name from the URDF `<robot name=…>`.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The six arm joints, base to tip.
    pub fn joints(&self) -> &[ArmJoint] {
        &self.joints
    }

    /// Position limits `(lower, upper)` of the six joints, radians.
    pub fn joint_limits(&self) -> [(f64, f64); 6] {
        std::array::from_fn(|i| (self.joints[i].lower, self.joints[i].upper))
    }

    /// Whether every joint is finite and within its limits (with `tol` radians of slack).
    pub fn within_limits(&self, q: &[f64; 6], tol: f64) -> bool {
        q.iter()
            .zip(&self.joints)
            .all(|(v, j)| v.is_finite() && *v >= j.lower - tol && *v <= j.upper + tol)
    }

    /// Clamps a configuration into the joint limits (non-finite entries become 0 clamped).
    pub fn clamp(&self, q: &[f64; 6]) -> [f64; 6] {
        std::array::from_fn(|i| {
            let v = if q[i].is_finite() { q[i] } else { 0.0 };
            v.clamp(self.joints[i].lower, self.joints[i].upper)
        })
    }

    /// The fixed transform from the last joint frame to the TCP.
    pub fn tcp_offset(&self) -> Isometry3<f64> {
        self.tcp
    }

    /// Number of links that carry colliders or frames (stable index space of
    /// [`PlacedCollider::link`]).
    pub fn link_count(&self) -> usize {
        self.links.len()
    }

    /// Names of the links, in [`PlacedCollider::link`] index order.
    pub fn link_names(&self) -> Vec<&str> {
        self.links.iter().map(|l| l.name.as_str()).collect()
    }

    /// Pose of every link in the base frame for joints `q` and gripper channel `gripper`
    /// (1.0 closed … 0.0 open; clamped to `[0, 1]`, NaN counts as closed).
    pub fn link_poses(&self, q: &[f64; 6], gripper: f64) -> Vec<Isometry3<f64>> {
        let f = self.frames(q);
        let g = if gripper.is_nan() {
            1.0
        } else {
            gripper.clamp(0.0, 1.0)
        };
        self.links
            .iter()
            .map(|l| {
                let p = &l.place;
                let slide = match &p.prismatic {
                    Some(s) => {
                        let pos = s.lower + (1.0 - g) * (s.upper - s.lower);
                        Isometry3::from_parts(
                            Translation3::from(s.axis.into_inner() * pos),
                            UnitQuaternion::identity(),
                        )
                    }
                    None => Isometry3::identity(),
                };
                f[p.frame] * p.pre * slide * p.post
            })
            .collect()
    }

    /// All link collision primitives placed for `q` and `gripper`.
    pub fn colliders(&self, q: &[f64; 6], gripper: f64) -> Vec<PlacedCollider> {
        let poses = self.link_poses(q, gripper);
        let mut out = Vec::new();
        for (i, (l, pose)) in self.links.iter().zip(poses).enumerate() {
            for (local, shape) in &l.colliders {
                out.push(PlacedCollider {
                    link: i,
                    link_pose: pose,
                    local: *local,
                    shape: shape.clone(),
                });
            }
        }
        out
    }

    /// Whether link `i` carries at least one collider.
    pub fn link_has_colliders(&self, i: usize) -> bool {
        self.links.get(i).is_some_and(|l| !l.colliders.is_empty())
    }

    /// Collider primitives of link `i` in its own frame.
    pub fn link_colliders(&self, i: usize) -> &[(Isometry3<f64>, LinkShape)] {
        self.links.get(i).map_or(&[], |l| l.colliders.as_slice())
    }
}

/// Tool-down orientation with the TCP x axis at `yaw` (radians, about base z):
/// `Rz(yaw) · Rx(π)`, so the TCP z axis points to −z (down).
pub fn tool_down(yaw: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(0.0, 0.0, yaw)
        * UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_ur5() {
        let r = Robot::ur5().unwrap();
        assert_eq!(r.joints().len(), 6);
        assert_eq!(r.joints()[2].name, "elbow_joint");
        assert!((r.tcp_offset().translation.z - (0.0823 + 0.065)).abs() < 1e-12);
    }

    #[test]
    fn errors_name_file_and_element() {
        let bad = UR5_URDF.replace("<parent link=\"forearm_link\"/>", "<parent link=\"nope\"/>");
        let e = Robot::from_urdf_str(&bad, "x.urdf")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("x.urdf") && e.contains("wrist_1_joint") && e.contains("nope"),
            "{e}"
        );
        let e = Robot::from_urdf_str("<robot><link", "y.urdf")
            .unwrap_err()
            .to_string();
        assert!(e.contains("y.urdf"), "{e}");
        let e = Robot::from_urdf_file(Path::new("/definitely/missing.urdf"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/definitely/missing.urdf"), "{e}");
        let no_tcp = UR5_URDF
            .replace("name=\"tcp\"", "name=\"tool\"")
            .replace("link=\"tcp\"", "link=\"tool\"");
        let e = Robot::from_urdf_str(&no_tcp, "z.urdf")
            .unwrap_err()
            .to_string();
        assert!(e.contains("z.urdf") && e.contains("tcp"), "{e}");
    }

    #[test]
    fn try_from_parsed_urdf_matches_from_urdf_str() {
        let parsed = urdf_rs::read_from_string(UR5_URDF).unwrap();
        assert_eq!(Robot::try_from(&parsed).unwrap(), Robot::ur5().unwrap());
        let mut broken = parsed.clone();
        broken.joints.retain(|j| j.name != "elbow_joint");
        let e = Robot::try_from(&broken).unwrap_err().to_string();
        assert!(e.contains(&parsed.name) && e.contains("root link"), "{e}");
    }
}
