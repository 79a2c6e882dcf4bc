//! The child's end of the process protocol: serve one side's backend over a reader and a
//! writer (`cosim worker fluid|dem` uses stdin and stdout).
//!
//! The first frame must be `hello`; the built-in backend of the asked side is built from the
//! scene and particles it carries, `welcome` goes back, then each request is answered in
//! order. A request the backend fails answers `error` (the coupler stops the run); `shutdown`
//! answers `bye` and ends the loop; the end of the input ends it too.

use std::io::{BufRead, Write};

use super::wire::{self, Bulk, Frame};
use crate::CouplerError;
use crate::backend::{DemBackend, FluidBackend};
use crate::exchange::Handover;
use crate::scene::SceneOrigin;
use crate::schema::{Hello, SCHEMA_VERSION, Side};

fn io(step: u64, e: &std::io::Error) -> CouplerError {
    wire::io_error(Side::Coupler, step, "the coupler's stream", e)
}

/// The child's end of the two streams, with the bulk encoding agreed in the handshake.
pub struct Connection<R, W> {
    input: R,
    out: W,
    raw: wire::RawFrame,
    writer: wire::FrameWriter,
    bulk: Bulk,
}

impl<R: BufRead, W: Write> Connection<R, W> {
    /// A connection writing base64 until [`Connection::set_bulk`].
    pub fn new(input: R, out: W) -> Self {
        Self {
            input,
            out,
            raw: wire::RawFrame::default(),
            writer: wire::FrameWriter::default(),
            bulk: Bulk::Base64,
        }
    }

    /// The encoding of the bulk arrays in the frames written from now on.
    pub fn set_bulk(&mut self, bulk: Bulk) {
        self.bulk = bulk;
    }

    /// The next request: `None` at the end of the input, `Some(Err)` for a line that is not
    /// a frame.
    fn next(&mut self, step: u64) -> Result<Option<Result<Frame, String>>, CouplerError> {
        if !wire::read_frame(&mut self.input, &mut self.raw).map_err(|e| io(step, &e))? {
            return Ok(None);
        }
        Ok(Some(wire::decode_frame(&mut self.raw)))
    }

    fn reply(&mut self, step: u64, f: &Frame) -> Result<(), CouplerError> {
        self.writer.write(&mut self.out, f, self.bulk).map_err(|e| io(step, &e))
    }
}

fn error_frame(step: u64, e: &CouplerError) -> Frame {
    Frame::Error { step, detail: e.to_string() }
}

/// Serves the built-in backend of `side` (`Side::Fluid` or `Side::Dem`) until `shutdown` or
/// the end of `input`. Errors: the streams failed, or the first frame is not a valid `hello`
/// (an `error` frame saying why is sent first).
pub fn serve(side: Side, input: impl BufRead, out: impl Write) -> Result<(), CouplerError> {
    let mut conn = Connection::new(input, out);
    let Some(first) = conn.next(0)? else {
        return Ok(());
    };
    let refuse = |conn: &mut Connection<_, _>, detail: String| -> CouplerError {
        let e = CouplerError::Protocol { side: "coupler".into(), step: 0, detail };
        let _ = conn.reply(0, &error_frame(0, &e));
        e
    };
    let (schema_version, asked, scene_toml, particles, handover, bulk) = match first {
        Ok(Frame::Hello { schema_version, side, scene_toml, particles, handover, bulk }) => {
            (schema_version, side, scene_toml, particles, handover, bulk)
        }
        Ok(other) => {
            return Err(refuse(
                &mut conn,
                format!("the first frame is `{}`, not `hello`", other.kind()),
            ));
        }
        Err(e) => return Err(refuse(&mut conn, e)),
    };
    if asked != side {
        return Err(refuse(
            &mut conn,
            format!("this worker serves the {side} side, but `hello` asks for the {asked} side"),
        ));
    }
    if let Err(e) = crate::schema::check_compatible(Side::Coupler, &schema_version) {
        return Err(refuse(&mut conn, e.to_string()));
    }
    let Some(handover) = Handover::from_name(&handover) else {
        return Err(refuse(
            &mut conn,
            format!("handover '{handover}' is not one of \"overwrite\", \"source\""),
        ));
    };
    let built = crate::scene::from_text(&scene_toml, SceneOrigin::Text, std::path::Path::new(""))
        .and_then(|scene| crate::backend::build::setup_from_scene(&scene, &particles, handover));
    let setup = match built {
        Ok((setup, _)) => setup,
        Err(e) => {
            conn.reply(0, &error_frame(0, &e))?;
            return Err(e);
        }
    };
    // Binary bulk arrays when the coupler offers them (they skip base64 and the JSON string
    // scan of every byte).
    conn.set_bulk(if bulk.contains(&Bulk::Binary) { Bulk::Binary } else { Bulk::Base64 });
    let hello = Hello {
        schema_version: SCHEMA_VERSION.into(),
        side,
        backend: format!("cosim worker {side}"),
        backend_version: env!("CARGO_PKG_VERSION").into(),
    };
    match side {
        Side::Fluid => match crate::backend::build::build_fluid(&setup) {
            Ok(b) => serve_fluid(b, hello, &mut conn),
            Err(e) => {
                conn.reply(0, &error_frame(0, &e))?;
                Err(e)
            }
        },
        Side::Dem => match crate::backend::build::build_dem(&setup) {
            Ok(b) => serve_dem(b, hello, &mut conn),
            Err(e) => {
                conn.reply(0, &error_frame(0, &e))?;
                Err(e)
            }
        },
        Side::Coupler => Err(refuse(&mut conn, "a worker serves the fluid or the DEM side".into())),
    }
}

/// Answers `welcome`, then serves the requests of a fluid backend (after `hello`).
pub fn serve_fluid<F: FluidBackend>(
    mut backend: F,
    hello: Hello,
    conn: &mut Connection<impl BufRead, impl Write>,
) -> Result<(), CouplerError> {
    let bulk = Some(conn.bulk);
    let welcome = Frame::Welcome {
        hello,
        grid: Some(backend.grid()),
        properties: None,
        bulk,
        checkpoint: true,
    };
    conn.reply(0, &welcome)?;
    let mut step = 0;
    while let Some(request) = conn.next(step)? {
        let answer = match request {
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
                let r = backend.exchange(&kinematics, &occupancy);
                occupancy.recycle();
                r.map(|report| Frame::Exchanged { report })
            }
            Ok(Frame::Snapshot { step: s }) => {
                backend.snapshot(s).map(|snapshot| Frame::FluidSnapshot { snapshot })
            }
            Ok(Frame::SaveState {}) => backend.save_state().and_then(|s| state_frame(s, step)),
            Ok(Frame::RestoreState { state }) => {
                backend.restore_state(state.into()).map(|()| Frame::Restored {})
            }
            Ok(Frame::Shutdown {}) => return conn.reply(step, &Frame::Bye {}),
            Ok(other) => Err(unexpected_request(Side::Fluid, step, &other)),
            Err(detail) => Err(CouplerError::Protocol { side: "coupler".into(), step, detail }),
        };
        let frame = answer.unwrap_or_else(|e| error_frame(step, &e));
        conn.reply(step, &frame)?;
    }
    Ok(())
}

/// Answers `welcome`, then serves the requests of a DEM backend (after `hello`).
pub fn serve_dem<D: DemBackend>(
    mut backend: D,
    hello: Hello,
    conn: &mut Connection<impl BufRead, impl Write>,
) -> Result<(), CouplerError> {
    let bulk = Some(conn.bulk);
    let welcome = Frame::Welcome {
        hello,
        grid: None,
        properties: Some(backend.properties()),
        bulk,
        checkpoint: true,
    };
    conn.reply(0, &welcome)?;
    let mut step = 0;
    while let Some(request) = conn.next(step)? {
        let answer = match request {
            Ok(Frame::StartDem { grid }) => backend
                .start(&grid)
                .map(|(kinematics, occupancy)| Frame::DemStarted { kinematics, occupancy }),
            Ok(Frame::AdvanceDem { control, loads }) => {
                step = control.step;
                backend.advance(&control, &loads).map(|(kinematics, occupancy, diagnostics)| {
                    Frame::DemAdvanced { kinematics, occupancy, diagnostics }
                })
            }
            Ok(Frame::SaveState {}) => backend.save_state().and_then(|s| state_frame(s, step)),
            Ok(Frame::RestoreState { state }) => {
                backend.restore_state(state.into()).map(|()| Frame::Restored {})
            }
            Ok(Frame::Shutdown {}) => return conn.reply(step, &Frame::Bye {}),
            Ok(other) => Err(unexpected_request(Side::Dem, step, &other)),
            Err(detail) => Err(CouplerError::Protocol { side: "coupler".into(), step, detail }),
        };
        let frame = answer.unwrap_or_else(|e| error_frame(step, &e));
        conn.reply(step, &frame)?;
        if let Frame::DemAdvanced { occupancy, .. } = frame {
            backend.recycle(occupancy);
        }
    }
    Ok(())
}

/// The `state` reply, or why there is none.
fn state_frame(s: Option<crate::checkpoint::SideState>, step: u64) -> Result<Frame, CouplerError> {
    let s = s.ok_or_else(|| CouplerError::Protocol {
        side: "coupler".into(),
        step,
        detail: "this backend cannot save its state".into(),
    })?;
    Ok(Frame::State { state: s.into() })
}

fn unexpected_request(side: Side, step: u64, f: &Frame) -> CouplerError {
    CouplerError::Protocol {
        side: "coupler".into(),
        step,
        detail: format!("`{}` is not a request the {side} side serves", f.kind()),
    }
}
