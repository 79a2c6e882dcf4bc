//! Process transport: a side runs as a child process that speaks the [`wire`] protocol on its
//! stdin and stdout; [`FluidProcess`] and [`DemProcess`] are proxies implementing the backend
//! traits, so the driver's loop is the same as in thread mode.
//!
//! A reader thread turns the child's stdout into frames, so every reply is awaited with a
//! timeout; a second thread keeps the last lines of the child's stderr (and copies them to a
//! file in the run folder) for the error message when the child dies. A child that exits, hangs
//! past its timeout or sends something that is not a frame becomes a [`CouplerError::Peer`]
//! naming the side, the command, the step and the cause; the child is then stopped.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, bounded};

use super::wire::{self, Bulk, Frame};
use crate::CouplerError;
use crate::backend::{
    DemBackend, ExchangeReport, FluidBackend, GridDescription, ParticleProperties, SideState,
};
use crate::schema::snapshot::FluidSnapshot;
use crate::schema::{
    DemDiagnostics, FaultKind, FluidDiagnostics, HydroLoads, Occupancy, ParticleKinematics,
    SCHEMA_VERSION, Side, StepControl,
};

/// Lines of a child's stderr kept for error messages.
const STDERR_TAIL_LINES: usize = 20;
/// Size asked for each pipe to and from a child, bytes (1 MB: Linux's default pipe-max-size).
const PIPE_BYTES: usize = 1 << 20;

/// How to start one side as a child process.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessSpec {
    /// Program and arguments.
    pub command: Vec<String>,
    /// Working folder of the child (default: the coupler's).
    pub cwd: Option<PathBuf>,
    /// File the child's stderr is copied to (default: none, only kept in memory).
    pub stderr_log: Option<PathBuf>,
    /// Longest wait for the handshake reply, s. Default 30.
    pub handshake_timeout_s: f64,
    /// Longest wait for any other reply, s. Default 600.
    pub step_timeout_s: f64,
    /// The bulk-array encoding offered first in `hello` (base64 is always offered too).
    /// Default [`Bulk::Binary`].
    pub bulk: Bulk,
}

impl ProcessSpec {
    /// A spec for `command` with the default timeouts and no stderr file.
    pub fn new(command: Vec<String>) -> Self {
        Self {
            command,
            cwd: None,
            stderr_log: None,
            handshake_timeout_s: 30.0,
            step_timeout_s: 600.0,
            bulk: Bulk::Binary,
        }
    }

    /// `cosim worker <side>` of this very executable.
    pub fn worker(side: Side) -> Result<Self, CouplerError> {
        let exe = std::env::current_exe().map_err(|e| CouplerError::Protocol {
            side: side.to_string(),
            step: 0,
            detail: format!("cannot find this program to start `cosim worker {side}`: {e}"),
        })?;
        Ok(Self::new(vec![exe.display().to_string(), "worker".into(), side.to_string()]))
    }
}

/// What the coupler tells a child in its `hello` frame.
#[derive(Debug, Clone)]
pub struct RunContext {
    /// The scene text of the run.
    pub scene_toml: String,
    /// The initial particles.
    pub particles: Vec<crate::scene::types::ParticleSpec>,
    /// Handover mode name ("overwrite" or "source").
    pub handover: String,
}

enum ReadEvent {
    Frame(wire::RawFrame),
    Eof,
    Failed(std::io::Error),
}

/// One child process speaking the protocol.
struct ChildSide {
    side: Side,
    program: String,
    child: Child,
    stdin: Option<BufWriter<ChildStdin>>,
    /// Returns decoded frames' buffers to the reader thread.
    free: Sender<wire::RawFrame>,
    /// Whether the child's `welcome` said it answers `save_state` / `restore_state`.
    checkpoint: bool,
    lines: Receiver<ReadEvent>,
    stderr_tail: Arc<Mutex<VecDeque<String>>>,
    step_timeout: Duration,
    step: u64,
    failed: bool,
    /// The bulk encoding the child chose in `welcome` (what it is sent).
    bulk: Bulk,
    writer: wire::FrameWriter,
    /// Keep the last reply's raw frame in `last_raw` instead of recycling it at once (the DEM
    /// side of a [`Relay`]).
    keep_raw: bool,
    /// The last reply as read, when `keep_raw` is set.
    last_raw: wire::RawFrame,
}

fn timeout(seconds: f64) -> Duration {
    Duration::try_from_secs_f64(seconds).unwrap_or(Duration::from_secs(600))
}

impl ChildSide {
    fn spawn(side: Side, spec: &ProcessSpec) -> Result<Self, CouplerError> {
        let program = spec.command.join(" ");
        let fail = |detail: String| CouplerError::Peer {
            side,
            program: program.clone(),
            step: 0,
            kind: FaultKind::PeerExited,
            detail,
        };
        let Some((exe, args)) = spec.command.split_first() else {
            return Err(fail("the command is empty; name the program to run".into()));
        };
        let mut cmd = Command::new(exe);
        cmd.args(args).stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped());
        if let Some(d) = &spec.cwd {
            cmd.current_dir(d);
        }
        let mut child = cmd.spawn().map_err(|e| {
            fail(format!("cannot start it: {e} (check the program exists and is executable)"))
        })?;
        let (Some(stdin), Some(stdout), Some(stderr)) =
            (child.stdin.take(), child.stdout.take(), child.stderr.take())
        else {
            let _ = child.kill();
            return Err(fail("its stdin/stdout/stderr pipes could not be opened".into()));
        };
        // Large pipes: a bulk frame then crosses in a few writes, not one per 64 KB (Linux's
        // default), each of which would wait for the other side to be scheduled. Best effort:
        // the kernel caps the size at /proc/sys/fs/pipe-max-size.
        for size in [PIPE_BYTES, PIPE_BYTES / 4] {
            let a = rustix::pipe::fcntl_setpipe_size(&stdin, size).is_ok();
            let b = rustix::pipe::fcntl_setpipe_size(&stdout, size).is_ok();
            if a && b {
                break;
            }
        }
        let stdin = Some(BufWriter::with_capacity(1 << 20, stdin));
        let (tx, lines) = bounded(2);
        // Frames the receiver has decoded come back to the reader, so their buffers (a
        // megabyte or more for an occupancy) are reused instead of allocated per frame.
        let (free_tx, free_rx) = bounded::<wire::RawFrame>(4);
        let name = format!("cosim-{side}-reader");
        let reader = std::thread::Builder::new().name(name).spawn(move || {
            let mut r = BufReader::with_capacity(1 << 20, stdout);
            loop {
                let mut raw = free_rx.try_recv().unwrap_or_default();
                let ev = match wire::read_frame(&mut r, &mut raw) {
                    Ok(true) => ReadEvent::Frame(raw),
                    Ok(false) => ReadEvent::Eof,
                    Err(e) => ReadEvent::Failed(e),
                };
                let stop = !matches!(ev, ReadEvent::Frame(_));
                if tx.send(ev).is_err() || stop {
                    break;
                }
            }
        });
        let stderr_tail = Arc::new(Mutex::new(VecDeque::new()));
        let tail = stderr_tail.clone();
        let mut file = spec.stderr_log.as_ref().and_then(|p| std::fs::File::create(p).ok());
        let name = format!("cosim-{side}-stderr");
        let errs = std::thread::Builder::new().name(name).spawn(move || {
            for line in BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                if let Some(f) = file.as_mut() {
                    let _ = writeln!(f, "{line}");
                }
                if let Ok(mut t) = tail.lock() {
                    if t.len() == STDERR_TAIL_LINES {
                        t.pop_front();
                    }
                    t.push_back(line);
                }
            }
        });
        if reader.is_err() || errs.is_err() {
            let _ = child.kill();
            return Err(fail("cannot start the threads that read its output".into()));
        }
        Ok(Self {
            side,
            program,
            child,
            stdin,
            lines,
            free: free_tx,
            stderr_tail,
            step_timeout: timeout(spec.step_timeout_s),
            step: 0,
            failed: false,
            bulk: Bulk::Base64,
            writer: wire::FrameWriter::default(),
            checkpoint: false,
            keep_raw: false,
            last_raw: wire::RawFrame::default(),
        })
    }

    /// Kills the child and reaps it (errors ignored: it may have exited already).
    fn stop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    fn error(&mut self, kind: FaultKind, detail: String) -> CouplerError {
        self.failed = true;
        CouplerError::Peer {
            side: self.side,
            program: self.program.clone(),
            step: self.step,
            kind,
            detail,
        }
    }

    fn stderr_lines(&self) -> String {
        // Give the stderr thread a moment to read what a dying child wrote last.
        std::thread::sleep(Duration::from_millis(50));
        let t = self.stderr_tail.lock().map(|t| t.iter().cloned().collect::<Vec<_>>());
        match t {
            Ok(lines) if !lines.is_empty() => {
                format!("; its last stderr lines:\n    {}", lines.join("\n    "))
            }
            _ => "; it wrote nothing on stderr".into(),
        }
    }

    /// Waits up to 5 s for the child to exit after it closed its stdout, and describes how.
    fn exit_status(&mut self) -> String {
        let t0 = Instant::now();
        loop {
            match self.child.try_wait() {
                Ok(Some(st)) => return describe_status(st),
                Ok(None) if t0.elapsed() < Duration::from_secs(5) => {
                    std::thread::sleep(Duration::from_millis(10));
                }
                Ok(None) => {
                    self.stop();
                    return "closed its stdout but did not exit; it was killed".into();
                }
                Err(e) => return format!("its status cannot be read: {e}"),
            }
        }
    }

    fn send(&mut self, frame: &Frame) -> Result<(), CouplerError> {
        self.write_checked(frame.kind(), |w, writer, bulk| writer.write(w, frame, bulk))
    }

    /// Writes one frame with `write` to the child's stdin; a failed write is the child's
    /// fault, reported with its exit status and last stderr lines.
    fn write_checked(
        &mut self,
        kind: &str,
        write: impl FnOnce(
            &mut BufWriter<ChildStdin>,
            &mut wire::FrameWriter,
            Bulk,
        ) -> std::io::Result<()>,
    ) -> Result<(), CouplerError> {
        if self.failed {
            return Err(self.error(FaultKind::PeerExited, "the child already failed".into()));
        }
        let r = match self.stdin.as_mut() {
            Some(w) => write(w, &mut self.writer, self.bulk),
            None => Err(std::io::Error::other("stdin closed")),
        };
        if let Err(e) = r {
            let status = self.exit_status();
            let tail = self.stderr_lines();
            return Err(self.error(
                FaultKind::PeerExited,
                format!("cannot send `{kind}` ({e}): the child {status}{tail}"),
            ));
        }
        Ok(())
    }

    fn recv(&mut self, request: &str, wait: Duration) -> Result<Frame, CouplerError> {
        let ev = match self.lines.recv_timeout(wait) {
            Ok(ev) => ev,
            Err(RecvTimeoutError::Timeout) => {
                self.stop();
                let tail = self.stderr_lines();
                return Err(self.error(
                    FaultKind::Timeout,
                    format!(
                        "no reply to `{request}` within {:.0} s (transport.step_timeout_s or \
                         handshake_timeout_s in the scene); the child was stopped{tail}",
                        wait.as_secs_f64()
                    ),
                ));
            }
            Err(RecvTimeoutError::Disconnected) => ReadEvent::Eof,
        };
        match ev {
            ReadEvent::Frame(mut raw) => match self.decode_and_recycle(&mut raw) {
                Ok(Frame::Error { step, detail }) => {
                    self.step = self.step.max(step);
                    Err(self.error(FaultKind::Backend, format!("it reported: {detail}")))
                }
                Ok(f) => Ok(f),
                Err(e) => {
                    self.stop();
                    Err(self.error(
                        FaultKind::Protocol,
                        format!("its reply to `{request}` is {e}; the child was stopped"),
                    ))
                }
            },
            ReadEvent::Eof => {
                let status = self.exit_status();
                let tail = self.stderr_lines();
                Err(self.error(
                    FaultKind::PeerExited,
                    format!("the child {status} before replying to `{request}`{tail}"),
                ))
            }
            ReadEvent::Failed(e) => {
                self.stop();
                Err(self.error(
                    FaultKind::Protocol,
                    format!("reading its reply to `{request}` failed: {e}; the child was stopped"),
                ))
            }
        }
    }

    /// Decodes a frame and hands its buffers back to the reader thread (with `keep_raw`, the
    /// frame is kept in `last_raw` and the one kept before goes back instead).
    fn decode_and_recycle(&mut self, raw: &mut wire::RawFrame) -> Result<Frame, String> {
        let f = wire::decode_frame(raw);
        if self.keep_raw {
            std::mem::swap(raw, &mut self.last_raw);
        }
        let _ = self.free.try_send(std::mem::take(raw));
        f
    }

    /// Sends a frame already encoded as `blob` (may be empty) and its JSON `line` (with its
    /// `\n`).
    fn send_raw(&mut self, kind: &str, blob: &[u8], line: &[u8]) -> Result<(), CouplerError> {
        self.write_checked(kind, |w, _, _| wire::write_raw_frame(w, blob, line))
    }

    fn call(&mut self, frame: &Frame) -> Result<Frame, CouplerError> {
        self.send(frame)?;
        self.recv(frame.kind(), self.step_timeout)
    }

    /// `save_state`: the child's state, or `None` when its `welcome` did not offer checkpoints.
    fn save_state(&mut self) -> Result<Option<SideState>, CouplerError> {
        if !self.checkpoint {
            return Ok(None);
        }
        let req = Frame::SaveState {};
        match self.call(&req)? {
            Frame::State { state } => Ok(Some(state.into())),
            other => Err(self.unexpected(req.kind(), &other, "state")),
        }
    }

    /// `restore_state`, refused up front for a child that did not offer checkpoints.
    fn restore_state(&mut self, state: SideState) -> Result<(), CouplerError> {
        if !self.checkpoint {
            return Err(CouplerError::Checkpoint {
                path: format!("({} side)", self.side),
                detail: format!(
                    "`{}` does not offer checkpoints (its `welcome` has no `checkpoint: true`), so it cannot resume a run",
                    self.program
                ),
            });
        }
        let req = Frame::RestoreState { state: state.into() };
        match self.call(&req)? {
            Frame::Restored {} => Ok(()),
            other => Err(self.unexpected(req.kind(), &other, "restored")),
        }
    }

    fn unexpected(&mut self, request: &str, got: &Frame, expected: &str) -> CouplerError {
        self.error(
            FaultKind::Protocol,
            format!(
                "it answered `{request}` with `{}`; the protocol expects `{expected}`",
                got.kind()
            ),
        )
    }

    /// Sends `hello` and waits for `welcome`; checks the role and the schema version.
    fn handshake(
        &mut self,
        ctx: &RunContext,
        spec: &ProcessSpec,
    ) -> Result<(Option<GridDescription>, Option<ParticleProperties>), CouplerError> {
        let hello = Frame::Hello {
            schema_version: SCHEMA_VERSION.into(),
            side: self.side,
            scene_toml: ctx.scene_toml.clone(),
            particles: ctx.particles.clone(),
            handover: ctx.handover.clone(),
            bulk: match spec.bulk {
                Bulk::Binary => vec![Bulk::Binary, Bulk::Base64],
                Bulk::Base64 => vec![Bulk::Base64],
            },
        };
        self.send(&hello)?;
        match self.recv("hello", timeout(spec.handshake_timeout_s))? {
            Frame::Welcome { hello, grid, properties, bulk, checkpoint } => {
                self.checkpoint = checkpoint;
                let bulk = bulk.unwrap_or_default();
                if bulk == Bulk::Binary && spec.bulk != Bulk::Binary {
                    return Err(self.error(
                        FaultKind::Protocol,
                        "it chose the binary bulk encoding, which `hello` did not offer \
                         (transport.bulk = \"base64\" in the scene)"
                            .into(),
                    ));
                }
                self.bulk = bulk;
                if hello.side != self.side {
                    return Err(self.error(
                        FaultKind::Protocol,
                        format!(
                            "it introduced itself as the {} side; it was started as the {} side",
                            hello.side, self.side
                        ),
                    ));
                }
                if let Err(e) = crate::schema::check_compatible(self.side, &hello.schema_version) {
                    return Err(self.error(FaultKind::Protocol, e.to_string()));
                }
                Ok((grid, properties))
            }
            other => Err(self.unexpected("hello", &other, "welcome")),
        }
    }
}

fn describe_status(st: std::process::ExitStatus) -> String {
    if let Some(code) = st.code() {
        return format!("exited with status {code}");
    }
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        if let Some(sig) = st.signal() {
            return format!("was killed by signal {sig}");
        }
    }
    format!("ended ({st})")
}

impl Drop for ChildSide {
    fn drop(&mut self) {
        if !self.failed
            && let Some(mut w) = self.stdin.take()
            && wire::write_frame(&mut w, &Frame::Shutdown {}).is_ok()
        {
            // Close its stdin too (a child behind a pipeline ends at the end of its input),
            // then give a well-behaved child a moment to answer `bye` and exit.
            drop(w);
            let _ = self.lines.recv_timeout(Duration::from_secs(5));
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_secs(2) {
                if let Ok(Some(_)) = self.child.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        self.stdin = None;
        self.stop();
    }
}

/// The fluid side in a child process.
pub struct FluidProcess {
    child: ChildSide,
    grid: GridDescription,
    /// The `exchange` request of the last step, kept so the next one reuses its occupancy
    /// buffers (megabytes per step; the kinematics, a few kB, are cloned anew).
    exchange_req: Option<Frame>,
    /// Where the DEM child's last reply waits to be relayed, when both sides are children.
    relay: Option<Relay>,
    /// Exchange requests relayed so far.
    relayed: u64,
}

impl FluidProcess {
    /// Starts the child and does the handshake (it must send the grid in its `welcome`).
    pub fn spawn(spec: &ProcessSpec, ctx: &RunContext) -> Result<Self, CouplerError> {
        let mut child = ChildSide::spawn(Side::Fluid, spec)?;
        let (grid, _) = child.handshake(ctx, spec)?;
        let Some(grid) = grid else {
            return Err(child.error(
                FaultKind::Protocol,
                "its `welcome` has no `grid`; the fluid side must send its grid".into(),
            ));
        };
        Ok(Self { child, grid, exchange_req: None, relay: None, relayed: 0 })
    }

    /// Relays the DEM child's replies through `relay` (see [`Relay`]).
    pub fn relay_from(&mut self, relay: Relay) {
        self.relay = Some(relay);
    }

    fn exchanged(&mut self, req: &Frame) -> Result<ExchangeReport, CouplerError> {
        match self.child.call(req)? {
            Frame::Exchanged { report } => Ok(report),
            other => Err(self.child.unexpected(req.kind(), &other, "exchanged")),
        }
    }
}

impl FluidBackend for FluidProcess {
    fn grid(&self) -> GridDescription {
        self.grid.clone()
    }

    fn start(
        &mut self,
        props: &ParticleProperties,
        kin: &ParticleKinematics,
        occ: &Occupancy,
    ) -> Result<ExchangeReport, CouplerError> {
        self.exchanged(&Frame::StartFluid {
            properties: props.clone(),
            kinematics: kin.clone(),
            occupancy: occ.clone(),
        })
    }

    fn advance(
        &mut self,
        ctl: &StepControl,
    ) -> Result<(HydroLoads, FluidDiagnostics), CouplerError> {
        self.child.step = ctl.step;
        let req = Frame::AdvanceFluid { control: ctl.clone() };
        match self.child.call(&req)? {
            Frame::FluidAdvanced { loads, diagnostics } => Ok((loads, diagnostics)),
            other => Err(self.child.unexpected(req.kind(), &other, "fluid_advanced")),
        }
    }

    fn exchange(
        &mut self,
        kin: &ParticleKinematics,
        occ: &Occupancy,
    ) -> Result<ExchangeReport, CouplerError> {
        if let Some(relay) = &self.relay {
            let mut slot = relay.0.lock().unwrap_or_else(|p| p.into_inner());
            // A blob goes only to a child that asked for binary frames.
            let fits = |r: &RelayFrame| self.child.bulk == Bulk::Binary || r.blob.is_empty();
            if let Some(r) = slot.as_mut().filter(|r| r.holds(kin, occ) && fits(r)) {
                r.ready = false;
                let sent = self.child.send_raw("exchange", &r.blob, &r.line);
                drop(slot);
                sent?;
                self.relayed += 1;
                return match self.child.recv("exchange", self.child.step_timeout)? {
                    Frame::Exchanged { report } => Ok(report),
                    other => Err(self.child.unexpected("exchange", &other, "exchanged")),
                };
            }
        }
        let req = match self.exchange_req.take() {
            Some(Frame::Exchange { mut kinematics, mut occupancy }) => {
                kinematics.clone_from(kin);
                copy_occupancy(&mut occupancy, occ);
                Frame::Exchange { kinematics, occupancy }
            }
            _ => Frame::Exchange { kinematics: kin.clone(), occupancy: occ.clone() },
        };
        let r = self.exchanged(&req);
        self.exchange_req = Some(req);
        r
    }

    fn relayed_exchanges(&self) -> u64 {
        self.relayed
    }

    fn snapshot(&mut self, step: u64) -> Result<FluidSnapshot, CouplerError> {
        let req = Frame::Snapshot { step };
        match self.child.call(&req)? {
            Frame::FluidSnapshot { snapshot } => Ok(snapshot),
            other => Err(self.child.unexpected(req.kind(), &other, "fluid_snapshot")),
        }
    }

    fn save_state(&mut self) -> Result<Option<SideState>, CouplerError> {
        self.child.save_state()
    }

    fn restore_state(&mut self, state: SideState) -> Result<(), CouplerError> {
        self.child.restore_state(state)
    }
}

/// Copies `src` into `dst`, reusing `dst`'s buffers (the derived `clone_from` would allocate).
fn copy_occupancy(dst: &mut Occupancy, src: &Occupancy) {
    dst.step = src.step;
    for (d, s) in [
        (&mut dst.centre, &src.centre),
        (&mut dst.face_x, &src.face_x),
        (&mut dst.face_y, &src.face_y),
        (&mut dst.face_z, &src.face_z),
    ] {
        d.dims = s.dims;
        d.particle.0.clone_from(&s.particle.0);
        d.cell.0.clone_from(&s.cell.0);
        d.fraction.0.clone_from(&s.fraction.0);
    }
}

/// Hands the DEM child's `dem_advanced` reply to the fluid child as its `exchange` request
/// without decoding and re-encoding it: the blob goes on unchanged and the frame line is the
/// reply's `kinematics` and `occupancy` JSON (blob references) under `"type": "exchange"`.
///
/// The driver passes the fluid side exactly what the DEM side returned (PROTOCOL.md, "One
/// coupling step"), so the relayed bytes decode to the values the coupler checked and recorded.
/// [`RelayFrame::holds`] makes sure of it: the values must be the very ones decoded from the
/// reply (the same buffers, steps and lengths); anything else is encoded as usual.
#[derive(Debug, Clone, Default)]
pub struct Relay(Arc<Mutex<Option<RelayFrame>>>);

/// The last `dem_advanced` reply, ready to go to the fluid child.
#[derive(Debug)]
struct RelayFrame {
    /// Whether it holds a reply not relayed yet.
    ready: bool,
    /// The reply's blob (empty for a base64 reply).
    blob: Vec<u8>,
    /// The `exchange` frame line, with its `\n`.
    line: Vec<u8>,
    /// What identifies the decoded values ([`relay_key`]).
    key: RelayKey,
}

/// Steps, then address and length of each bulk array, and the grid dims of each list.
type RelayKey = [usize; 48];

/// The steps, addresses and lengths that identify decoded kinematics and occupancy: moving the
/// values out of the decoded frame keeps their buffers, any copy or rebuild does not.
fn relay_key(kin: &ParticleKinematics, occ: &Occupancy) -> RelayKey {
    let mut key = [0usize; 48];
    let mut at = 0;
    let mut put = |v: usize| {
        key[at] = v;
        at += 1;
    };
    put(kin.step as usize);
    put(occ.step as usize);
    for (p, n) in [
        (kin.ids.as_ptr().cast::<u8>(), kin.ids.len()),
        (kin.positions_m.as_ptr().cast(), kin.positions_m.len()),
        (kin.velocities_m_s.as_ptr().cast(), kin.velocities_m_s.len()),
        (kin.angular_velocities_rad_s.as_ptr().cast(), kin.angular_velocities_rad_s.len()),
        (kin.orientations.as_ptr().cast(), kin.orientations.len()),
    ] {
        put(p as usize);
        put(n);
    }
    for s in [&occ.centre, &occ.face_x, &occ.face_y, &occ.face_z] {
        s.dims.iter().for_each(|&d| put(d as usize));
        for (p, n) in [
            (s.particle.as_ptr().cast::<u8>(), s.particle.len()),
            (s.cell.as_ptr().cast(), s.cell.len()),
            (s.fraction.as_ptr().cast(), s.fraction.len()),
        ] {
            put(p as usize);
            put(n);
        }
    }
    key
}

impl Default for RelayFrame {
    fn default() -> Self {
        Self { ready: false, blob: Vec::new(), line: Vec::new(), key: [0; 48] }
    }
}

/// The two payloads of a `dem_advanced` line, as raw JSON.
#[derive(serde::Deserialize)]
struct DemAdvancedPayload<'a> {
    #[serde(borrow)]
    kinematics: &'a serde_json::value::RawValue,
    #[serde(borrow)]
    occupancy: &'a serde_json::value::RawValue,
}

impl RelayFrame {
    /// Takes the reply in `raw` (swapping buffers, no copy of the blob), decoded as `kin` and
    /// `occ`; leaves it not ready if its line cannot be split.
    fn fill(&mut self, raw: &mut wire::RawFrame, kin: &ParticleKinematics, occ: &Occupancy) {
        self.ready = false;
        let line = raw.line.strip_suffix(b"\n").unwrap_or(&raw.line);
        let Ok(p) = serde_json::from_slice::<DemAdvancedPayload>(line) else { return };
        self.line.clear();
        self.line.extend_from_slice(b"{\"type\":\"exchange\",\"kinematics\":");
        self.line.extend_from_slice(p.kinematics.get().as_bytes());
        self.line.extend_from_slice(b",\"occupancy\":");
        self.line.extend_from_slice(p.occupancy.get().as_bytes());
        self.line.extend_from_slice(b"}\n");
        if raw.binary {
            std::mem::swap(&mut self.blob, &mut raw.blob);
        } else {
            self.blob.clear();
        }
        self.key = relay_key(kin, occ);
        self.ready = true;
    }

    /// Whether this holds the reply that was decoded as `kin` and `occ`.
    fn holds(&self, kin: &ParticleKinematics, occ: &Occupancy) -> bool {
        self.ready && relay_key(kin, occ) == self.key
    }
}

/// The DEM side in a child process.
pub struct DemProcess {
    child: ChildSide,
    props: ParticleProperties,
    relay: Option<Relay>,
}

impl DemProcess {
    /// Starts the child and does the handshake (it must send the particle properties).
    pub fn spawn(spec: &ProcessSpec, ctx: &RunContext) -> Result<Self, CouplerError> {
        let mut child = ChildSide::spawn(Side::Dem, spec)?;
        let (_, props) = child.handshake(ctx, spec)?;
        let Some(props) = props else {
            return Err(child.error(
                FaultKind::Protocol,
                "its `welcome` has no `properties`; the DEM side must send them".into(),
            ));
        };
        Ok(Self { child, props, relay: None })
    }

    /// Offers each `dem_advanced` reply to the fluid child through `relay` (see [`Relay`]).
    pub fn relay_to(&mut self, relay: Relay) {
        self.child.keep_raw = true;
        self.relay = Some(relay);
    }
}

impl DemBackend for DemProcess {
    fn properties(&self) -> ParticleProperties {
        self.props.clone()
    }

    fn start(
        &mut self,
        grid: &GridDescription,
    ) -> Result<(ParticleKinematics, Occupancy), CouplerError> {
        let req = Frame::StartDem { grid: grid.clone() };
        match self.child.call(&req)? {
            Frame::DemStarted { kinematics, occupancy } => Ok((kinematics, occupancy)),
            other => Err(self.child.unexpected(req.kind(), &other, "dem_started")),
        }
    }

    fn advance(
        &mut self,
        ctl: &StepControl,
        loads: &HydroLoads,
    ) -> Result<(ParticleKinematics, Occupancy, DemDiagnostics), CouplerError> {
        self.child.step = ctl.step;
        let req = Frame::AdvanceDem { control: ctl.clone(), loads: loads.clone() };
        match self.child.call(&req)? {
            Frame::DemAdvanced { kinematics, occupancy, diagnostics } => {
                if let Some(relay) = &self.relay {
                    let mut slot = relay.0.lock().unwrap_or_else(|p| p.into_inner());
                    let r = slot.get_or_insert_with(RelayFrame::default);
                    r.fill(&mut self.child.last_raw, &kinematics, &occupancy);
                }
                Ok((kinematics, occupancy, diagnostics))
            }
            other => Err(self.child.unexpected(req.kind(), &other, "dem_advanced")),
        }
    }

    fn save_state(&mut self) -> Result<Option<SideState>, CouplerError> {
        self.child.save_state()
    }

    fn restore_state(&mut self, state: SideState) -> Result<(), CouplerError> {
        self.child.restore_state(state)
    }
}
