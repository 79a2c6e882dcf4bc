//! A DEM-side backend with prescribed motion: spheres move at constant velocity and spin,
//! whatever the loads (which it records). Used to drag a sphere steadily through the fluid
//! (occupancy smoothness) and as the simplest third-party-style backend of the trait.

use std::collections::BTreeMap;

use super::{DemBackend, GridDescription, ParticleProperties};
use crate::CouplerError;
use crate::backend::fluid::{empty_occupancy_message, to_message};
use crate::occupancy::{self, Body, GridSpec, Occupancy, OccupancyParams, OccupancyScratch};
use crate::schema::{self, DemDiagnostics, HydroLoads, ParticleKinematics, StepControl};

/// One prescribed sphere: `(id, radius_m, density_kg_m3, position_m, velocity_m_s, omega_rad_s)`.
pub type PrescribedSphere = (u32, f64, f64, [f64; 3], [f64; 3], [f64; 3]);

/// Spheres in prescribed uniform motion.
pub struct PrescribedSpheres {
    ids: Vec<u32>,
    radius_m: Vec<f64>,
    density_kg_m3: Vec<f64>,
    position_m: Vec<[f64; 3]>,
    velocity_m_s: Vec<[f64; 3]>,
    omega_rad_s: Vec<[f64; 3]>,
    grid: Option<GridSpec>,
    occ: Occupancy,
    occ_scratch: OccupancyScratch,
    occ_msg: schema::Occupancy,
    last_loads: Vec<f64>,
}

impl PrescribedSpheres {
    /// Spheres `(id, radius_m, density_kg_m3, position_m, velocity_m_s, omega_rad_s)`.
    pub fn new(spheres: &[PrescribedSphere]) -> Result<Self, CouplerError> {
        for s in spheres {
            if !(s.1 > 0.0 && s.2 > 0.0) {
                return Err(CouplerError::InvalidInput {
                    what: format!("prescribed sphere {}", s.0),
                    detail: format!("radius {} m and density {} kg/m³ must be > 0", s.1, s.2),
                });
            }
        }
        Ok(Self {
            ids: spheres.iter().map(|s| s.0).collect(),
            radius_m: spheres.iter().map(|s| s.1).collect(),
            density_kg_m3: spheres.iter().map(|s| s.2).collect(),
            position_m: spheres.iter().map(|s| s.3).collect(),
            velocity_m_s: spheres.iter().map(|s| s.4).collect(),
            omega_rad_s: spheres.iter().map(|s| s.5).collect(),
            grid: None,
            occ: Occupancy::default(),
            occ_scratch: OccupancyScratch::default(),
            occ_msg: empty_occupancy_message(),
            last_loads: Vec::new(),
        })
    }

    /// Hydrodynamic force of the last step, N, 3 per sphere.
    pub fn last_force_n(&self) -> &[f64] {
        &self.last_loads
    }

    fn occupancy(&mut self, step: u64) -> Result<(), CouplerError> {
        let g = self.grid.as_ref().ok_or_else(|| CouplerError::Protocol {
            side: "dem".into(),
            step,
            detail: "occupancy before start".into(),
        })?;
        let (pos, rad) = (&self.position_m, &self.radius_m);
        occupancy::compute_with(
            g,
            &OccupancyParams::default(),
            pos.len(),
            |k| (pos[k], Body::Sphere { radius_m: rad[k] }),
            &mut self.occ_scratch,
            &mut self.occ,
        );
        to_message(g, &self.occ, step, &mut self.occ_msg);
        Ok(())
    }

    fn kinematics(&self, step: u64) -> ParticleKinematics {
        let flat = |v: &[[f64; 3]]| -> Vec<f64> { v.iter().flatten().copied().collect() };
        ParticleKinematics {
            step,
            ids: self.ids.clone().into(),
            positions_m: flat(&self.position_m).into(),
            velocities_m_s: flat(&self.velocity_m_s).into(),
            angular_velocities_rad_s: flat(&self.omega_rad_s).into(),
            orientations: self
                .ids
                .iter()
                .flat_map(|_| [0.0, 0.0, 0.0, 1.0])
                .collect::<Vec<_>>()
                .into(),
        }
    }
}

impl DemBackend for PrescribedSpheres {
    fn properties(&self) -> ParticleProperties {
        let vol: Vec<f64> =
            self.radius_m.iter().map(|r| 4.0 / 3.0 * std::f64::consts::PI * r * r * r).collect();
        ParticleProperties {
            ids: self.ids.clone().into(),
            density_kg_m3: self.density_kg_m3.clone().into(),
            mass_kg: vol
                .iter()
                .zip(&self.density_kg_m3)
                .map(|(v, d)| v * d)
                .collect::<Vec<_>>()
                .into(),
            volume_m3: vol.into(),
            stable_dt_sub_s: f64::INFINITY,
        }
    }

    fn start(
        &mut self,
        grid: &GridDescription,
    ) -> Result<(ParticleKinematics, schema::Occupancy), CouplerError> {
        let g = grid.spec();
        g.validate()?;
        let bodies: Vec<Body> =
            self.radius_m.iter().map(|r| Body::Sphere { radius_m: *r }).collect();
        occupancy::validate_bodies(&g, &self.position_m, &bodies)?;
        self.grid = Some(g);
        self.occupancy(0)?;
        Ok((self.kinematics(0), self.occ_msg.clone()))
    }

    fn advance(
        &mut self,
        ctl: &StepControl,
        loads: &HydroLoads,
    ) -> Result<(ParticleKinematics, schema::Occupancy, DemDiagnostics), CouplerError> {
        self.last_loads.clone_from(&loads.force_n.0);
        let l = self.grid.as_ref().map(|g| g.length_m()).unwrap_or([f64::INFINITY; 3]);
        let periodic = self.grid.as_ref().map(|g| g.periodic).unwrap_or([false; 3]);
        let o = self.grid.as_ref().map(|g| g.origin_m).unwrap_or([0.0; 3]);
        for (x, v) in self.position_m.iter_mut().zip(&self.velocity_m_s) {
            for a in 0..3 {
                x[a] += v[a] * ctl.dt_s;
                if periodic[a] {
                    x[a] = o[a] + (x[a] - o[a]).rem_euclid(l[a]);
                }
            }
        }
        self.occupancy(ctl.step + 1)?;
        let diag = DemDiagnostics {
            step: ctl.step,
            contact_count: 0,
            max_overlap_ratio: 0.0,
            n_sub: ctl.n_sub,
            stage_time_s: BTreeMap::new(),
        };
        Ok((self.kinematics(ctl.step + 1), self.occ_msg.clone(), diag))
    }
}
