//! The domain: bounds, periodic axes (minimum image), plane walls, and gravity (explicit).

use nalgebra::Vector3;

use crate::DemError;
use crate::contact::ContactLaw;
use crate::error::check_param;

/// Gravity, always stated explicitly: a coupled run gets the submerged weight from the fluid
/// and must use [`Gravity::Off`]; a dry run (bed generation) applies full gravity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Gravity {
    /// No body force from the DEM side (coupled runs: the fluid supplies the weight).
    Off,
    /// A uniform acceleration, m/s².
    On {
        /// The acceleration vector, m/s² (the project's vertical is y: (0, −9.81, 0)).
        acceleration_m_s2: Vector3<f64>,
    },
}

impl Gravity {
    /// Earth gravity along −y, 9.81 m/s² (the project's vertical axis).
    pub fn earth_minus_y() -> Self {
        Gravity::On { acceleration_m_s2: Vector3::new(0.0, -9.81, 0.0) }
    }

    /// The acceleration vector (zero when off), m/s².
    pub fn vector(&self) -> Vector3<f64> {
        match self {
            Gravity::Off => Vector3::zeros(),
            Gravity::On { acceleration_m_s2 } => *acceleration_m_s2,
        }
    }
}

/// A plane wall; particles live on the side the normal points to.
#[derive(Debug, Clone, PartialEq)]
pub struct Wall {
    /// Name used in messages (e.g. "floor").
    pub name: String,
    /// A point of the plane, m.
    pub point_m: Vector3<f64>,
    /// Unit normal pointing into the domain.
    pub normal: Vector3<f64>,
}

impl Wall {
    /// A wall through `point_m` with inward normal `normal` (normalised here).
    pub fn new(name: &str, point_m: Vector3<f64>, normal: Vector3<f64>) -> Result<Self, DemError> {
        let n = normal.norm();
        check_param(
            n > 0.0 && n.is_finite(),
            &format!("wall '{name}'.normal |n|"),
            n,
            "> 0",
            "a plane needs a direction",
        )?;
        Ok(Self { name: name.to_string(), point_m, normal: normal / n })
    }
}

/// The DEM domain.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    /// Lower corner of the domain, m.
    pub min_m: Vector3<f64>,
    /// Upper corner of the domain, m.
    pub max_m: Vector3<f64>,
    /// Periodic axes (x, y, z); positions are wrapped and contacts use the minimum image.
    pub periodic: [bool; 3],
    /// Plane walls.
    pub walls: Vec<Wall>,
    /// Gravity (explicit, no default).
    pub gravity: Gravity,
    /// Law for particle–wall contacts; `None` uses the particle–particle law.
    pub wall_law: Option<ContactLaw>,
}

impl World {
    /// A domain with no walls. Along non-periodic axes a particle leaving [min, max] is an error.
    pub fn new(
        min_m: Vector3<f64>,
        max_m: Vector3<f64>,
        periodic: [bool; 3],
        gravity: Gravity,
    ) -> Result<Self, DemError> {
        for a in 0..3 {
            check_param(
                max_m[a] > min_m[a] && (max_m[a] - min_m[a]).is_finite(),
                &format!("world.max_m[{a}] - world.min_m[{a}]"),
                max_m[a] - min_m[a],
                "> 0 and finite",
                "the domain must have a positive extent on every axis",
            )?;
        }
        Ok(Self { min_m, max_m, periodic, walls: Vec::new(), gravity, wall_law: None })
    }

    /// A closed box: six walls on the faces of [min, max].
    pub fn closed_box(
        min_m: Vector3<f64>,
        max_m: Vector3<f64>,
        gravity: Gravity,
    ) -> Result<Self, DemError> {
        let mut w = Self::new(min_m, max_m, [false; 3], gravity)?;
        let names = [["x-min", "x-max"], ["y-min", "y-max"], ["z-min", "z-max"]];
        for a in 0..3 {
            let mut n = Vector3::zeros();
            n[a] = 1.0;
            w.walls.push(Wall::new(names[a][0], min_m, n)?);
            w.walls.push(Wall::new(names[a][1], max_m, -n)?);
        }
        Ok(w)
    }

    /// Adds a wall (builder style).
    pub fn with_wall(mut self, wall: Wall) -> Self {
        self.walls.push(wall);
        self
    }

    /// Extent of the domain, m.
    pub fn extent_m(&self) -> Vector3<f64> {
        self.max_m - self.min_m
    }

    /// Minimum-image separation vector `b − a`.
    #[inline(always)]
    pub fn min_image(&self, d: Vector3<f64>, ext: &Vector3<f64>) -> Vector3<f64> {
        let mut d = d;
        for a in 0..3 {
            if self.periodic[a] {
                let l = ext[a];
                if d[a] > 0.5 * l {
                    d[a] -= l;
                } else if d[a] < -0.5 * l {
                    d[a] += l;
                }
            }
        }
        d
    }

    /// Wraps a position into [min, max) along periodic axes.
    #[inline(always)]
    pub fn wrap(&self, x: &mut Vector3<f64>, ext: &Vector3<f64>) {
        for a in 0..3 {
            if self.periodic[a] {
                if x[a] >= self.max_m[a] {
                    x[a] -= ext[a];
                } else if x[a] < self.min_m[a] {
                    x[a] += ext[a];
                }
            }
        }
    }
}
