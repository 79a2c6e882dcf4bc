//! Adapter of the `dem` crate to [`DemBackend`]: sub-steps with the hydrodynamic loads held
//! fixed, then computes the occupancy of every particle on the fluid grid.
//!
//! Gravity rule (DESIGN §3): in a coupled run the submerged weight reaches the particles
//! through the fluid's (ρ̄ − ρ)g term, so [`DemAdapter::new`] refuses a DEM world with gravity
//! on. A dry DEM run (bed generation) uses the `dem` crate directly with full gravity.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;

use dem::{Dem, Gravity, Particles, Vec3};
use parry3d_f64::math::Vector as GVector;
use parry3d_f64::shape::Shape;

use super::{DemBackend, GridDescription, ParticleProperties, SideState, check_len};
use crate::CouplerError;
use crate::backend::fluid::to_message;
use crate::occupancy::{
    self, Body, GridSpec, InsideQuery, Occupancy, OccupancyParams, OccupancyScratch,
};
use crate::schema::{self, DemDiagnostics, HydroLoads, ParticleKinematics, StepControl};

/// Point-inside query of a parry shape (the DEM's convex particles).
struct ParryInside {
    shape: Arc<dyn Shape>,
    radius_m: f64,
}

impl InsideQuery for ParryInside {
    fn contains_local(&self, p: [f64; 3]) -> bool {
        self.shape.contains_local_point(GVector::new(p[0], p[1], p[2]))
    }
    fn bounding_radius_m(&self) -> f64 {
        self.radius_m
    }
}

/// The `dem` crate as the DEM side of a coupled run.
pub struct DemAdapter {
    dem: Dem,
    particles: Particles,
    density_kg_m3: Vec<f64>,
    volume_m3: Vec<f64>,
    ids: Vec<u32>,
    params: OccupancyParams,
    grid: Option<GridSpec>,
    occ: Occupancy,
    occ_scratch: OccupancyScratch,
    ext_f: Vec<Vec3>,
    ext_t: Vec<Vec3>,
    contact_impulse: Vec<Vec3>,
    velocity_before: Vec<Vec3>,
    occ_msg: schema::Occupancy,
    inside: Vec<Option<ParryInside>>,
}

impl DemAdapter {
    /// Wraps a DEM solver and its particles. Errors if the DEM world applies gravity (the
    /// coupled formulation gets the submerged weight from the fluid) or ids exceed `u32`.
    pub fn new(
        dem: Dem,
        particles: Particles,
        params: OccupancyParams,
    ) -> Result<Self, CouplerError> {
        if let Gravity::On { acceleration_m_s2 } = dem.world().gravity {
            return Err(CouplerError::InvalidInput {
                what: "DEM gravity".into(),
                detail: format!(
                    "a coupled DEM must not apply gravity ({:?} m/s² given): the fluid's (ρ̄ − ρ)g term already gives the particles their submerged weight; build the DEM world with Gravity::Off",
                    [acceleration_m_s2.x, acceleration_m_s2.y, acceleration_m_s2.z]
                ),
            });
        }
        if params.samples_per_axis == 0 {
            return Err(CouplerError::InvalidInput {
                what: "occupancy.samples_per_axis".into(),
                detail: "0; use at least 1 sample per axis".into(),
            });
        }
        let n = particles.len();
        let mut ids = Vec::with_capacity(n);
        let mut volume = Vec::with_capacity(n);
        for k in 0..n {
            let id = u32::try_from(particles.id[k]).map_err(|_| CouplerError::InvalidInput {
                what: format!("particle id {}", particles.id[k]),
                detail: "ids must fit in 32 bits for the schema; renumber the particles".into(),
            })?;
            ids.push(id);
            let v = if particles.shape[k].is_ball() {
                4.0 / 3.0 * std::f64::consts::PI * particles.radius_m[k].powi(3)
            } else {
                particles.shapes.get(particles.shape[k]).map_or(0.0, |s| s.volume_m3)
            };
            volume.push(v);
        }
        let density = (0..n).map(|k| particles.mass_kg[k] / volume[k]).collect();
        let inside = (0..n)
            .map(|k| {
                if particles.shape[k].is_ball() {
                    None
                } else {
                    particles.shapes.get(particles.shape[k]).map(|s| ParryInside {
                        shape: s.geometry.clone(),
                        radius_m: s.bounding_radius_m,
                    })
                }
            })
            .collect();
        Ok(Self {
            dem,
            density_kg_m3: density,
            volume_m3: volume,
            ids,
            params,
            grid: None,
            occ: Occupancy::default(),
            occ_scratch: OccupancyScratch::default(),
            ext_f: vec![Vec3::zeros(); n],
            ext_t: vec![Vec3::zeros(); n],
            contact_impulse: vec![Vec3::zeros(); n],
            velocity_before: vec![Vec3::zeros(); n],
            occ_msg: crate::backend::fluid::empty_occupancy_message(),
            inside,
            particles,
        })
    }

    /// The particles (read-only; for diagnostics and verification).
    pub fn particles(&self) -> &Particles {
        &self.particles
    }

    /// Contact impulse Σ ½(fᵏ + fᵏ⁺¹)Δt_sub of each particle over the last step, N·s (the
    /// velocity-Verlet impulse of the contact forces, particle–particle plus walls).
    pub fn contact_impulse_n_s(&self) -> &[Vec3] {
        &self.contact_impulse
    }

    /// The last occupancy (internal form).
    pub fn occupancy(&self) -> &Occupancy {
        &self.occ
    }

    fn compute_occupancy(&mut self, step: u64) -> Result<(), CouplerError> {
        let grid = self.grid.as_ref().ok_or_else(|| CouplerError::Protocol {
            side: "dem".into(),
            step,
            detail: "occupancy requested before the fluid grid arrived (start not called)".into(),
        })?;
        let p = &self.particles;
        let inside = &self.inside;
        // The integration runs on every core: a recorder waits for it to end.
        let busy = crate::record::busy_stage();
        occupancy::compute_with(
            grid,
            &self.params,
            p.len(),
            |k| {
                let x = p.position_m[k];
                let body = match &inside[k] {
                    None => Body::Sphere { radius_m: p.radius_m[k] },
                    Some(s) => {
                        let q = p.orientation[k].coords;
                        Body::General { shape: s, orientation: [q.x, q.y, q.z, q.w] }
                    }
                };
                ([x.x, x.y, x.z], body)
            },
            &mut self.occ_scratch,
            &mut self.occ,
        );
        drop(busy);
        to_message(grid, &self.occ, step, &mut self.occ_msg);
        Ok(())
    }

    fn kinematics(&self, step: u64) -> ParticleKinematics {
        let p = &self.particles;
        ParticleKinematics {
            step,
            ids: self.ids.clone().into(),
            positions_m: flat(&p.position_m).into(),
            velocities_m_s: flat(&p.velocity_m_s).into(),
            angular_velocities_rad_s: flat(&p.omega_rad_s).into(),
            orientations: flat_quats(&p.orientation).into(),
        }
    }
}

impl DemBackend for DemAdapter {
    fn properties(&self) -> ParticleProperties {
        ParticleProperties {
            ids: self.ids.clone().into(),
            density_kg_m3: self.density_kg_m3.clone().into(),
            volume_m3: self.volume_m3.clone().into(),
            mass_kg: self.particles.mass_kg.clone().into(),
            stable_dt_sub_s: if self.particles.is_empty() {
                f64::INFINITY
            } else {
                self.dem.stable_step(&self.particles).dt_s
            },
        }
    }

    fn start(
        &mut self,
        grid: &GridDescription,
    ) -> Result<(ParticleKinematics, schema::Occupancy), CouplerError> {
        let spec = grid.spec();
        spec.validate()?;
        let p = &self.particles;
        let centres: Vec<[f64; 3]> = p.position_m.iter().map(|x| [x.x, x.y, x.z]).collect();
        let bodies: Vec<Body> = p.radius_m.iter().map(|r| Body::Sphere { radius_m: *r }).collect();
        occupancy::validate_bodies(&spec, &centres, &bodies)?;
        self.grid = Some(spec);
        self.compute_occupancy(0)?;
        Ok((self.kinematics(0), self.occ_msg.clone()))
    }

    fn save_state(&mut self) -> Result<Option<SideState>, CouplerError> {
        let p = &self.particles;
        let mut s = SideState::default();
        s.put_u32s("ids", self.ids.clone());
        s.put_f64s("position_m", flat(&p.position_m));
        s.put_f64s("velocity_m_s", flat(&p.velocity_m_s));
        s.put_f64s("omega_rad_s", flat(&p.omega_rad_s));
        s.put_f64s("orientation_ijkw", flat_quats(&p.orientation));
        if let Some(h) = p.contacts.history() {
            s.put_u32s("contact_pairs", h.pairs.iter().flatten().copied().collect());
            s.put_f64s("contact_xi_m", flat(&h.xi));
            s.put_f64s("contact_wall_xi_m", flat(&h.wall_xi));
            s.put_f64s("contact_ref_pos_m", flat(&h.ref_pos));
            s.put_f64s("contact_force_n", flat(&h.force));
            s.put_f64s("contact_torque_n_m", flat(&h.torque));
            s.put_scalar("contact_walls", h.n_walls as f64);
            s.put_scalar("contact_skin_m", h.skin_m);
            s.put_scalar("contact_rebuilds", h.rebuilds as f64);
        }
        Ok(Some(s))
    }

    fn restore_state(&mut self, mut s: SideState) -> Result<(), CouplerError> {
        let side = "dem";
        let n = self.particles.len();
        if s.take_u32s(side, "ids")? != self.ids {
            return Err(CouplerError::Checkpoint {
                path: "(dem side)".into(),
                detail: "its particle ids differ from this run's (order or content): resume with the run folder's own bed".into(),
            });
        }
        let p = &mut self.particles;
        p.position_m = vec3s(s.take_f64s(side, "position_m", 3 * n)?);
        p.velocity_m_s = vec3s(s.take_f64s(side, "velocity_m_s", 3 * n)?);
        p.omega_rad_s = vec3s(s.take_f64s(side, "omega_rad_s", 3 * n)?);
        let q = s.take_f64s(side, "orientation_ijkw", 4 * n)?;
        p.orientation = q
            .chunks_exact(4)
            .map(|c| dem::Quat::new_unchecked(nalgebra::Quaternion::new(c[3], c[0], c[1], c[2])))
            .collect();
        if s.u32s.contains_key("contact_pairs") {
            let pairs = s.take_u32s(side, "contact_pairs")?;
            if pairs.len() % 2 != 0 {
                return Err(CouplerError::Checkpoint {
                    path: "(dem side)".into(),
                    detail: format!("contact_pairs has {} entries, not pairs", pairs.len()),
                });
            }
            let np = pairs.len() / 2;
            let walls = s.scalar(side, "contact_walls")?;
            if !(walls >= 0.0 && walls.fract() == 0.0 && walls < 1e6) {
                return Err(CouplerError::Checkpoint {
                    path: "(dem side)".into(),
                    detail: format!("contact_walls = {walls} is not a wall count"),
                });
            }
            let nw = walls as usize;
            let h = dem::ContactHistory {
                pairs: pairs.chunks_exact(2).map(|c| [c[0], c[1]]).collect(),
                xi: vec3s(s.take_f64s(side, "contact_xi_m", 3 * np)?),
                wall_xi: vec3s(s.take_f64s(side, "contact_wall_xi_m", 3 * n * nw)?),
                n_walls: nw,
                skin_m: s.scalar(side, "contact_skin_m")?,
                ref_pos: vec3s(s.take_f64s(side, "contact_ref_pos_m", 3 * n)?),
                force: vec3s(s.take_f64s(side, "contact_force_n", 3 * n)?),
                torque: vec3s(s.take_f64s(side, "contact_torque_n_m", 3 * n)?),
                rebuilds: s.scalar(side, "contact_rebuilds")? as u64,
            };
            p.restore_contacts(h)?;
        } else {
            p.contacts.invalidate();
        }
        Ok(())
    }

    fn advance(
        &mut self,
        ctl: &StepControl,
        loads: &HydroLoads,
    ) -> Result<(ParticleKinematics, schema::Occupancy, DemDiagnostics), CouplerError> {
        let t0 = Instant::now();
        let n = self.particles.len();
        check_len("fluid", ctl.step, "loads.force_n", loads.force_n.len(), 3 * n)?;
        check_len("fluid", ctl.step, "loads.torque_n_m", loads.torque_n_m.len(), 3 * n)?;
        if loads.ids.as_slice() != self.ids.as_slice() {
            return Err(CouplerError::Protocol {
                side: "fluid".into(),
                step: ctl.step,
                detail: "loads.ids differ from the DEM's particle ids (order or content)".into(),
            });
        }
        if ctl.n_sub == 0 {
            return Err(CouplerError::InvalidInput {
                what: "step control n_sub".into(),
                detail: "0; at least 1 sub-step".into(),
            });
        }
        for k in 0..n {
            let f = &loads.force_n[3 * k..3 * k + 3];
            let t = &loads.torque_n_m[3 * k..3 * k + 3];
            self.ext_f[k] = Vec3::new(f[0], f[1], f[2]);
            self.ext_t[k] = Vec3::new(t[0], t[1], t[2]);
            self.contact_impulse[k] = Vec3::zeros();
        }
        // Sub-steps one by one (bitwise the same as one call with n_sub), to measure the contact
        // impulse: velocity Verlet applies ½(fᵏ + fᵏ⁺¹)Δt_sub per sub-step.
        let dt_sub = ctl.dt_s / ctl.n_sub as f64;
        let mut report = dem::AdvanceReport::default();
        let mut worst_overlap = 0.0f64;
        for _ in 0..ctl.n_sub {
            let had = self.particles.contacts.force_n().len() == n;
            for k in 0..n {
                self.velocity_before[k] = self.particles.velocity_m_s[k];
                if had {
                    self.contact_impulse[k] +=
                        self.particles.contacts.force_n()[k] * (0.5 * dt_sub);
                }
            }
            report = self.dem.advance(&mut self.particles, &self.ext_f, &self.ext_t, dt_sub, 1)?;
            worst_overlap = worst_overlap.max(report.max_overlap_ratio);
            for k in 0..n {
                if had {
                    self.contact_impulse[k] +=
                        self.particles.contacts.force_n()[k] * (0.5 * dt_sub);
                } else {
                    // First sub-step of the run: the start-of-step force was computed inside
                    // `advance`; recover the impulse from the momentum change.
                    let m = self.particles.mass_kg[k];
                    self.contact_impulse[k] =
                        (self.particles.velocity_m_s[k] - self.velocity_before[k]) * m
                            - self.ext_f[k] * dt_sub;
                }
            }
        }
        let t1 = Instant::now();
        self.compute_occupancy(ctl.step + 1)?;
        let kin = self.kinematics(ctl.step + 1);
        let mut stage = BTreeMap::new();
        stage.insert("dem_substeps".to_string(), (t1 - t0).as_secs_f64());
        stage.insert("occupancy".to_string(), t1.elapsed().as_secs_f64());
        let diag = DemDiagnostics {
            step: ctl.step,
            contact_count: report.contacts as u64,
            max_overlap_ratio: worst_overlap,
            n_sub: ctl.n_sub,
            stage_time_s: stage,
        };
        // From the free list: the worker gives the last reply's lists back (`Occupancy::recycle`).
        Ok((kin, self.occ_msg.pooled_clone(), diag))
    }
}

/// Vectors as a flat x, y, z array.
fn flat(v: &[Vec3]) -> Vec<f64> {
    v.iter().flat_map(|x| [x.x, x.y, x.z]).collect()
}

/// Unit quaternions as a flat i, j, k, w array.
fn flat_quats(q: &[dem::Quat]) -> Vec<f64> {
    q.iter().flat_map(|q| [q.coords.x, q.coords.y, q.coords.z, q.coords.w]).collect()
}

/// A flat x, y, z array as vectors (the length is checked by the caller).
fn vec3s(v: Vec<f64>) -> Vec<Vec3> {
    v.chunks_exact(3).map(|c| Vec3::new(c[0], c[1], c[2])).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dem_with(gravity: Gravity) -> Result<Dem, CouplerError> {
        let world = dem::World::new(Vec3::zeros(), Vec3::new(0.1, 0.1, 0.1), [true; 3], gravity)?;
        Ok(Dem::new(world, dem::ContactLaw::default(), dem::DemParams::default())?)
    }

    #[test]
    fn a_coupled_dem_with_gravity_is_refused() -> Result<(), CouplerError> {
        let mut p = Particles::new();
        p.push_ball(1, 0, Vec3::new(0.05, 0.05, 0.05), 0.005, 2000.0)?;
        let e = DemAdapter::new(
            dem_with(Gravity::earth_minus_y())?,
            p.clone(),
            OccupancyParams::default(),
        )
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
        assert!(e.contains("must not apply gravity"), "{e}");
        assert!(DemAdapter::new(dem_with(Gravity::Off)?, p, OccupancyParams::default()).is_ok());
        Ok(())
    }
}
