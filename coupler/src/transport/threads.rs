//! Thread transport: each side runs on its own thread and serves requests that carry schema
//! messages over crossbeam channels; [`FluidThread`] and [`DemThread`] are proxies that
//! implement the backend traits, so the driver's loop is the same in every mode.
//!
//! Nothing but messages crosses: a request owns (clones of) the messages it carries, the side
//! thread owns its backend. A side that fails answers with its error; a side thread that dies
//! is reported as a protocol error naming the side and the step.

use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender, bounded};

use crate::CouplerError;
use crate::backend::{
    DemBackend, ExchangeReport, FluidBackend, GridDescription, ParticleProperties, SideState,
};
use crate::schema::snapshot::FluidSnapshot;
use crate::schema::{
    DemDiagnostics, FluidDiagnostics, HydroLoads, Occupancy, ParticleKinematics, StepControl,
};

enum FluidRequest {
    Start(Box<(ParticleProperties, ParticleKinematics, Occupancy)>),
    Advance(StepControl),
    Exchange(Box<(ParticleKinematics, Occupancy)>),
    Snapshot(u64),
    SaveState,
    RestoreState(Box<SideState>),
}

enum FluidReply {
    Exchanged(ExchangeReport),
    Advanced(Box<(HydroLoads, FluidDiagnostics)>),
    Snapshot(Box<FluidSnapshot>),
    State(Option<Box<SideState>>),
    Restored,
}

enum DemRequest {
    Start(GridDescription),
    Advance(Box<(StepControl, HydroLoads)>),
    SaveState,
    RestoreState(Box<SideState>),
    /// An occupancy the coupler is done with, for the DEM thread's free list (no reply).
    Recycle(Box<Occupancy>),
}

enum DemReply {
    Started(Box<(ParticleKinematics, Occupancy)>),
    Advanced(Box<(ParticleKinematics, Occupancy, DemDiagnostics)>),
    State(Option<Box<SideState>>),
    Restored,
}

fn gone(side: &str, step: u64) -> CouplerError {
    CouplerError::Protocol {
        side: side.into(),
        step,
        detail: "the side's thread stopped (it panicked or exited)".into(),
    }
}

fn unexpected(side: &str, step: u64) -> CouplerError {
    CouplerError::Protocol {
        side: side.into(),
        step,
        detail: "the side answered with the wrong message".into(),
    }
}

/// The fluid side on its own thread.
pub struct FluidThread {
    grid: GridDescription,
    tx: Option<Sender<FluidRequest>>,
    rx: Receiver<Result<FluidReply, CouplerError>>,
    join: Option<JoinHandle<()>>,
    step: u64,
}

impl FluidThread {
    /// Moves `backend` onto a new thread named `cosim-fluid`.
    pub fn spawn<F: FluidBackend + 'static>(mut backend: F) -> Result<Self, CouplerError> {
        let grid = backend.grid();
        let (tx, req_rx) = bounded::<FluidRequest>(1);
        let (rep_tx, rx) = bounded(1);
        let join = std::thread::Builder::new()
            .name("cosim-fluid".into())
            .spawn(move || {
                for req in req_rx {
                    let r = match req {
                        FluidRequest::Start(b) => {
                            backend.start(&b.0, &b.1, &b.2).map(FluidReply::Exchanged)
                        }
                        FluidRequest::Advance(c) => {
                            backend.advance(&c).map(|x| FluidReply::Advanced(Box::new(x)))
                        }
                        FluidRequest::Exchange(b) => {
                            backend.exchange(&b.0, &b.1).map(FluidReply::Exchanged)
                        }
                        FluidRequest::Snapshot(step) => {
                            backend.snapshot(step).map(|x| FluidReply::Snapshot(Box::new(x)))
                        }
                        FluidRequest::SaveState => {
                            backend.save_state().map(|x| FluidReply::State(x.map(Box::new)))
                        }
                        FluidRequest::RestoreState(b) => {
                            backend.restore_state(*b).map(|()| FluidReply::Restored)
                        }
                    };
                    if rep_tx.send(r).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| CouplerError::Protocol {
                side: "fluid".into(),
                step: 0,
                detail: format!("cannot start the thread: {e}"),
            })?;
        Ok(Self { grid, tx: Some(tx), rx, join: Some(join), step: 0 })
    }

    fn call(&mut self, req: FluidRequest) -> Result<FluidReply, CouplerError> {
        let tx = self.tx.as_ref().ok_or_else(|| gone("fluid", self.step))?;
        tx.send(req).map_err(|_| gone("fluid", self.step))?;
        self.rx.recv().map_err(|_| gone("fluid", self.step))?
    }
}

impl Drop for FluidThread {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

impl FluidBackend for FluidThread {
    fn grid(&self) -> GridDescription {
        self.grid.clone()
    }

    fn start(
        &mut self,
        props: &ParticleProperties,
        kin: &ParticleKinematics,
        occ: &Occupancy,
    ) -> Result<ExchangeReport, CouplerError> {
        match self.call(FluidRequest::Start(Box::new((props.clone(), kin.clone(), occ.clone()))))? {
            FluidReply::Exchanged(r) => Ok(r),
            _ => Err(unexpected("fluid", 0)),
        }
    }

    fn advance(
        &mut self,
        ctl: &StepControl,
    ) -> Result<(HydroLoads, FluidDiagnostics), CouplerError> {
        self.step = ctl.step;
        match self.call(FluidRequest::Advance(ctl.clone()))? {
            FluidReply::Advanced(b) => Ok(*b),
            _ => Err(unexpected("fluid", ctl.step)),
        }
    }

    fn exchange(
        &mut self,
        kin: &ParticleKinematics,
        occ: &Occupancy,
    ) -> Result<ExchangeReport, CouplerError> {
        match self.call(FluidRequest::Exchange(Box::new((kin.clone(), occ.clone()))))? {
            FluidReply::Exchanged(r) => Ok(r),
            _ => Err(unexpected("fluid", self.step)),
        }
    }

    fn snapshot(&mut self, step: u64) -> Result<FluidSnapshot, CouplerError> {
        match self.call(FluidRequest::Snapshot(step))? {
            FluidReply::Snapshot(b) => Ok(*b),
            _ => Err(unexpected("fluid", self.step)),
        }
    }

    fn save_state(&mut self) -> Result<Option<SideState>, CouplerError> {
        match self.call(FluidRequest::SaveState)? {
            FluidReply::State(b) => Ok(b.map(|b| *b)),
            _ => Err(unexpected("fluid", self.step)),
        }
    }

    fn restore_state(&mut self, state: SideState) -> Result<(), CouplerError> {
        match self.call(FluidRequest::RestoreState(Box::new(state)))? {
            FluidReply::Restored => Ok(()),
            _ => Err(unexpected("fluid", self.step)),
        }
    }
}

/// The DEM side on its own thread.
pub struct DemThread {
    props: ParticleProperties,
    tx: Option<Sender<DemRequest>>,
    rx: Receiver<Result<DemReply, CouplerError>>,
    join: Option<JoinHandle<()>>,
    step: u64,
}

impl DemThread {
    /// Moves `backend` onto a new thread named `cosim-dem`.
    pub fn spawn<D: DemBackend + 'static>(mut backend: D) -> Result<Self, CouplerError> {
        let props = backend.properties();
        let (tx, req_rx) = bounded::<DemRequest>(1);
        let (rep_tx, rx) = bounded(1);
        let join = std::thread::Builder::new()
            .name("cosim-dem".into())
            .spawn(move || {
                for req in req_rx {
                    let r = match req {
                        DemRequest::Start(g) => {
                            backend.start(&g).map(|x| DemReply::Started(Box::new(x)))
                        }
                        DemRequest::Advance(b) => {
                            backend.advance(&b.0, &b.1).map(|x| DemReply::Advanced(Box::new(x)))
                        }
                        DemRequest::SaveState => {
                            backend.save_state().map(|x| DemReply::State(x.map(Box::new)))
                        }
                        DemRequest::RestoreState(b) => {
                            backend.restore_state(*b).map(|()| DemReply::Restored)
                        }
                        DemRequest::Recycle(o) => {
                            backend.recycle(*o);
                            continue;
                        }
                    };
                    if rep_tx.send(r).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| CouplerError::Protocol {
                side: "dem".into(),
                step: 0,
                detail: format!("cannot start the thread: {e}"),
            })?;
        Ok(Self { props, tx: Some(tx), rx, join: Some(join), step: 0 })
    }

    fn call(&mut self, req: DemRequest) -> Result<DemReply, CouplerError> {
        let tx = self.tx.as_ref().ok_or_else(|| gone("dem", self.step))?;
        tx.send(req).map_err(|_| gone("dem", self.step))?;
        self.rx.recv().map_err(|_| gone("dem", self.step))?
    }
}

impl Drop for DemThread {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

impl DemBackend for DemThread {
    fn properties(&self) -> ParticleProperties {
        self.props.clone()
    }

    fn start(
        &mut self,
        grid: &GridDescription,
    ) -> Result<(ParticleKinematics, Occupancy), CouplerError> {
        match self.call(DemRequest::Start(grid.clone()))? {
            DemReply::Started(b) => Ok(*b),
            _ => Err(unexpected("dem", 0)),
        }
    }

    fn advance(
        &mut self,
        ctl: &StepControl,
        loads: &HydroLoads,
    ) -> Result<(ParticleKinematics, Occupancy, DemDiagnostics), CouplerError> {
        self.step = ctl.step;
        match self.call(DemRequest::Advance(Box::new((ctl.clone(), loads.clone()))))? {
            DemReply::Advanced(b) => Ok(*b),
            _ => Err(unexpected("dem", ctl.step)),
        }
    }

    fn save_state(&mut self) -> Result<Option<SideState>, CouplerError> {
        match self.call(DemRequest::SaveState)? {
            DemReply::State(b) => Ok(b.map(|b| *b)),
            _ => Err(unexpected("dem", self.step)),
        }
    }

    fn restore_state(&mut self, state: SideState) -> Result<(), CouplerError> {
        match self.call(DemRequest::RestoreState(Box::new(state)))? {
            DemReply::Restored => Ok(()),
            _ => Err(unexpected("dem", self.step)),
        }
    }

    /// Sends the lists back to the DEM thread, whose adapter copies each reply into them
    /// (a thread that has died just drops them).
    fn recycle(&mut self, occupancy: Occupancy) {
        if let Some(tx) = &self.tx {
            let _ = tx.send(DemRequest::Recycle(Box::new(occupancy)));
        }
    }
}
