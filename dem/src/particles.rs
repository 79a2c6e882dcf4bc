//! Particle state as a struct of arrays, with stable ids; also carries the contact history.

use nalgebra::{UnitQuaternion, Vector3};

use crate::DemError;
use crate::neighbor::{ContactHistory, ContactState};
use crate::shape::{ConvexShape, ShapeHandle, ShapeTable};

/// Vector type of the crate (nalgebra).
pub type Vec3 = Vector3<f64>;
/// Orientation type of the crate (nalgebra unit quaternion, body → world).
pub type Quat = UnitQuaternion<f64>;

/// All particles, one array per field (index = internal slot; `id` is the stable name).
///
/// The contact history (tangential spring displacements per pair and per wall) and the last
/// contact forces live here too, so the complete DEM state is caller-owned. Internal slots may be
/// reordered only by [`Particles::sort_spatially`]; ids never change.
#[derive(Debug, Clone, Default)]
pub struct Particles {
    /// Stable id of each particle.
    pub id: Vec<u64>,
    /// Size class (index into the bed specification's classes; 0 if unused).
    pub class: Vec<u16>,
    /// Shape handle ([`ShapeHandle::BALL`] for spheres).
    pub shape: Vec<ShapeHandle>,
    /// Radius (of the sphere, or of the bounding sphere of a convex shape), m.
    pub radius_m: Vec<f64>,
    /// Mass, kg.
    pub mass_kg: Vec<f64>,
    /// Principal moments of inertia in the body frame, kg m².
    pub inertia_kg_m2: Vec<Vec3>,
    /// Centre-of-mass position, m.
    pub position_m: Vec<Vec3>,
    /// Velocity, m/s.
    pub velocity_m_s: Vec<Vec3>,
    /// Angular velocity (world frame), rad/s.
    pub omega_rad_s: Vec<Vec3>,
    /// Orientation, body → world.
    pub orientation: Vec<Quat>,
    /// Convex shapes referred to by `shape`.
    pub shapes: ShapeTable,
    /// Contact history, neighbour list and last contact forces (solver-maintained state).
    pub contacts: ContactState,
}

impl Particles {
    /// Restores a contact state saved by [`ContactState::history`] for these particles (same
    /// set, same order, same walls): the next advance continues bitwise as the saved run.
    pub fn restore_contacts(&mut self, h: ContactHistory) -> Result<(), DemError> {
        let mut cs = std::mem::take(&mut self.contacts);
        let r = cs.restore(self, h);
        self.contacts = cs;
        r
    }

    /// An empty set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.id.len()
    }

    /// Whether there are no particles.
    pub fn is_empty(&self) -> bool {
        self.id.is_empty()
    }

    /// Adds a solid sphere at rest; returns its slot.
    pub fn push_ball(
        &mut self,
        id: u64,
        class: u16,
        position_m: Vec3,
        radius_m: f64,
        density_kg_m3: f64,
    ) -> Result<usize, DemError> {
        crate::error::check_param(
            radius_m > 0.0 && radius_m.is_finite(),
            &format!("particle {id} radius_m"),
            radius_m,
            "> 0",
            "a sphere needs a size",
        )?;
        crate::error::check_param(
            density_kg_m3 > 0.0 && density_kg_m3.is_finite(),
            &format!("particle {id} density_kg_m3"),
            density_kg_m3,
            "> 0",
            "a particle needs mass",
        )?;
        let m = density_kg_m3 * 4.0 / 3.0 * std::f64::consts::PI * radius_m.powi(3);
        let i = 0.4 * m * radius_m * radius_m;
        self.push_raw(id, class, ShapeHandle::BALL, position_m, radius_m, m, Vec3::repeat(i));
        Ok(self.len() - 1)
    }

    /// Adds a convex particle at rest with the given orientation; returns its slot.
    pub fn push_convex(
        &mut self,
        id: u64,
        class: u16,
        shape: ShapeHandle,
        position_m: Vec3,
        orientation: Quat,
        density_kg_m3: f64,
    ) -> Result<usize, DemError> {
        let s: &ConvexShape = self.shapes.get(shape).ok_or_else(|| DemError::Shape {
            reason: format!("particle {id}: shape handle {} is not in the shape table", shape.0),
        })?;
        crate::error::check_param(
            density_kg_m3 > 0.0 && density_kg_m3.is_finite(),
            &format!("particle {id} density_kg_m3"),
            density_kg_m3,
            "> 0",
            "a particle needs mass",
        )?;
        let m = density_kg_m3 * s.volume_m3;
        let inertia = s.unit_inertia_m5 * density_kg_m3;
        let r = s.bounding_radius_m;
        self.push_raw(id, class, shape, position_m, r, m, inertia);
        let k = self.len() - 1;
        self.orientation[k] = orientation;
        Ok(k)
    }

    fn push_raw(
        &mut self,
        id: u64,
        class: u16,
        shape: ShapeHandle,
        x: Vec3,
        r: f64,
        m: f64,
        inertia: Vec3,
    ) {
        self.id.push(id);
        self.class.push(class);
        self.shape.push(shape);
        self.radius_m.push(r);
        self.mass_kg.push(m);
        self.inertia_kg_m2.push(inertia);
        self.position_m.push(x);
        self.velocity_m_s.push(Vec3::zeros());
        self.omega_rad_s.push(Vec3::zeros());
        self.orientation.push(Quat::identity());
        self.contacts.invalidate();
    }

    /// Whether all particles are balls (the fast path).
    pub fn all_balls(&self) -> bool {
        self.shape.iter().all(|s| s.is_ball())
    }

    /// Total kinetic energy (translation + rotation), J; a deterministic sum.
    pub fn kinetic_energy_j(&self) -> f64 {
        let mut e = 0.0;
        for i in 0..self.len() {
            let w_b = self.orientation[i].inverse() * self.omega_rad_s[i];
            e += 0.5 * self.mass_kg[i] * self.velocity_m_s[i].norm_squared()
                + 0.5 * (self.inertia_kg_m2[i].component_mul(&w_b)).dot(&w_b);
        }
        e
    }

    /// Total mass, kg.
    pub fn total_mass_kg(&self) -> f64 {
        self.mass_kg.iter().sum()
    }

    /// Slot of a stable id (linear search).
    pub fn slot_of(&self, id: u64) -> Option<usize> {
        self.id.iter().position(|&x| x == id)
    }

    /// Removes the particles for which `keep(slot)` is false; returns their ids. The contact
    /// history is reset (the neighbour list is rebuilt on the next step).
    pub fn retain(&mut self, keep: impl Fn(usize) -> bool) -> Vec<u64> {
        let keep_v: Vec<bool> = (0..self.len()).map(&keep).collect();
        let removed: Vec<u64> =
            (0..self.len()).filter(|&i| !keep_v[i]).map(|i| self.id[i]).collect();
        if removed.is_empty() {
            return removed;
        }
        fn filt<T: Clone>(v: &mut Vec<T>, k: &[bool]) {
            let mut i = 0;
            v.retain(|_| {
                i += 1;
                k[i - 1]
            });
        }
        filt(&mut self.id, &keep_v);
        filt(&mut self.class, &keep_v);
        filt(&mut self.shape, &keep_v);
        filt(&mut self.radius_m, &keep_v);
        filt(&mut self.mass_kg, &keep_v);
        filt(&mut self.inertia_kg_m2, &keep_v);
        filt(&mut self.position_m, &keep_v);
        filt(&mut self.velocity_m_s, &keep_v);
        filt(&mut self.omega_rad_s, &keep_v);
        filt(&mut self.orientation, &keep_v);
        self.contacts = ContactState::default();
        removed
    }

    /// Reorders the slots along a cell-major space-filling order (cells of `cell_m`) so that
    /// neighbours are near in memory; ids are unchanged. Contact history is carried over.
    pub fn sort_spatially(&mut self, min_m: &Vec3, cell_m: f64) {
        let n = self.len();
        let key = |x: &Vec3| -> (i64, i64, i64) {
            let c = (x - min_m) / cell_m;
            (c.y.floor() as i64, c.z.floor() as i64, c.x.floor() as i64)
        };
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by_key(|&i| (key(&self.position_m[i]), i));
        let mut new_of_old = vec![0u32; n];
        for (new, &old) in order.iter().enumerate() {
            new_of_old[old] = new as u32;
        }
        fn permute<T: Clone>(v: &mut Vec<T>, order: &[usize]) {
            let p: Vec<T> = order.iter().map(|&i| v[i].clone()).collect();
            *v = p;
        }
        permute(&mut self.id, &order);
        permute(&mut self.class, &order);
        permute(&mut self.shape, &order);
        permute(&mut self.radius_m, &order);
        permute(&mut self.mass_kg, &order);
        permute(&mut self.inertia_kg_m2, &order);
        permute(&mut self.position_m, &order);
        permute(&mut self.velocity_m_s, &order);
        permute(&mut self.omega_rad_s, &order);
        permute(&mut self.orientation, &order);
        self.contacts.permute(&order, &new_of_old);
    }
}
