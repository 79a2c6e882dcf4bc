//! The one place where the project's nalgebra types meet parry3d's glam types.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use parry3d_f64::math::{Pose, Rotation, Vector};

/// nalgebra vector → glam vector.
#[inline]
pub fn to_glam(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

/// glam vector → nalgebra vector.
#[inline]
pub fn from_glam(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

/// nalgebra unit quaternion → glam quaternion.
#[inline]
pub fn quat_to_glam(q: &UnitQuaternion<f64>) -> Rotation {
    let c = q.quaternion().coords; // (i, j, k, w)
    Rotation::from_xyzw(c.x, c.y, c.z, c.w)
}

/// glam quaternion → nalgebra unit quaternion (renormalised).
#[inline]
pub fn quat_from_glam(q: Rotation) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z))
}

/// Rigid pose (translation then rotation) for parry queries.
#[inline]
pub fn pose(position: &Vector3<f64>, orientation: &UnitQuaternion<f64>) -> Pose {
    Pose::from_parts(to_glam(position), quat_to_glam(orientation))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_exact() {
        let v = Vector3::new(1.5, -2.25, 3.125);
        assert_eq!(from_glam(to_glam(&v)), v);
        let q = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        let back = quat_from_glam(quat_to_glam(&q));
        assert!((back.quaternion().coords - q.quaternion().coords).norm() < 1e-15);
        // The rotation of a vector agrees between the two libraries.
        let p = pose(&Vector3::zeros(), &q);
        let r = from_glam(p.rotation * to_glam(&v));
        assert!((r - q * v).norm() < 1e-13);
    }
}
