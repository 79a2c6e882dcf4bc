//! The child's end of the process protocol: serve one side's backend over a reader and a
//! writer (`cosim worker fluid|dem` uses stdin and stdout).
//!
//! The first frame must be `hello`; the built-in backend of the asked side is built from the
//! scene and particles it carries, `welcome` goes back, then each request is answered in
//! order. A request the backend fails answers `error` (the coupler stops the run); `shutdown`
//! answers `bye` and ends the loop; the end of the input ends it too.

use std::io::{BufRead, Write};

use super::wire::{self, Frame};
use crate::CouplerError;
use crate::backend::{DemBackend, FluidBackend};
use crate::exchange::Handover;
use crate::scene::SceneOrigin;
use crate::schema::{Hello, SCHEMA_VERSION, Side};

fn io(step: u64, e: &std::io::Error) -> CouplerError {
    wire::io_error(Side::Coupler, step, "the coupler's stream", e)
}

fn reply(out: &mut impl Write, step: u64, f: &Frame) -> Result<(), CouplerError> {
    wire::write_frame(out, f).map_err(|e| io(step, &e))
}

fn error_frame(step: u64, e: &CouplerError) -> Frame {
    Frame::Error { step, detail: e.to_string() }
}

/// Serves the built-in backend of `side` (`Side::Fluid` or `Side::Dem`) until `shutdown` or
/// the end of `input`. Errors: the streams failed, or the first frame is not a valid `hello`
/// (an `error` frame saying why is sent first).
pub fn serve(side: Side, mut input: impl BufRead, mut out: impl Write) -> Result<(), CouplerError> {
    let mut buf = Vec::new();
    if !wire::read_line(&mut input, &mut buf).map_err(|e| io(0, &e))? {
        return Ok(());
    }
    let refuse = |out: &mut dyn Write, detail: String| -> CouplerError {
        let e = CouplerError::Protocol { side: "coupler".into(), step: 0, detail };
        let _ = wire::write_frame(&mut *out, &error_frame(0, &e));
        e
    };
    let (schema_version, asked, scene_toml, particles, handover) = match wire::decode(&buf) {
        Ok(Frame::Hello { schema_version, side, scene_toml, particles, handover }) => {
            (schema_version, side, scene_toml, particles, handover)
        }
        Ok(other) => {
            return Err(refuse(
                &mut out,
                format!("the first frame is `{}`, not `hello`", other.kind()),
            ));
        }
        Err(e) => return Err(refuse(&mut out, e)),
    };
    if asked != side {
        return Err(refuse(
            &mut out,
            format!("this worker serves the {side} side, but `hello` asks for the {asked} side"),
        ));
    }
    if let Err(e) = crate::schema::check_compatible(Side::Coupler, &schema_version) {
        return Err(refuse(&mut out, e.to_string()));
    }
    let Some(handover) = Handover::from_name(&handover) else {
        return Err(refuse(
            &mut out,
            format!("handover '{handover}' is not one of \"overwrite\", \"source\""),
        ));
    };
    let built = crate::scene::from_text(&scene_toml, SceneOrigin::Text, std::path::Path::new(""))
        .and_then(|scene| crate::backend::build::setup_from_scene(&scene, &particles, handover));
    let setup = match built {
        Ok((setup, _)) => setup,
        Err(e) => {
            reply(&mut out, 0, &error_frame(0, &e))?;
            return Err(e);
        }
    };
    let hello = Hello {
        schema_version: SCHEMA_VERSION.into(),
        side,
        backend: format!("cosim worker {side}"),
        backend_version: env!("CARGO_PKG_VERSION").into(),
    };
    match side {
        Side::Fluid => match crate::backend::build::build_fluid(&setup) {
            Ok(b) => serve_fluid(b, hello, input, out),
            Err(e) => {
                reply(&mut out, 0, &error_frame(0, &e))?;
                Err(e)
            }
        },
        Side::Dem => match crate::backend::build::build_dem(&setup) {
            Ok(b) => serve_dem(b, hello, input, out),
            Err(e) => {
                reply(&mut out, 0, &error_frame(0, &e))?;
                Err(e)
            }
        },
        Side::Coupler => Err(refuse(&mut out, "a worker serves the fluid or the DEM side".into())),
    }
}

/// Answers `welcome`, then serves the requests of a fluid backend (after `hello`).
pub fn serve_fluid<F: FluidBackend>(
    mut backend: F,
    hello: Hello,
    mut input: impl BufRead,
    mut out: impl Write,
) -> Result<(), CouplerError> {
    let welcome = Frame::Welcome { hello, grid: Some(backend.grid()), properties: None };
    reply(&mut out, 0, &welcome)?;
    let mut buf = Vec::new();
    let mut step = 0;
    while wire::read_line(&mut input, &mut buf).map_err(|e| io(step, &e))? {
        let answer = match wire::decode(&buf) {
            Ok(Frame::StartFluid { properties, kinematics, occupancy }) => backend
                .start(&properties, &kinematics, &occupancy)
                .map(|report| Frame::Exchanged { report }),
            Ok(Frame::AdvanceFluid { control }) => {
                step = control.step;
                backend
                    .advance(&control)
                    .map(|(loads, diagnostics)| Frame::FluidAdvanced { loads, diagnostics })
            }
            Ok(Frame::Exchange { kinematics, occupancy }) => {
                backend.exchange(&kinematics, &occupancy).map(|report| Frame::Exchanged { report })
            }
            Ok(Frame::Snapshot { step: s }) => {
                backend.snapshot(s).map(|snapshot| Frame::FluidSnapshot { snapshot })
            }
            Ok(Frame::Shutdown {}) => return reply(&mut out, step, &Frame::Bye {}),
            Ok(other) => Err(unexpected_request(Side::Fluid, step, &other)),
            Err(detail) => Err(CouplerError::Protocol { side: "coupler".into(), step, detail }),
        };
        let frame = answer.unwrap_or_else(|e| error_frame(step, &e));
        reply(&mut out, step, &frame)?;
    }
    Ok(())
}

/// Answers `welcome`, then serves the requests of a DEM backend (after `hello`).
pub fn serve_dem<D: DemBackend>(
    mut backend: D,
    hello: Hello,
    mut input: impl BufRead,
    mut out: impl Write,
) -> Result<(), CouplerError> {
    let welcome = Frame::Welcome { hello, grid: None, properties: Some(backend.properties()) };
    reply(&mut out, 0, &welcome)?;
    let mut buf = Vec::new();
    let mut step = 0;
    while wire::read_line(&mut input, &mut buf).map_err(|e| io(step, &e))? {
        let answer = match wire::decode(&buf) {
            Ok(Frame::StartDem { grid }) => backend
                .start(&grid)
                .map(|(kinematics, occupancy)| Frame::DemStarted { kinematics, occupancy }),
            Ok(Frame::AdvanceDem { control, loads }) => {
                step = control.step;
                backend.advance(&control, &loads).map(|(kinematics, occupancy, diagnostics)| {
                    Frame::DemAdvanced { kinematics, occupancy, diagnostics }
                })
            }
            Ok(Frame::Shutdown {}) => return reply(&mut out, step, &Frame::Bye {}),
            Ok(other) => Err(unexpected_request(Side::Dem, step, &other)),
            Err(detail) => Err(CouplerError::Protocol { side: "coupler".into(), step, detail }),
        };
        let frame = answer.unwrap_or_else(|e| error_frame(step, &e));
        reply(&mut out, step, &frame)?;
    }
    Ok(())
}

fn unexpected_request(side: Side, step: u64, f: &Frame) -> CouplerError {
    CouplerError::Protocol {
        side: "coupler".into(),
        step,
        detail: format!("`{}` is not a request the {side} side serves", f.kind()),
    }
}
