//! Recording policies (what is written) and the flight recorder's ring of the last K steps.

use std::collections::VecDeque;
use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::CouplerError;
use crate::schema::{Channel, ChannelKind};

/// What the recorder writes. In a scene: `record = "all"`, `"exchange"`, `"off"`,
/// `{ every = 10 }` or `{ flight = 50 }`; on the command line: `all`, `exchange`, `off`,
/// `every:10`, `flight:50`.
///
/// Step control, handshakes and faults are written under every policy except `off`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RecordPolicy {
    /// Nothing but the header (metadata and scene).
    Off,
    /// Every message of every step: exchange, diagnostics and (decimated) viz.
    All,
    /// The exchange messages (kinematics, occupancy, loads) of every step: what replay needs.
    /// No diagnostics, no viz. The default.
    #[default]
    Exchange,
    /// Every message, but only of the steps that are multiples of N (N ≥ 1).
    Every(u64),
    /// Flight recorder: every message of the last K steps (K ≥ 1) is kept in memory and written
    /// when a fault arrives and when the run ends.
    Flight(usize),
}

impl RecordPolicy {
    /// Whether a message on `channel` belonging to `step` is recorded (for the flight recorder:
    /// kept in its ring).
    pub fn admits(&self, channel: Channel, step: u64) -> bool {
        let always = matches!(channel.kind(), ChannelKind::Control | ChannelKind::Fault);
        match *self {
            RecordPolicy::Off => false,
            RecordPolicy::All | RecordPolicy::Flight(_) => true,
            RecordPolicy::Exchange => always || channel.kind() == ChannelKind::Exchange,
            RecordPolicy::Every(n) => {
                channel == Channel::Fault
                    || channel == Channel::Hello
                    || step.is_multiple_of(n.max(1))
            }
        }
    }

    /// Checks the parameters (N, K ≥ 1).
    pub fn validate(&self) -> Result<(), CouplerError> {
        match *self {
            RecordPolicy::Every(0) => Err(CouplerError::InvalidInput {
                what: "recording policy 'every'".to_string(),
                detail: "N must be at least 1 (every:1 records every step)".to_string(),
            }),
            RecordPolicy::Flight(0) => Err(CouplerError::InvalidInput {
                what: "recording policy 'flight'".to_string(),
                detail: "K must be at least 1 step to keep".to_string(),
            }),
            _ => Ok(()),
        }
    }
}

impl fmt::Display for RecordPolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RecordPolicy::Off => f.write_str("off"),
            RecordPolicy::All => f.write_str("all"),
            RecordPolicy::Exchange => f.write_str("exchange"),
            RecordPolicy::Every(n) => write!(f, "every:{n}"),
            RecordPolicy::Flight(k) => write!(f, "flight:{k}"),
        }
    }
}

impl FromStr for RecordPolicy {
    type Err = CouplerError;
    fn from_str(s: &str) -> Result<Self, CouplerError> {
        let bad = |detail: String| CouplerError::InvalidInput {
            what: format!("recording policy '{s}'"),
            detail,
        };
        let usage = "use one of: all, exchange, off, every:N, flight:K";
        let p = match s.trim().split_once(':') {
            None => match s.trim() {
                "all" => RecordPolicy::All,
                "exchange" => RecordPolicy::Exchange,
                "off" => RecordPolicy::Off,
                _ => return Err(bad(usage.to_string())),
            },
            Some((name, n)) => {
                let n: u64 = n
                    .trim()
                    .parse()
                    .map_err(|_| bad(format!("'{n}' is not a whole number; {usage}")))?;
                match name.trim() {
                    "every" => RecordPolicy::Every(n),
                    "flight" => RecordPolicy::Flight(n as usize),
                    _ => return Err(bad(usage.to_string())),
                }
            }
        };
        p.validate().map_err(|e| match e {
            CouplerError::InvalidInput { detail, .. } => bad(detail),
            other => other,
        })?;
        Ok(p)
    }
}

/// One encoded message held by the flight recorder.
#[derive(Debug, Clone)]
pub struct HeldMessage {
    /// Its channel.
    pub channel: Channel,
    /// Its coupling step.
    pub step: u64,
    /// Its log time, ns.
    pub log_time_ns: u64,
    /// Its JSON encoding.
    pub json: Vec<u8>,
}

/// The flight recorder's memory: encoded messages of the last `steps` coupling steps.
///
/// Buffers of evicted messages are reused, so a run in steady state does not allocate here.
#[derive(Debug)]
pub struct FlightRing {
    steps: usize,
    held: VecDeque<HeldMessage>,
    spare: Vec<Vec<u8>>,
    bytes: usize,
    evicted: u64,
}

impl FlightRing {
    /// A ring keeping the last `steps` steps (at least 1).
    pub fn new(steps: usize) -> Self {
        Self { steps: steps.max(1), held: VecDeque::new(), spare: Vec::new(), bytes: 0, evicted: 0 }
    }

    /// Adds a message; `encode` writes its JSON into the (cleared) buffer it is given. Drops
    /// the messages of steps older than the last `steps` steps.
    pub fn push(
        &mut self,
        channel: Channel,
        step: u64,
        log_time_ns: u64,
        encode: impl FnOnce(&mut Vec<u8>) -> Result<(), CouplerError>,
    ) -> Result<(), CouplerError> {
        let newest = self.held.back().map_or(step, |m| m.step.max(step));
        while let Some(front) = self.held.front() {
            if front.step.saturating_add(self.steps as u64) <= newest {
                if let Some(old) = self.held.pop_front() {
                    self.bytes -= old.json.len();
                    self.evicted += 1;
                    self.spare.push(old.json);
                }
            } else {
                break;
            }
        }
        let mut json = self.spare.pop().unwrap_or_default();
        json.clear();
        encode(&mut json)?;
        self.bytes += json.len();
        self.held.push_back(HeldMessage { channel, step, log_time_ns, json });
        Ok(())
    }

    /// Hands every held message to `write`, oldest first, and empties the ring.
    pub fn drain(
        &mut self,
        mut write: impl FnMut(&HeldMessage) -> Result<(), CouplerError>,
    ) -> Result<(), CouplerError> {
        while let Some(m) = self.held.pop_front() {
            self.bytes -= m.json.len();
            let r = write(&m);
            self.spare.push(m.json);
            r?;
        }
        Ok(())
    }

    /// Number of messages held.
    pub fn len(&self) -> usize {
        self.held.len()
    }

    /// Whether nothing is held.
    pub fn is_empty(&self) -> bool {
        self.held.is_empty()
    }

    /// Bytes of JSON held.
    pub fn bytes(&self) -> usize {
        self.bytes
    }

    /// Messages dropped because their step fell out of the window.
    pub fn evicted(&self) -> u64 {
        self.evicted
    }

    /// The distinct steps held, oldest first.
    pub fn steps_held(&self) -> Vec<u64> {
        let mut v: Vec<u64> = self.held.iter().map(|m| m.step).collect();
        v.dedup();
        v
    }
}
