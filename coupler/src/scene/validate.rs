//! Semantic checks of a parsed scene (ranges, consistency between sections, particle geometry,
//! time steps), collecting every problem, and the derived quantities of a valid scene.

use std::collections::{BTreeMap, HashMap};
use std::f64::consts::PI;
use std::path::Path;

use crate::error::Num;

use super::derive::{self, Sphere};
use super::types::*;
use super::{ClassInfo, Derived, Oscillation, SceneProblem};

/// Resolved coupling needs at least this many cells across the smallest particle: below it,
/// the occupancy of eq. 4 and the rigid-body blend of eq. 7 no longer represent the sphere
/// (DESIGN §4 "Occupancy"; the occupancy test demands 0.5 % volume error at D/Δ = 8, and
/// D/Δ = 4 is the coarsest it reports).
pub const MIN_CELLS_PER_DIAMETER: f64 = 4.0;

/// Random sequential insertion without overlap jams near a solid fraction of 0.38 for equal
/// spheres; above this the insertion of a generated bed may never finish.
pub const MAX_INSERTION_FRACTION: f64 = 0.30;

/// Largest Courant number a scene may ask for (`coupling.cfl`): RK3 with central convection
/// is linearly stable to √3 ≈ 1.73 (the fluid crate refuses above 1.7); 1 leaves the margin
/// for a flow that speeds up within the step the Courant number was set from.
pub const MAX_CFL: f64 = 1.0;

/// Largest number of listed problems of one kind (overlaps, particles outside).
const MAX_LISTED: usize = 20;

struct Checker {
    problems: Vec<SceneProblem>,
}

impl Checker {
    fn err(&mut self, field: &str, message: impl Into<String>) {
        self.problems.push(SceneProblem::new(field, message));
    }

    /// `value` must be finite and > 0.
    fn positive(&mut self, field: &str, value: f64, reason: &str) -> bool {
        if value.is_finite() && value > 0.0 {
            true
        } else {
            self.err(field, format!("= {} is out of range (must be > 0): {reason}", Num(value)));
            false
        }
    }

    /// `lo ≤ value ≤ hi` (inclusive unless `open_lo`).
    fn within(&mut self, field: &str, value: f64, lo: f64, hi: f64, open_lo: bool, reason: &str) {
        let ok =
            value.is_finite() && (if open_lo { value > lo } else { value >= lo }) && value <= hi;
        if !ok {
            let l = if open_lo { "(" } else { "[" };
            self.err(field, format!("= {} is out of range {l}{lo}, {hi}]: {reason}", Num(value)));
        }
    }

    fn finite3(&mut self, field: &str, v: [f64; 3]) -> bool {
        if v.iter().all(|x| x.is_finite()) {
            true
        } else {
            self.err(field, format!("= {v:?} must have three finite components"));
            false
        }
    }
}

const AXES: [&str; 3] = ["x", "y", "z"];

/// Fewest fluid steps per period of the oscillatory forcing.
const MIN_STEPS_PER_PERIOD: f64 = 20.0;

/// Checks a scene; returns every problem and (meaningful only when there are none) the
/// derived quantities.
pub(crate) fn validate(s: &Scene, base_dir: &Path) -> (Vec<SceneProblem>, Derived) {
    let mut c = Checker { problems: Vec::new() };
    let mut notes = Vec::new();
    let ph = &s.physics;

    // --- name
    if s.name.is_empty()
        || !s.name.chars().all(|ch| ch.is_ascii_alphanumeric() || "-_.".contains(ch))
    {
        c.err(
            "name",
            format!(
                "= \"{}\" is not a valid scene name: use letters, digits, '-', '_' or '.' \
                 (it names the output folder)",
                s.name
            ),
        );
    }

    // --- domain
    let dx = s.domain.cell_size_m;
    let dx_ok = c.positive("domain.cell_size_m", dx, "the cell edge Δ sets the grid");
    for (i, n) in s.domain.cells.iter().enumerate() {
        if *n < 4 {
            c.err(
                &format!("domain.cells[{i}]"),
                format!(
                    "= {n} cells along {} is out of range (≥ 4): the second-order stencils and \
                     the wall treatment need at least 4 cells per axis",
                    AXES[i]
                ),
            );
        }
    }
    let cell_count: u64 = s.domain.cells.iter().fold(1u64, |acc, &n| acc.saturating_mul(n as u64));
    if cell_count > (1u64 << 31) {
        c.err(
            "domain.cells",
            format!("{cell_count} cells exceed the supported 2^31 (index range and memory)"),
        );
    }
    let lengths = s.domain.cells.map(|n| n as f64 * if dx_ok { dx } else { 0.0 });
    let b = &s.domain.boundary;
    for axis in 0..3 {
        let (lo, hi) = b.axis(axis);
        if (lo == Boundary::Periodic) != (hi == Boundary::Periodic) {
            let a = AXES[axis];
            let (bad, other) = if lo == Boundary::Periodic { ("max", hi) } else { ("min", lo) };
            c.err(
                &format!("domain.boundary.{a}_{bad}"),
                format!(
                    "= \"{}\" but the opposite face is \"periodic\": a periodic axis needs both \
                     {a}_min and {a}_max periodic",
                    other.name()
                ),
            );
        }
    }

    // --- fluid
    if ph.fluid {
        c.positive("fluid.density_kg_m3", s.fluid.density_kg_m3, "the fluid density ρ");
        c.positive("fluid.viscosity_pa_s", s.fluid.viscosity_pa_s, "a fluid needs a viscosity");
        if ph.turbulence {
            c.within(
                "fluid.les.smagorinsky_cs",
                s.fluid.les.smagorinsky_cs,
                0.0,
                0.5,
                true,
                "Smagorinsky constants in use lie in 0.065–0.2; above 0.5 the model only damps",
            );
            if s.fluid.les.van_driest {
                c.positive(
                    "fluid.les.van_driest_a_plus",
                    s.fluid.les.van_driest_a_plus,
                    "A⁺ is the damping length in wall units (26 for a smooth wall, van Driest 1956)",
                );
            }
        }
    } else if ph.turbulence || ph.oscillatory {
        c.err(
            "physics.fluid",
            "= false, but physics.turbulence or physics.oscillatory is on: those are fluid \
             terms; switch them off or set physics.fluid = true",
        );
    }

    // --- gravity
    let g_ok = c.finite3("forcing.gravity_m_s2", s.forcing.gravity_m_s2);
    let g_mag = s.forcing.gravity_m_s2.iter().map(|x| x * x).sum::<f64>().sqrt();
    if ph.gravity && g_ok && g_mag == 0.0 {
        c.err(
            "forcing.gravity_m_s2",
            "= [0, 0, 0] but physics.gravity = true; give the gravity vector or set \
             physics.gravity = false",
        );
    }

    // --- particles
    let mut spheres: Vec<(Sphere, u64)> = Vec::new();
    let mut classes: Vec<ClassInfo> = Vec::new();
    let p = &s.particles;
    let sources = [p.bed.is_some(), p.list.is_some(), p.file.is_some()];
    if sources.iter().filter(|x| **x).count() > 1 {
        c.err(
            "particles",
            "gives more than one of `bed`, `list` and `file`; keep exactly one particle source",
        );
    }
    if let Some(bed) = &p.bed {
        check_bed(&mut c, s, bed, lengths, g_mag, &mut spheres, &mut classes);
    }
    if let Some(list) = &p.list {
        check_list(&mut c, s, list, lengths, &mut spheres, &mut classes);
    }
    if let Some(file) = &p.file {
        let path = base_dir.join(file);
        if path.is_file() {
            check_file(&mut c, s, &path, &mut spheres, &mut classes);
        } else {
            c.err(
                "particles.file",
                format!(
                    "= \"{file}\": no such file ({}); a bed file is the `bed.csv` written by \
                     `cosim run` of a bed scene (e.g. `cosim run bed-dry`)",
                    path.display()
                ),
            );
        }
    }
    let has_particles = !spheres.is_empty() || p.file.is_some();
    if !ph.fluid && !has_particles {
        c.err(
            "particles",
            "a scene with physics.fluid = false needs particles (a bed, a list or a file)",
        );
    }
    if ph.contacts && p.bed.is_none() && !has_particles {
        notes.push("physics.contacts is on but the scene has no particles".to_string());
    }

    // Resolution and periodic images, for any particle source known now.
    let d_min = spheres.iter().map(|(s, _)| s.diameter_m).fold(f64::INFINITY, f64::min);
    let d_max = spheres.iter().map(|(s, _)| s.diameter_m).fold(0.0, f64::max);
    if ph.fluid && dx_ok && d_min.is_finite() && d_min > 0.0 {
        let cells = d_min / dx;
        if cells < MIN_CELLS_PER_DIAMETER * (1.0 - 1e-9) {
            c.err(
                "domain.cell_size_m",
                format!(
                    "grid too coarse: the smallest particle, {d_min} m, spans {cells:.1} cells; \
                     resolved coupling needs at least {MIN_CELLS_PER_DIAMETER} \
                     (set domain.cell_size_m ≤ {:.6})",
                    d_min / MIN_CELLS_PER_DIAMETER
                ),
            );
        }
    }
    if d_max > 0.0 && dx_ok {
        for axis in 0..3 {
            if b.is_periodic(axis) && lengths[axis] <= 2.0 * d_max * (1.0 + 1e-12) {
                c.err(
                    &format!("domain.cells[{axis}]"),
                    format!(
                        "the periodic length L{} = {:.6} m must exceed twice the largest \
                         diameter ({:.6} m): minimum-image contacts are only unique then",
                        AXES[axis],
                        lengths[axis],
                        2.0 * d_max
                    ),
                );
            }
        }
    }

    // --- forcing: oscillation
    let mut oscillation = None;
    match (&s.forcing.oscillatory, ph.oscillatory) {
        (None, true) => c.err(
            "forcing.oscillatory",
            "physics.oscillatory = true needs a [forcing.oscillatory] table with period_s and \
             one of velocity_amplitude_m_s or shields_number",
        ),
        (Some(_), false) => notes.push(
            "[forcing.oscillatory] is given but physics.oscillatory = false: it is not used"
                .to_string(),
        ),
        (Some(o), true) => {
            oscillation = check_oscillation(&mut c, s, o, &spheres, g_mag);
        }
        (None, false) => {}
    }

    // --- contact law
    let law = &s.dem;
    c.positive("dem.normal_stiffness_n_m", law.normal_stiffness_n_m, "the normal spring k_n");
    c.within(
        "dem.restitution",
        law.restitution,
        0.0,
        1.0,
        true,
        "e = 0 would need an infinite dashpot; e = 1 is elastic",
    );
    c.within("dem.friction", law.friction, 0.0, 10.0, false, "a Coulomb coefficient μ ≥ 0");
    c.within(
        "dem.tangential_stiffness_ratio",
        law.tangential_stiffness_ratio,
        0.0,
        1.0,
        true,
        "k_t/k_n of elastic spheres is 2(1−ν)/(2−ν) ∈ (0.67, 1) or 2/7 for equal periods",
    );
    c.within("dem.rolling_friction", law.rolling_friction, 0.0, 1.0, false, "μ_r ≥ 0; 0 = off");
    if law.model == ContactModel::Hertz {
        match law.young_modulus_pa {
            Some(e) => {
                c.positive("dem.young_modulus_pa", e, "Hertz stiffness comes from E");
            }
            None => c.err("dem.young_modulus_pa", "is required when dem.model = \"hertz\""),
        }
        match law.poisson_ratio {
            Some(nu) => c.within(
                "dem.poisson_ratio",
                nu,
                -1.0,
                0.5,
                true,
                "Poisson's ratio of an isotropic solid lies in (−1, 0.5]",
            ),
            None => c.err("dem.poisson_ratio", "is required when dem.model = \"hertz\""),
        }
        c.positive(
            "dem.hertz_reference_speed_m_s",
            law.hertz_reference_speed_m_s,
            "the impact speed that sets the Hertz contact time",
        );
    }

    // --- coupling / time steps
    let cp = &s.coupling;
    c.within(
        "coupling.substep_safety_factor",
        cp.substep_safety_factor,
        10.0,
        1000.0,
        false,
        "Δt_dem = t_c/C: below 10 a contact is resolved by too few steps to be stable and \
         accurate; above 1000 the sub-steps cost without gain",
    );
    if ph.fluid {
        c.positive("coupling.duration_s", cp.duration_s, "the simulated time of the run");
        c.within(
            "coupling.cfl",
            cp.cfl,
            0.0,
            MAX_CFL,
            true,
            "the fluid's explicit RK3 with central convection is linearly stable up to \
             Δt·(|u|+|v|+|w|)/Δ = √3 ≈ 1.73; scenes stay at or below 1 because the step is \
             sized from the velocity at its start and the flow (and the particles blended into \
             it by eq. 7) can speed up within it",
        );
        if s.fluid.integrator == crate::scene::types::FluidIntegrator::Ab2 {
            c.within(
                "coupling.cfl",
                cp.cfl,
                0.0,
                0.5,
                true,
                "with fluid.integrator = \"ab2\": Adams–Bashforth with central convection is \
                 only damped by viscosity, so keep cfl ≤ 0.5 (0.2–0.3 for nearly inviscid \
                 flow), or use \"rk3\"",
            );
        }
        let a = c.positive("coupling.dt_min_s", cp.dt_min_s, "the smallest allowed step");
        let bb = c.positive("coupling.dt_max_s", cp.dt_max_s, "the largest allowed step");
        if a && bb && cp.dt_min_s > cp.dt_max_s {
            c.err(
                "coupling.dt_min_s",
                format!(
                    "= {} is larger than coupling.dt_max_s = {}: no time step is allowed",
                    cp.dt_min_s, cp.dt_max_s
                ),
            );
        }
        if bb && cp.duration_s > 0.0 && cp.dt_max_s > cp.duration_s {
            c.err(
                "coupling.dt_max_s",
                format!(
                    "= {} is longer than the whole run (coupling.duration_s = {})",
                    cp.dt_max_s, cp.duration_s
                ),
            );
        }
        if cp.substep_policy == SubstepPolicy::Fixed && cp.substep_count.is_none() {
            c.err(
                "coupling.substep_count",
                "is required when coupling.substep_policy = \"fixed\" (or use \"auto\")",
            );
        }
        if cp.substep_count == Some(0) {
            c.err("coupling.substep_count", "= 0: at least one DEM sub-step per fluid step");
        }
        if cp.substep_policy == SubstepPolicy::Auto && cp.substep_count.is_some() {
            notes.push(
                "coupling.substep_count is ignored with substep_policy = \"auto\"".to_string(),
            );
        }
    }

    // --- recording
    if ph.recording {
        let r = &s.recording;
        if r.policy == RecordingPolicy::EveryN && r.every_n == 0 {
            c.err("recording.every_n", "= 0 is out of range (≥ 1): the step interval");
        }
        if r.policy == RecordingPolicy::Flight && r.flight_steps == 0 {
            c.err("recording.flight_steps", "= 0 is out of range (≥ 1): steps kept in memory");
        }
    }
    // --- transport
    let t = &s.transport;
    c.positive(
        "transport.handshake_timeout_s",
        t.handshake_timeout_s,
        "seconds to wait for a child's handshake",
    );
    c.positive("transport.step_timeout_s", t.step_timeout_s, "seconds to wait for a child's reply");
    for (side, b) in [("fluid", &t.fluid), ("dem", &t.dem)] {
        if let Some(cmd) = &b.process
            && cmd.first().is_none_or(|p| p.trim().is_empty())
        {
            c.err(
                &format!("transport.{side}.process"),
                "is empty; give the program and its arguments, e.g. [\"python3\", \"my_dem.py\"], or leave the key out for the built-in backend",
            );
        }
    }
    let every = s.output.checkpoint_every_wall_s;
    if !(every.is_finite() && every >= 0.0) {
        c.err(
            "output.checkpoint_every_wall_s",
            format!("= {every}; give the wall time between checkpoints in s (≥ 0; 0 = never)"),
        );
    }
    if s.output.dir.as_deref() == Some("") {
        c.err("output.dir", "is empty; give a folder or leave the key out for runs/<name>");
    }

    // --- derived: contact time, DEM step, fluid step, sub-steps
    let mut derived = Derived {
        lengths_m: lengths,
        cell_count,
        classes,
        oscillation,
        contact_time_s: None,
        dem_dt_s: None,
        velocity_scale_m_s: None,
        fluid_dt_s: None,
        fluid_dt_limit: "",
        substeps: None,
        notes,
    };
    if !c.problems.is_empty() {
        return (c.problems, derived);
    }
    let m_min = spheres.iter().map(|(s, _)| s.mass_kg()).fold(f64::INFINITY, f64::min);
    if m_min.is_finite() && ph.contacts {
        // The stable step of the `dem` crate itself (lightest mass, smallest radius; normal
        // contact time and tangential stick period; pair and wall contacts), so that the
        // estimate is what the DEM will use.
        match dem_stable_step(s, m_min, d_min / 2.0) {
            Ok(st) => {
                derived.contact_time_s = Some(st.contact_time_s.min(st.tangential_time_s));
                derived.dem_dt_s = Some(st.dt_s);
            }
            Err(e) => c.err("dem", format!("the DEM refuses this scene's contact law: {e}")),
        }
    }
    if ph.fluid {
        let nu = s.fluid.viscosity_pa_s / s.fluid.density_kg_m3;
        let mut u = derived.oscillation.as_ref().map_or(0.0, |o| o.velocity_amplitude_m_s);
        let mut u_from = "the oscillation's velocity amplitude";
        if ph.gravity {
            for (sp, _) in &spheres {
                let ut = derive::terminal_speed_m_s(
                    *sp,
                    s.fluid.density_kg_m3,
                    s.fluid.viscosity_pa_s,
                    g_mag,
                );
                if ut > u {
                    u = ut;
                    u_from = "the terminal settling speed of the fastest particle (its diameter \
                              and density)";
                }
            }
        }
        let mut dt = cp.dt_max_s;
        let mut limit = "dt_max_s";
        if u > 0.0 && cp.cfl * dx / u < dt {
            dt = cp.cfl * dx / u;
            limit = "CFL";
        }
        let visc = derive::viscous_limit_s(dx, nu);
        if visc < dt {
            dt = visc;
            limit = "viscous";
        }
        derived.velocity_scale_m_s = (u > 0.0).then_some(u);
        if dt < cp.dt_min_s {
            let why = match limit {
                "CFL" => format!(
                    "the CFL limit cfl·Δ/U = {}·{}/{}, U being {u_from}",
                    cp.cfl,
                    Num(dx),
                    Num(u)
                ),
                _ => format!("the explicit viscous limit Δ²/(6ν) with ν = {nu:.3e} m²/s"),
            };
            c.err(
                "coupling.dt_min_s",
                format!(
                    "impossible time step: the step the scene allows, {dt:.3e} s ({why}), is \
                     below coupling.dt_min_s = {}; lower dt_min_s or coarsen the grid, or \
                     check the value behind the limit",
                    Num(cp.dt_min_s)
                ),
            );
        }
        if let Some(o) = &derived.oscillation
            && o.omega_rad_s > 0.0
        {
            // The forcing must be resolved in time: at 20 steps per period RK3's phase and
            // amplitude errors of a sinusoid are below 1e-3 ((ΩΔt)⁴/24 with ΩΔt = 0.31).
            let period = 2.0 * PI / o.omega_rad_s;
            if period < MIN_STEPS_PER_PERIOD * dt {
                c.err(
                    "forcing.oscillatory.period_s",
                    format!(
                        "= {} s is resolved by only {:.2} fluid steps of {} s (the step {limit} \
                         allows); a period needs at least {MIN_STEPS_PER_PERIOD} steps: lengthen \
                         it or lower coupling.dt_max_s to ≤ {}",
                        Num(period),
                        period / dt,
                        Num(dt),
                        Num(period / MIN_STEPS_PER_PERIOD)
                    ),
                );
            }
        }
        derived.fluid_dt_s = Some(dt);
        derived.fluid_dt_limit = limit;
        if let Some(dem_dt) = derived.dem_dt_s {
            // The run's own rule (`substep::stable_count`), so a scene the check passes is
            // not refused at the first step.
            let auto = match crate::substep::stable_count(dt, dem_dt) {
                Ok(n) => n as u64,
                Err(e) => {
                    c.err("dem.normal_stiffness_n_m", e.to_string());
                    u64::from(u32::MAX)
                }
            };
            match (cp.substep_policy, cp.substep_count) {
                (SubstepPolicy::Fixed, Some(n)) if n > 0 => {
                    let need = (cp.dt_max_s / dem_dt).ceil().max(1.0) as u64;
                    if (n as u64) < need {
                        c.err(
                            "coupling.substep_count",
                            format!(
                                "= {n} gives a DEM step of {:.3e} s at dt_max_s = {}, above the \
                                 stable limit t_c/C = {:.3e} s/{} = {dem_dt:.3e} s; use at \
                                 least {need} or substep_policy = \"auto\"",
                                cp.dt_max_s / n as f64,
                                cp.dt_max_s,
                                derived.contact_time_s.unwrap_or(0.0),
                                cp.substep_safety_factor
                            ),
                        );
                    }
                    derived.substeps = Some(n as u64);
                }
                _ => derived.substeps = Some(auto),
            }
        }
    }
    (c.problems, derived)
}

fn check_bed(
    c: &mut Checker,
    s: &Scene,
    bed: &Bed,
    lengths: [f64; 3],
    g_mag: f64,
    spheres: &mut Vec<(Sphere, u64)>,
    classes: &mut Vec<ClassInfo>,
) {
    if bed.classes.is_empty() {
        c.err("particles.bed.classes", "is empty; give at least one [[particles.bed.classes]]");
    }
    let mut names = HashMap::new();
    let mut ok_all = true;
    for (i, k) in bed.classes.iter().enumerate() {
        let f = format!("particles.bed.classes[{i}]");
        if let Some(j) = names.insert(k.name.clone(), i) {
            c.err(
                &format!("{f}.name"),
                format!("= \"{}\" is also the name of classes[{j}]; names must differ", k.name),
            );
        }
        let ok = c.positive(&format!("{f}.diameter_m"), k.diameter_m, "a sphere diameter")
            & c.positive(&format!("{f}.density_kg_m3"), k.density_kg_m3, "a particle density");
        if k.count == 0 {
            c.err(&format!("{f}.count"), "= 0 is out of range (≥ 1); remove the class instead");
        }
        if ok && k.count > 0 {
            let sp = Sphere { diameter_m: k.diameter_m, density_kg_m3: k.density_kg_m3 };
            spheres.push((sp, k.count as u64));
            classes.push(ClassInfo {
                name: k.name.clone(),
                diameter_m: k.diameter_m,
                density_kg_m3: k.density_kg_m3,
                count: k.count as u64,
            });
        } else {
            ok_all = false;
        }
    }
    let lo_ok = c.finite3("particles.bed.region_min_m", bed.region_min_m);
    let hi_ok = c.finite3("particles.bed.region_max_m", bed.region_max_m);
    let d_max = spheres.iter().map(|(s, _)| s.diameter_m).fold(0.0, f64::max);
    if lo_ok && hi_ok {
        for a in 0..3 {
            let (lo, hi) = (bed.region_min_m[a], bed.region_max_m[a]);
            if hi - lo < d_max {
                c.err(
                    &format!("particles.bed.region_max_m[{a}]"),
                    format!(
                        "the insertion region is {:.6} m wide along {} (from {lo} to {hi}); \
                         it must be at least the largest diameter, {d_max} m",
                        hi - lo,
                        AXES[a]
                    ),
                );
            }
            if lengths[a] > 0.0 && (lo < 0.0 || hi > lengths[a] * (1.0 + 1e-12)) {
                c.err(
                    &format!("particles.bed.region_max_m[{a}]"),
                    format!(
                        "the insertion region [{lo}, {hi}] along {} leaves the domain [0, {}]",
                        AXES[a], lengths[a]
                    ),
                );
            }
        }
        let vol: f64 =
            (0..3).map(|a| (bed.region_max_m[a] - bed.region_min_m[a]).max(0.0)).product();
        let solid: f64 = spheres.iter().map(|(s, n)| s.volume_m3() * *n as f64).sum();
        if ok_all && vol > 0.0 && solid / vol > MAX_INSERTION_FRACTION {
            c.err(
                "particles.bed.region_max_m",
                format!(
                    "the particles fill {:.2} of the insertion region ({solid:.3e} m³ of \
                     {vol:.3e} m³); random insertion without overlap needs at most \
                     {MAX_INSERTION_FRACTION} (it jams near 0.38): enlarge the region",
                    solid / vol
                ),
            );
        }
    }
    if lo_ok && hi_ok && g_mag > 0.0 {
        check_landing(c, s, bed, lengths, spheres);
    }
    c.positive("particles.bed.settle.max_time_s", bed.settle.max_time_s, "settling time");
    c.positive(
        "particles.bed.settle.ke_threshold_j_per_kg",
        bed.settle.ke_threshold_j_per_kg,
        "the kinetic energy per unit mass below which the bed counts as settled",
    );
    if g_mag == 0.0 {
        c.err(
            "forcing.gravity_m_s2",
            "is zero, but a generated bed settles under gravity; give the gravity vector",
        );
    }
    if !s.physics.contacts {
        c.err(
            "physics.contacts",
            "= false, but a generated bed needs contacts to settle; set it to true",
        );
    }
}

/// A grain inserted at the far edge of the insertion region falls to the wall beneath it and
/// hits it at √(2 g_a h) along each walled axis a (the speed into that wall); if the contact
/// law lets that impact overlap by its radius, the grain goes through the wall and the
/// settling stops with an error minutes later. The peak overlap of one impact on a wall: linear
/// law, the damped oscillator's δ_max = (v/ω₀)·exp(−ζ/√(1−ζ²)·atan(√(1−ζ²)/ζ)) with ω₀ = √(k/m)
/// and ζ from e; Hertz, the undamped δ_max = (15 m v² / (16 E* √R))^(2/5) with
/// E* = E/(2(1−ν²)) (an upper bound). Refused at δ_max ≥ r.
fn check_landing(
    c: &mut Checker,
    s: &Scene,
    bed: &Bed,
    lengths: [f64; 3],
    spheres: &[(Sphere, u64)],
) {
    let g = s.forcing.gravity_m_s2;
    let b = &s.domain.boundary;
    // Per walled axis along which gravity pulls: |g_a| and the distance from the region's far
    // edge to the wall it falls onto (its upper edge above the wall at 0, or for gravity along
    // +a its lower edge below the wall at L_a). A grain's centre falls that less a diameter.
    let drops: Vec<(usize, f64, f64)> = (0..3)
        .filter(|&a| !b.is_periodic(a) && g[a] != 0.0 && lengths[a] > 0.0)
        .map(|a| {
            let edge =
                if g[a] < 0.0 { bed.region_max_m[a] } else { lengths[a] - bed.region_min_m[a] };
            (a, g[a].abs(), edge)
        })
        .collect();
    let d = &s.dem;
    let mut worst: Option<(f64, Sphere, f64, f64, usize)> = None;
    for (sp, _) in spheres {
        let r = 0.5 * sp.diameter_m;
        let m = sp.mass_kg();
        for &(a, g_a, edge) in &drops {
            let fall = (edge - sp.diameter_m).max(0.0);
            let v = (2.0 * g_a * fall).sqrt();
            let delta = match d.model {
                ContactModel::Linear => {
                    let (k, e) = (d.normal_stiffness_n_m, d.restitution);
                    if !(k > 0.0 && k.is_finite() && e > 0.0 && e <= 1.0) {
                        return;
                    }
                    let zeta = dem::contact::zeta_from_restitution(e);
                    let w = (1.0 - zeta * zeta).sqrt();
                    let shrink =
                        if zeta > 0.0 { (-zeta / w * (w / zeta).atan()).exp() } else { 1.0 };
                    v / (k / m).sqrt() * shrink
                }
                ContactModel::Hertz => {
                    let (Some(e_pa), Some(nu)) = (d.young_modulus_pa, d.poisson_ratio) else {
                        return;
                    };
                    let e_star = e_pa / (2.0 * (1.0 - nu * nu));
                    if !(e_star > 0.0 && e_star.is_finite()) {
                        return;
                    }
                    (15.0 * m * v * v / (16.0 * e_star * r.sqrt())).powf(0.4)
                }
            };
            let ratio = delta / r;
            if ratio.is_finite() && worst.is_none_or(|w| ratio > w.0) {
                worst = Some((ratio, *sp, v, fall, a));
            }
        }
    }
    let Some((ratio, sp, v, fall, a)) = worst else { return };
    if ratio >= 1.0 {
        // Stiffening to half the radius: δ_max ∝ k^(−1/2) (linear), ∝ E^(−2/5) (Hertz).
        let (key, factor) = match d.model {
            ContactModel::Linear => ("dem.normal_stiffness_n_m", (2.0 * ratio).powi(2)),
            ContactModel::Hertz => ("dem.young_modulus_pa", (2.0 * ratio).powf(2.5)),
        };
        let (wall, edge) = if g[a] < 0.0 {
            (format!("{}_min", AXES[a]), format!("lower particles.bed.region_max_m[{a}]"))
        } else {
            (format!("{}_max", AXES[a]), format!("raise particles.bed.region_min_m[{a}]"))
        };
        c.err(
            key,
            format!(
                "is too soft for the bed's drop: a {} m grain inserted at the far edge of the \
                 region falls {:.3} m onto the {wall} wall and lands at {:.3} m/s, and one \
                 impact overlaps by {:.1} times its radius, so it would pass through the wall \
                 while settling; stiffen the contacts (about {:.0}×) or {edge}",
                Num(sp.diameter_m),
                fall,
                v,
                ratio,
                factor.ceil()
            ),
        );
    }
}

fn check_list(
    c: &mut Checker,
    s: &Scene,
    list: &[ParticleSpec],
    lengths: [f64; 3],
    spheres: &mut Vec<(Sphere, u64)>,
    classes: &mut Vec<ClassInfo>,
) {
    if list.is_empty() {
        c.err("particles.list", "is empty; give at least one [[particles.list]] entry");
        return;
    }
    let mut ids: HashMap<u32, usize> = HashMap::new();
    let mut good: Vec<usize> = Vec::new();
    let mut by_class: BTreeMap<(u64, u64), u64> = BTreeMap::new();
    let mut outside = 0usize;
    let b = &s.domain.boundary;
    for (i, p) in list.iter().enumerate() {
        let f = format!("particles.list[{i}]");
        if let Some(j) = ids.insert(p.id, i) {
            c.err(&format!("{f}.id"), format!("= {} is also the id of list[{j}]", p.id));
        }
        let ok = c.positive(&format!("{f}.diameter_m"), p.diameter_m, "a sphere diameter")
            & c.positive(&format!("{f}.density_kg_m3"), p.density_kg_m3, "a particle density")
            & c.finite3(&format!("{f}.position_m"), p.position_m)
            & c.finite3(&format!("{f}.velocity_m_s"), p.velocity_m_s)
            & c.finite3(&format!("{f}.angular_velocity_rad_s"), p.angular_velocity_rad_s);
        if !ok {
            continue;
        }
        let r = p.diameter_m / 2.0;
        let mut inside = true;
        for a in 0..3 {
            let x = p.position_m[a];
            let l = lengths[a];
            if l <= 0.0 {
                continue;
            }
            let bad = if b.is_periodic(a) { x < 0.0 || x >= l } else { x - r < 0.0 || x + r > l };
            if bad {
                inside = false;
                outside += 1;
                if outside <= MAX_LISTED {
                    let rule = if b.is_periodic(a) {
                        format!("on the periodic axis its centre must lie in [0, {l})")
                    } else if p.diameter_m > l {
                        format!(
                            "it does not fit between the walls, {l} m apart; make the domain \
                             larger along {} or the particle smaller",
                            AXES[a]
                        )
                    } else {
                        format!(
                            "between walls its surface must lie in [0, {l}], i.e. the centre \
                             in [{r}, {}]",
                            l - r
                        )
                    };
                    c.err(
                        &format!("{f}.position_m[{a}]"),
                        format!(
                            "particle {} (diameter {} m) at {} = {x} m is outside the domain: \
                             {rule}",
                            p.id, p.diameter_m, AXES[a]
                        ),
                    );
                }
                break;
            }
        }
        if outside == MAX_LISTED + 1 && !inside {
            c.err("particles.list", "more particles are outside the domain (not listed)");
        }
        spheres.push((Sphere { diameter_m: p.diameter_m, density_kg_m3: p.density_kg_m3 }, 1));
        *by_class.entry((p.diameter_m.to_bits(), p.density_kg_m3.to_bits())).or_default() += 1;
        good.push(i);
    }
    for (n, ((d, rho), count)) in by_class.into_iter().enumerate() {
        let d = f64::from_bits(d);
        classes.push(ClassInfo {
            name: format!("c{} ({:.4} m)", n + 1, d),
            diameter_m: d,
            density_kg_m3: f64::from_bits(rho),
            count,
        });
    }
    overlaps(c, list, &good, lengths, b);
}

/// Overlapping pairs of the listed particles (minimum image on periodic axes), by a bin grid
/// of the largest diameter.
fn overlaps(c: &mut Checker, list: &[ParticleSpec], good: &[usize], l: [f64; 3], b: &Boundaries) {
    let d_max = good.iter().map(|&i| list[i].diameter_m).fold(0.0, f64::max);
    if d_max <= 0.0 || l.iter().any(|x| *x <= 0.0) {
        return;
    }
    let nb = l.map(|x| ((x / d_max).floor() as i64).clamp(1, 256));
    let bin = |p: &[f64; 3]| -> [i64; 3] {
        let mut k = [0i64; 3];
        for a in 0..3 {
            k[a] = ((p[a] / l[a] * nb[a] as f64).floor() as i64).clamp(0, nb[a] - 1);
        }
        k
    };
    let mut bins: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
    for &i in good {
        bins.entry(bin(&list[i].position_m)).or_default().push(i);
    }
    let mut found = 0usize;
    let mut seen = std::collections::HashSet::new();
    for &i in good {
        let k = bin(&list[i].position_m);
        for dxi in -1..=1 {
            for dyi in -1..=1 {
                for dzi in -1..=1 {
                    let mut nk = [k[0] + dxi, k[1] + dyi, k[2] + dzi];
                    let mut skip = false;
                    for a in 0..3 {
                        if nk[a] < 0 || nk[a] >= nb[a] {
                            if b.is_periodic(a) {
                                nk[a] = nk[a].rem_euclid(nb[a]);
                            } else {
                                skip = true;
                            }
                        }
                    }
                    if skip {
                        continue;
                    }
                    let Some(js) = bins.get(&nk) else { continue };
                    for &j in js {
                        if j <= i || !seen.insert((i, j)) {
                            continue;
                        }
                        let (p, q) = (&list[i], &list[j]);
                        let mut d2 = 0.0;
                        for a in 0..3 {
                            let mut d = q.position_m[a] - p.position_m[a];
                            if b.is_periodic(a) {
                                d -= l[a] * (d / l[a]).round();
                            }
                            d2 += d * d;
                        }
                        let dist = d2.sqrt();
                        let contact = 0.5 * (p.diameter_m + q.diameter_m);
                        if dist < contact * (1.0 - 1e-12) {
                            found += 1;
                            if found <= MAX_LISTED {
                                c.err(
                                    &format!("particles.list[{j}].position_m"),
                                    format!(
                                        "particles {} and {} overlap by {:.3e} m (centre \
                                         distance {dist:.6} m < sum of radii {contact:.6} m); \
                                         move one of them",
                                        p.id,
                                        q.id,
                                        contact - dist
                                    ),
                                );
                            }
                        }
                    }
                }
            }
        }
    }
    if found > MAX_LISTED {
        c.err(
            "particles.list",
            format!("{} more overlapping pairs (not listed)", found - MAX_LISTED),
        );
    }
}

fn check_oscillation(
    c: &mut Checker,
    s: &Scene,
    o: &Oscillatory,
    spheres: &[(Sphere, u64)],
    g_mag: f64,
) -> Option<Oscillation> {
    let f = "forcing.oscillatory";
    let t_ok = c.positive(&format!("{f}.period_s"), o.period_s, "the period T of the flow");
    if !o.phase_rad.is_finite() {
        c.err(&format!("{f}.phase_rad"), "must be a finite number");
    } else if o.phase_rad != 0.0 {
        // The fluid backend drives ρUΩcos(Ωt) from t = 0 with the fluid at rest; a phase would
        // also need the matching initial free stream U sin φ. Refused rather than ignored.
        c.err(
            &format!("{f}.phase_rad"),
            format!(
                "= {} is not supported yet: the forcing is ρUΩcos(Ωt) from t = 0 with the \
                 fluid at rest (free stream U sin Ωt); leave phase_rad out (0)",
                o.phase_rad
            ),
        );
    }
    if !s.domain.boundary.is_periodic(0) {
        c.err(
            "domain.boundary.x_min",
            "oscillatory forcing drives a free stream along x, which needs x periodic \
             (x_min = x_max = \"periodic\")",
        );
    }
    let omega = 2.0 * PI / o.period_s;
    match (o.velocity_amplitude_m_s, o.shields_number) {
        (Some(_), Some(_)) => {
            c.err(
                &format!("{f}.shields_number"),
                "give exactly one of velocity_amplitude_m_s and shields_number, not both",
            );
            None
        }
        (None, None) => {
            c.err(
                f,
                "needs one of velocity_amplitude_m_s (U, m/s) or shields_number (θ on the \
                 volume-weighted mean diameter)",
            );
            None
        }
        (Some(u), None) => {
            let ok = c.positive(&format!("{f}.velocity_amplitude_m_s"), u, "the amplitude U");
            (ok && t_ok).then_some(Oscillation {
                velocity_amplitude_m_s: u,
                omega_rad_s: omega,
                phase_rad: o.phase_rad,
                shields: None,
            })
        }
        (None, Some(theta)) => {
            let field = format!("{f}.shields_number");
            c.within(&field, theta, 0.0, 10.0, true, "a peak Shields number of sediment transport");
            let Some((dm, rho_p)) = derive::volume_weighted_means(spheres) else {
                c.err(
                    &field,
                    "needs particles in the scene (a bed or a list) to define the mean diameter \
                     d_m; with a bed file, give velocity_amplitude_m_s instead",
                );
                return None;
            };
            let sigma = rho_p / s.fluid.density_kg_m3;
            if sigma <= 1.0 {
                c.err(
                    &field,
                    format!(
                        "needs particles heavier than the fluid: specific gravity σ = {sigma:.3} \
                         (volume-weighted ρ_p = {rho_p} kg/m³); give velocity_amplitude_m_s"
                    ),
                );
                return None;
            }
            if g_mag == 0.0 {
                c.err(&field, "needs gravity: θ = u*²/((σ−1) g d_m) is undefined for g = 0");
                return None;
            }
            if !t_ok || theta.is_nan() || theta <= 0.0 {
                return None;
            }
            match derive::amplitude_from_shields(theta, dm, sigma, g_mag, omega) {
                Some(d) => Some(Oscillation {
                    velocity_amplitude_m_s: d.velocity_amplitude_m_s,
                    omega_rad_s: omega,
                    phase_rad: o.phase_rad,
                    shields: Some(d),
                }),
                None => {
                    c.err(&field, "the amplitude iteration did not converge for these values");
                    None
                }
            }
        }
    }
}

/// The `dem` crate's stable step for the scene's law, world and lightest particle.
fn dem_stable_step(
    s: &Scene,
    m_min: f64,
    r_min: f64,
) -> Result<dem::StableStep, crate::CouplerError> {
    let law = super::to_dem::contact_law(s)?;
    let world = super::to_dem::world(s, !s.physics.fluid)?;
    let params = dem::DemParams { courant: s.coupling.substep_safety_factor, ..Default::default() };
    let solver = dem::Dem::new(world, law, params)?;
    let mut p = dem::Particles::new();
    let rho = m_min / (4.0 / 3.0 * PI * r_min.powi(3));
    let r = nalgebra::Vector3::repeat(r_min);
    p.push_ball(0, 0, r, r_min, rho)?;
    Ok(solver.stable_step(&p))
}

/// A saved bed: it must load, fit the domain (surfaces inside walls, centres inside periodic
/// axes) and carry no overlap deeper than 5 % of the smallest radius (settled beds keep small
/// contact overlaps). Its classes join the summary and the resolution checks.
fn check_file(
    c: &mut Checker,
    s: &Scene,
    path: &Path,
    spheres: &mut Vec<(Sphere, u64)>,
    classes: &mut Vec<ClassInfo>,
) {
    let loaded = dem::bed::load(path).and_then(|p| {
        let r_min = p.radius_m.iter().copied().fold(f64::INFINITY, f64::min);
        match super::to_dem::world(s, !s.physics.fluid) {
            Ok(world) => dem::bed::load_checked(path, &world, 0.05 * r_min),
            Err(_) => Ok(p),
        }
    });
    match loaded {
        Ok(p) => {
            let mut by_class: BTreeMap<(u16, u64, u64), u64> = BTreeMap::new();
            for k in 0..p.len() {
                let r = p.radius_m[k];
                // mass/volume loses the last bits of the density: round to 12 digits.
                let rho = p.mass_kg[k] / (4.0 / 3.0 * PI * r.powi(3));
                let scale = 10f64.powi(11 - rho.abs().log10().floor() as i32);
                let rho = (rho * scale).round() / scale;
                *by_class.entry((p.class[k], r.to_bits(), rho.to_bits())).or_default() += 1;
            }
            for ((class, r, rho), n) in by_class {
                let (d, rho) = (2.0 * f64::from_bits(r), f64::from_bits(rho));
                spheres.push((Sphere { diameter_m: d, density_kg_m3: rho }, n));
                classes.push(ClassInfo {
                    name: format!("class {class}"),
                    diameter_m: d,
                    density_kg_m3: rho,
                    count: n,
                });
            }
        }
        Err(e) => c.err("particles.file", format!("cannot use {}: {e}", path.display())),
    }
}
