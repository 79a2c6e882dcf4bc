//! Particle shapes: balls (fast path) and convex parry3d shapes (cuboids, convex hulls).

use std::sync::Arc;

use nalgebra::Vector3;
use parry3d_f64::shape::{ConvexPolyhedron, Cuboid, Shape};

use crate::DemError;
use crate::convert::{from_glam, quat_from_glam, to_glam};

/// Handle of a particle's shape: [`ShapeHandle::BALL`] or an index into [`ShapeTable`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ShapeHandle(pub u32);

impl ShapeHandle {
    /// A sphere whose radius is the particle's `radius_m`.
    pub const BALL: ShapeHandle = ShapeHandle(u32::MAX);

    /// Whether this is the ball fast path.
    #[inline]
    pub fn is_ball(self) -> bool {
        self.0 == u32::MAX
    }
}

/// A convex, non-spherical particle shape in its principal frame (centre of mass at the
/// origin, principal axes along x, y, z), so the body frame of a particle is its principal
/// frame.
#[derive(Clone)]
pub struct ConvexShape {
    /// The parry3d geometry, in the principal frame.
    pub geometry: Arc<dyn Shape>,
    /// Radius of the bounding sphere about the centre of mass, m.
    pub bounding_radius_m: f64,
    /// Volume, m³.
    pub volume_m3: f64,
    /// Principal moments of inertia per unit density, m⁵ (multiply by ρ for kg m²).
    pub unit_inertia_m5: Vector3<f64>,
    /// Vertices in the principal frame, m (used for wall contacts).
    pub vertices_m: Vec<Vector3<f64>>,
}

impl std::fmt::Debug for ConvexShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ConvexShape")
            .field("bounding_radius_m", &self.bounding_radius_m)
            .field("volume_m3", &self.volume_m3)
            .field("vertices", &self.vertices_m.len())
            .finish()
    }
}

impl ConvexShape {
    /// A box with the given half extents, m.
    pub fn cuboid(half_extents_m: Vector3<f64>) -> Result<Self, DemError> {
        if half_extents_m.iter().any(|h| h.is_nan() || *h <= 0.0 || !h.is_finite()) {
            return Err(DemError::Shape {
                reason: format!(
                    "cuboid half extents must be positive and finite, got {half_extents_m:?}"
                ),
            });
        }
        let c = Cuboid::new(to_glam(&half_extents_m));
        let h = half_extents_m;
        let mut vertices_m = Vec::with_capacity(8);
        for sx in [-1.0, 1.0] {
            for sy in [-1.0, 1.0] {
                for sz in [-1.0, 1.0] {
                    vertices_m.push(Vector3::new(sx * h.x, sy * h.y, sz * h.z));
                }
            }
        }
        let mp = c.mass_properties(1.0);
        Ok(Self {
            geometry: Arc::new(c),
            bounding_radius_m: h.norm(),
            volume_m3: 8.0 * h.x * h.y * h.z,
            unit_inertia_m5: from_glam(mp.principal_inertia()),
            vertices_m,
        })
    }

    /// The convex hull of points (m), recentred on its centre of mass and rotated into its
    /// principal frame.
    pub fn convex_hull(points_m: &[Vector3<f64>]) -> Result<Self, DemError> {
        let pts: Vec<_> = points_m.iter().map(to_glam).collect();
        let hull = ConvexPolyhedron::from_convex_hull(&pts).ok_or_else(|| DemError::Shape {
            reason: format!(
                "the convex hull of {} points is degenerate (need at least 4 non-coplanar points)",
                points_m.len()
            ),
        })?;
        let mp = hull.mass_properties(1.0);
        let com = from_glam(mp.local_com);
        let frame = quat_from_glam(mp.principal_inertia_local_frame);
        let local: Vec<Vector3<f64>> =
            hull.points().iter().map(|p| frame.inverse() * (from_glam(*p) - com)).collect();
        let glam_pts: Vec<_> = local.iter().map(to_glam).collect();
        let hull2 = ConvexPolyhedron::from_convex_hull(&glam_pts).ok_or_else(|| {
            DemError::Shape { reason: "the recentred convex hull is degenerate".to_string() }
        })?;
        let mp2 = hull2.mass_properties(1.0);
        let volume_m3 = 1.0 / mp2.inv_mass;
        let bounding_radius_m = local.iter().map(|p| p.norm()).fold(0.0, f64::max);
        Ok(Self {
            geometry: Arc::new(hull2),
            bounding_radius_m,
            volume_m3,
            unit_inertia_m5: from_glam(mp.principal_inertia()),
            vertices_m: local,
        })
    }
}

/// The convex shapes used by a particle set; particles refer to them by [`ShapeHandle`].
#[derive(Debug, Clone, Default)]
pub struct ShapeTable {
    /// The shapes, indexed by `ShapeHandle.0`.
    pub shapes: Vec<ConvexShape>,
}

impl ShapeTable {
    /// Adds a shape and returns its handle.
    pub fn add(&mut self, shape: ConvexShape) -> ShapeHandle {
        self.shapes.push(shape);
        ShapeHandle((self.shapes.len() - 1) as u32)
    }

    /// The shape of a non-ball handle.
    pub fn get(&self, h: ShapeHandle) -> Option<&ConvexShape> {
        self.shapes.get(h.0 as usize)
    }
}
