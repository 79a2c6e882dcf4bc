//! Linear reading of coupling logs, complete or cut off (a killed writer leaves no summary).
//!
//! The reader walks the file front to back with mcap's sans-io [`LinearReader`], taking whole
//! chunks and unpacking them itself, so it knows the byte offset of every top-level record.
//! A file that ends inside a record, or whose bytes stop making sense, is not an error: the
//! outcome says it is truncated, at which byte, and everything before that point is delivered.
//! Unchunked MCAP streams (the process-mode wire format) are read the same way.
//!
//! [`LinearReader`]: mcap::sans_io::LinearReader

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, ErrorKind, Read};
use std::path::Path;

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use serde::{Deserialize, Serialize};

use crate::CouplerError;
use crate::schema::{Channel, Message};

/// A schema record of the log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogSchema {
    /// MCAP schema id.
    pub id: u16,
    /// Schema name (e.g. `cosim.ParticleKinematics`).
    pub name: String,
    /// Schema encoding (ours: `jsonschema`).
    pub encoding: String,
    /// Schema text.
    pub data: Vec<u8>,
}

/// A channel record of the log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogChannel {
    /// MCAP channel id.
    pub id: u16,
    /// Topic (e.g. `/dem/kinematics`).
    pub topic: String,
    /// Id of its schema.
    pub schema_id: u16,
    /// Message encoding (ours: `json`).
    pub message_encoding: String,
    /// Channel metadata.
    pub metadata: BTreeMap<String, String>,
}

/// An attachment of the log (ours: the scene file).
#[derive(Debug, Clone, PartialEq)]
pub struct LogAttachment {
    /// Attachment name.
    pub name: String,
    /// Media type.
    pub media_type: String,
    /// Log time, ns.
    pub log_time_ns: u64,
    /// Content.
    pub data: Vec<u8>,
}

/// One thing found while reading a log, in file order.
#[derive(Debug)]
pub enum LogEvent<'a> {
    /// A schema record (first time its id is seen).
    Schema(&'a LogSchema),
    /// A channel record (first time its id is seen).
    Channel(&'a LogChannel),
    /// A message.
    Message {
        /// Its channel.
        channel: &'a LogChannel,
        /// Its sequence number.
        sequence: u32,
        /// Its log time, ns.
        log_time_ns: u64,
        /// Its payload (JSON for our channels).
        data: &'a [u8],
    },
    /// An attachment.
    Attachment(&'a LogAttachment),
    /// A metadata record.
    Metadata {
        /// Record name.
        name: &'a str,
        /// Its entries.
        entries: &'a BTreeMap<String, String>,
    },
}

/// Where and why a log stops early.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truncation {
    /// Bytes from the start of the file that were read completely (the end of the last whole
    /// record or chunk).
    pub valid_bytes: u64,
    /// Why reading stopped there.
    pub detail: String,
}

/// How reading a log went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReadOutcome {
    /// The log file.
    pub path: String,
    /// Size of the file, bytes.
    pub file_bytes: u64,
    /// The file ends with a footer and the closing magic (the writer finished).
    pub complete: bool,
    /// A summary section (indexes, statistics) was present.
    pub has_summary: bool,
    /// Set when the file stops early (a killed writer) or is damaged.
    pub truncation: Option<Truncation>,
    /// Messages delivered.
    pub messages: u64,
    /// Chunks read.
    pub chunks: u64,
}

/// Reads the log at `path` front to back, handing each schema, channel, message, attachment
/// and metadata record to `visit`. A truncated or damaged tail is reported in the outcome, not
/// as an error; errors are: the file cannot be opened, it is not an MCAP file, or `visit`
/// returned one.
pub fn read_log(
    path: &Path,
    mut visit: impl FnMut(LogEvent<'_>) -> Result<(), CouplerError>,
) -> Result<ReadOutcome, CouplerError> {
    let shown = path.display().to_string();
    let io_err = |offset: u64, e: std::io::Error| CouplerError::LogRead {
        path: shown.clone(),
        offset,
        detail: e.to_string(),
    };
    let file = File::open(path).map_err(|e| io_err(0, e))?;
    let file_bytes = file.metadata().map_err(|e| io_err(0, e))?.len();
    let mut source = BufReader::with_capacity(1 << 20, file);

    let mut head = [0u8; 8];
    let head_len = read_full(&mut source, &mut head).map_err(|e| io_err(0, e))?;
    if head[..head_len] != mcap::MAGIC[..head_len] {
        return Err(CouplerError::LogRead {
            path: shown,
            offset: 0,
            detail: "not an MCAP file (the first bytes are not the MCAP magic)".to_string(),
        });
    }
    let mut outcome = ReadOutcome {
        path: shown.clone(),
        file_bytes,
        complete: false,
        has_summary: false,
        truncation: None,
        messages: 0,
        chunks: 0,
    };
    if head_len < 8 {
        outcome.truncation = Some(Truncation {
            valid_bytes: 0,
            detail: format!("the file has only {head_len} bytes: the writer stopped at once"),
        });
        return Ok(outcome);
    }

    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_emit_chunks(true)
            .with_validate_chunk_crcs(true)
            // No record is longer than the file: a damaged length (a chunk header a killed
            // writer never patched claims u64::MAX) is refused instead of overflowing.
            .with_record_length_limit(usize::try_from(file_bytes).unwrap_or(usize::MAX)),
    );
    let mut state = State::default();
    let mut offset: u64 = 8;
    let mut in_summary = false;
    let mut saw_footer = false;
    loop {
        let event = match reader.next_event() {
            None => break,
            Some(Ok(e)) => e,
            Some(Err(e)) => {
                outcome.truncation = Some(cut(offset, file_bytes, &e));
                return Ok(outcome);
            }
        };
        match event {
            LinearReadEvent::ReadRequest(need) => {
                // The request is the length the record claims; a damaged length must not make us
                // allocate it. Feed at most 1 MiB at a time: the reader asks again for the rest.
                let need = need.clamp(1, 1 << 20);
                let n = loop {
                    match source.read(reader.insert(need)) {
                        Ok(n) => break n,
                        Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                        Err(e) => return Err(io_err(offset, e)),
                    }
                };
                reader.notify_read(n);
            }
            LinearReadEvent::Record { opcode, data } => {
                let record_end = offset + 9 + data.len() as u64;
                let record = match mcap::parse_record(opcode, data) {
                    Ok(r) => r,
                    Err(e) => {
                        outcome.truncation = Some(damaged(offset, &e));
                        return Ok(outcome);
                    }
                };
                match record {
                    Record::Chunk { header, data } => {
                        // Unpack first, deliver after: a damaged chunk delivers nothing.
                        let mut inner = Vec::new();
                        let unpacked =
                            mcap::read::ChunkReader::new(header, &data).and_then(|records| {
                                for r in records {
                                    inner.push(r?);
                                }
                                Ok(())
                            });
                        if let Err(e) = unpacked {
                            outcome.truncation = Some(damaged(offset, &e));
                            return Ok(outcome);
                        }
                        outcome.chunks += 1;
                        for r in inner {
                            state.take(r, false, &mut visit, &mut outcome)?;
                        }
                    }
                    Record::DataEnd(_) => in_summary = true,
                    Record::Footer(f) => {
                        saw_footer = true;
                        if f.summary_start != 0 {
                            outcome.has_summary = true;
                        }
                    }
                    Record::ChunkIndex(_)
                    | Record::Statistics(_)
                    | Record::AttachmentIndex(_)
                    | Record::MetadataIndex(_)
                    | Record::SummaryOffset(_) => outcome.has_summary = true,
                    other => state.take(other, in_summary, &mut visit, &mut outcome)?,
                }
                offset = record_end;
            }
        }
    }
    outcome.complete = saw_footer;
    if !saw_footer {
        outcome.truncation = Some(Truncation {
            valid_bytes: offset,
            detail: "the file ends without a footer".to_string(),
        });
    }
    Ok(outcome)
}

fn read_full(source: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match source.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

fn cut(valid_bytes: u64, file_bytes: u64, e: &mcap::McapError) -> Truncation {
    let detail = if matches!(e, mcap::McapError::UnexpectedEof) {
        if valid_bytes == file_bytes {
            "the file ends after a whole record but without the summary and footer (the \
             writer was stopped before it finished)"
                .to_string()
        } else {
            format!(
                "the file ends inside a record: {} bytes after byte {valid_bytes} are an \
                 incomplete record (the writer was stopped while writing)",
                file_bytes - valid_bytes
            )
        }
    } else {
        format!("unreadable record after byte {valid_bytes}: {e}")
    };
    Truncation { valid_bytes, detail }
}

fn damaged(offset: u64, e: &mcap::McapError) -> Truncation {
    Truncation { valid_bytes: offset, detail: format!("damaged record at byte {offset}: {e}") }
}

/// Schemas and channels seen so far.
#[derive(Default)]
struct State {
    schemas: BTreeMap<u16, LogSchema>,
    channels: BTreeMap<u16, LogChannel>,
}

impl State {
    fn take(
        &mut self,
        record: Record<'_>,
        in_summary: bool,
        visit: &mut impl FnMut(LogEvent<'_>) -> Result<(), CouplerError>,
        outcome: &mut ReadOutcome,
    ) -> Result<(), CouplerError> {
        match record {
            Record::Schema { header, data } => {
                if in_summary {
                    outcome.has_summary = true;
                }
                if !self.schemas.contains_key(&header.id) {
                    let s = LogSchema {
                        id: header.id,
                        name: header.name,
                        encoding: header.encoding,
                        data: data.into_owned(),
                    };
                    visit(LogEvent::Schema(&s))?;
                    self.schemas.insert(s.id, s);
                }
            }
            Record::Channel(c) => {
                if in_summary {
                    outcome.has_summary = true;
                }
                if !self.channels.contains_key(&c.id) {
                    let c = LogChannel {
                        id: c.id,
                        topic: c.topic,
                        schema_id: c.schema_id,
                        message_encoding: c.message_encoding,
                        metadata: c.metadata,
                    };
                    visit(LogEvent::Channel(&c))?;
                    self.channels.insert(c.id, c);
                }
            }
            Record::Message { header, data } => {
                let Some(channel) = self.channels.get(&header.channel_id) else {
                    return Err(CouplerError::LogRead {
                        path: outcome.path.clone(),
                        offset: 0,
                        detail: format!(
                            "message {} names channel {} before any channel record defines it",
                            header.sequence, header.channel_id
                        ),
                    });
                };
                outcome.messages += 1;
                visit(LogEvent::Message {
                    channel,
                    sequence: header.sequence,
                    log_time_ns: header.log_time,
                    data: &data,
                })?;
            }
            Record::Attachment { header, data, .. } => {
                let a = LogAttachment {
                    name: header.name,
                    media_type: header.media_type,
                    log_time_ns: header.log_time,
                    data: data.into_owned(),
                };
                visit(LogEvent::Attachment(&a))?;
            }
            Record::Metadata(m) => {
                visit(LogEvent::Metadata { name: &m.name, entries: &m.metadata })?;
            }
            _ => {}
        }
        Ok(())
    }
}

/// A decoded message of a known channel.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedMessage {
    /// Its channel.
    pub channel: Channel,
    /// Its log time, ns.
    pub log_time_ns: u64,
    /// The message.
    pub message: Message,
}

/// Decodes every message of our channels (others are skipped) in file order and hands each to
/// `f`, without holding the log in memory (for replay of long runs). A message that does not
/// decode is an error naming the message, the field and the sequence number.
pub fn for_each_message(
    path: &Path,
    mut f: impl FnMut(DecodedMessage) -> Result<(), CouplerError>,
) -> Result<ReadOutcome, CouplerError> {
    read_log(path, |event| {
        if let LogEvent::Message { channel, sequence, log_time_ns, data } = event
            && let Some(c) = Channel::from_topic(&channel.topic)
        {
            let message = Message::decode_json(c, data).map_err(|e| match e {
                CouplerError::Decode { message, field, detail } => CouplerError::Decode {
                    message,
                    field,
                    detail: format!("{detail} (message sequence {sequence} on {})", channel.topic),
                },
                other => other,
            })?;
            f(DecodedMessage { channel: c, log_time_ns, message })?;
        }
        Ok(())
    })
}

/// Reads and decodes every message of our channels (others are skipped), in file order.
/// A message that does not decode is an error naming the message, the field and the sequence.
pub fn read_messages(path: &Path) -> Result<(Vec<DecodedMessage>, ReadOutcome), CouplerError> {
    let mut out = Vec::new();
    let outcome = for_each_message(path, |m| {
        out.push(m);
        Ok(())
    })?;
    Ok((out, outcome))
}

/// Refuses a log whose run metadata names a message schema this build cannot decode (before
/// its messages fail one by one with an unknown field).
pub fn check_log_schema(
    path: &Path,
    metadata: &BTreeMap<String, String>,
) -> Result<(), CouplerError> {
    let Some(theirs) = metadata.get("schema_version") else { return Ok(()) };
    if crate::schema::check_compatible(crate::schema::Side::Coupler, theirs).is_ok() {
        return Ok(());
    }
    Err(CouplerError::InvalidInput {
        what: format!("log {}", path.display()),
        detail: format!(
            "it was written with message schema {theirs}, and this build reads schema {} (0.2 \
             changed the occupancy lists to runs of cells); record it again with this build, or \
             read it with the cosim that wrote it",
            crate::schema::SCHEMA_VERSION
        ),
    })
}
