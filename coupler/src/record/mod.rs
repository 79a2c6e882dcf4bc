//! MCAP recording of the coupling messages: writer, recorder thread, policies, reader.
//!
//! - [`LogWriter`]: the MCAP file (schema encoding `jsonschema`, message encoding `json`, zstd
//!   chunks flushed by size, step count and wall time; the scene attached; run metadata).
//! - [`Recorder`]: a thread that encodes and writes what the coupling threads send it, under a
//!   [`RecordPolicy`] (all, exchange only, every N steps, flight recorder of the last K steps).
//! - [`read_log`]: a linear reader that also reads logs without a summary section and logs cut
//!   off by a killed writer, and says where the cut is.
//! - [`StreamWriter`] / [`StreamReader`]: the same messages as an unchunked MCAP stream over a
//!   pipe (the process-mode wire format; the captured traffic is itself a log).

#[cfg(target_os = "linux")]
mod direct;
pub mod policy;
pub mod reader;
pub mod recorder;
pub mod stream;
pub mod writer;

pub use policy::{FlightRing, RecordPolicy};
pub use reader::{
    DecodedMessage, LogAttachment, LogChannel, LogEvent, LogSchema, ReadOutcome, Truncation,
    check_log_schema, for_each_message, read_log, read_messages,
};
pub use recorder::{
    BusyGuard, Record, Recorder, RecorderOptions, RecorderReport, RecorderSender, busy_stage,
};
pub use stream::{StreamMessage, StreamReader, StreamWriter};
pub use writer::{LogCompression, LogHeader, LogOptions, LogWriter, WriterStats};
