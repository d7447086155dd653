//! nalgebra ↔ message conversions, in one place: the geometry types are those of the nalgebra
//! `k` is built on, the messages those of `ugrasp-msgs` (neither is ours, so functions, not
//! `From`).

use ugrasp_msgs::{Point, Pose, Quaternion, Transform, Vector3};

use crate::nalgebra::{Isometry3, Quaternion as NQuaternion, UnitQuaternion, Vector3 as NVector3};

/// A vector as `geometry_msgs/Vector3`.
pub fn vector_msg(v: &NVector3<f64>) -> Vector3 {
    Vector3 { x: v.x, y: v.y, z: v.z }
}

/// A position as `geometry_msgs/Point`.
pub fn point_msg(p: &NVector3<f64>) -> Point {
    Point { x: p.x, y: p.y, z: p.z }
}

/// A rotation as `geometry_msgs/Quaternion`.
pub fn quaternion_msg(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }
}

/// The rotation of a `geometry_msgs/Quaternion`, normalised (a wire quaternion need not be).
pub fn rotation_of(q: &Quaternion) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(NQuaternion::new(q.w, q.x, q.y, q.z))
}

/// A pose as `geometry_msgs/Pose`.
pub fn pose_msg(pose: &Isometry3<f64>) -> Pose {
    Pose { position: point_msg(&pose.translation.vector), orientation: quaternion_msg(&pose.rotation) }
}

/// A pose as `geometry_msgs/Transform`.
pub fn transform_msg(pose: &Isometry3<f64>) -> Transform {
    Transform { translation: vector_msg(&pose.translation.vector), rotation: quaternion_msg(&pose.rotation) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_goes_to_messages_and_its_rotation_comes_back() {
        let pose = Isometry3::new(NVector3::new(0.1, -0.2, 0.3), NVector3::new(0.4, 0.5, -0.6));
        let (p, t) = (pose_msg(&pose), transform_msg(&pose));
        assert_eq!((p.position.x, p.position.y, p.position.z), (0.1, -0.2, 0.3));
        assert_eq!((t.translation.x, t.translation.y, t.translation.z), (0.1, -0.2, 0.3));
        // w first in nalgebra's constructor, last on the wire: a swap would fail here.
        assert!(rotation_of(&p.orientation).angle_to(&pose.rotation) < 1e-12);
        assert!(rotation_of(&t.rotation).angle_to(&pose.rotation) < 1e-12);
        let unnormalised = Quaternion { x: 0.0, y: 0.0, z: 2.0, w: 2.0 };
        assert!((rotation_of(&unnormalised).angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }
}
