//! Schema messages as an unchunked MCAP stream over any byte pipe (process-mode wire format).
//!
//! [`StreamWriter`] writes the MCAP magic and header, then one schema, channel and message
//! record at a time, flushing after every message so the peer sees it at once; [`finish`]
//! closes the stream with a summary and footer, so the captured traffic is itself a valid log
//! (`read_log` and `inspect` read it). [`StreamReader`] pulls messages one by one from any
//! `Read` (a child's stdout, a socket): a stream that ends before its footer, or bytes that are
//! not MCAP, are errors naming the stream and the byte offset.
//!
//! [`finish`]: StreamWriter::finish

use std::collections::BTreeMap;
use std::io::{ErrorKind, Read, Seek, SeekFrom, Write};

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::writer::PROFILE;
use crate::CouplerError;
use crate::schema::foxglove::seconds_to_ns;
use crate::schema::{Channel, MESSAGE_ENCODING, Message, SCHEMA_ENCODING, SCHEMA_VERSION};

/// Largest record a stream reader accepts, bytes (a damaged length must not be allocated).
pub const MAX_STREAM_RECORD_BYTES: usize = 1 << 30;

/// A `Write` that reports its position to mcap and refuses real seeks.
struct NoSeek<W> {
    inner: W,
    position: u64,
}

impl<W: Write> Write for NoSeek<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.position += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl<W> Seek for NoSeek<W> {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        match pos {
            SeekFrom::Current(0) => Ok(self.position),
            _ => Err(std::io::Error::new(ErrorKind::Unsupported, "a stream cannot seek")),
        }
    }
}

/// Writes schema messages to a byte stream as unchunked MCAP.
pub struct StreamWriter<W: Write> {
    name: String,
    mcap: Option<mcap::Writer<NoSeek<W>>>,
    channel_ids: [Option<u16>; Channel::ALL.len()],
    sequence: u32,
    scratch: Vec<u8>,
}

impl<W: Write> StreamWriter<W> {
    /// Starts a stream on `sink`; `name` (e.g. "dem worker stdin") appears in errors.
    pub fn new(sink: W, name: &str) -> Result<Self, CouplerError> {
        let err = |e: mcap::McapError| CouplerError::Record {
            path: name.to_string(),
            detail: format!("cannot start the stream: {e}"),
        };
        let mut mcap = mcap::WriteOptions::new()
            .use_chunks(false)
            .disable_seeking(true)
            .emit_message_indexes(false)
            .emit_chunk_indexes(false)
            .profile(PROFILE)
            .library(format!("cosim {} schema {SCHEMA_VERSION}", env!("CARGO_PKG_VERSION")))
            .create(NoSeek { inner: sink, position: 0 })
            .map_err(err)?;
        mcap.flush().map_err(err)?;
        Ok(Self {
            name: name.to_string(),
            mcap: Some(mcap),
            channel_ids: [None; Channel::ALL.len()],
            sequence: 0,
            scratch: Vec::new(),
        })
    }

    fn err(&self, what: &str, e: impl std::fmt::Display) -> CouplerError {
        CouplerError::Record { path: self.name.clone(), detail: format!("{what}: {e}") }
    }

    /// Sends one message (log time: simulated time `t_s`) and flushes the sink.
    pub fn send(&mut self, t_s: f64, message: &Message) -> Result<(), CouplerError> {
        let channel = message.channel();
        let i = Channel::ALL.iter().position(|&c| c == channel).unwrap_or(0);
        let mut buf = std::mem::take(&mut self.scratch);
        buf.clear();
        let r = message.encode_json(&mut buf).and_then(|()| self.send_encoded(i, t_s, &buf));
        self.scratch = buf;
        r
    }

    fn send_encoded(&mut self, i: usize, t_s: f64, json: &[u8]) -> Result<(), CouplerError> {
        let channel = Channel::ALL[i];
        let name = &self.name;
        let err = |what: String, e: mcap::McapError| CouplerError::Record {
            path: name.clone(),
            detail: format!("{what}: {e}"),
        };
        let Some(m) = self.mcap.as_mut() else {
            return Err(CouplerError::Record {
                path: name.clone(),
                detail: "the stream is already finished".to_string(),
            });
        };
        let id = match self.channel_ids[i] {
            Some(id) => id,
            None => {
                let schema = channel.json_schema_bytes();
                let id = m
                    .add_schema(channel.schema_name(), SCHEMA_ENCODING, &schema)
                    .and_then(|sid| {
                        m.add_channel(sid, channel.topic(), MESSAGE_ENCODING, &BTreeMap::new())
                    })
                    .map_err(|e| err(format!("cannot add channel {channel}"), e))?;
                self.channel_ids[i] = Some(id);
                id
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: self.sequence,
            log_time: seconds_to_ns(t_s),
            publish_time: seconds_to_ns(t_s),
        };
        self.sequence = self.sequence.wrapping_add(1);
        m.write_to_known_channel(&header, json)
            .and_then(|()| m.flush())
            .map_err(|e| err(format!("cannot send a message on {channel}"), e))
    }

    /// Ends the stream with a summary and footer and hands back the sink.
    pub fn finish(mut self) -> Result<W, CouplerError> {
        let Some(mut m) = self.mcap.take() else {
            return Err(self.err("finish", "the stream is already finished"));
        };
        m.finish().map_err(|e| self.err("cannot end the stream", e))?;
        let mut sink = m.into_inner();
        sink.flush().map_err(|e| self.err("cannot flush the stream", e))?;
        Ok(sink.inner)
    }
}

/// One message read from a stream.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamMessage {
    /// Its channel.
    pub channel: Channel,
    /// Its log time, ns.
    pub log_time_ns: u64,
    /// The message.
    pub message: Message,
}

/// Reads schema messages, one at a time, from an MCAP byte stream.
pub struct StreamReader<R: Read> {
    name: String,
    source: R,
    reader: LinearReader,
    channels: BTreeMap<u16, Option<Channel>>,
    bytes_read: u64,
    done: bool,
}

impl<R: Read> StreamReader<R> {
    /// Reads from `source`; `name` (e.g. "dem worker stdout") appears in errors.
    pub fn new(source: R, name: &str) -> Self {
        Self {
            name: name.to_string(),
            source,
            reader: LinearReader::new_with_options(
                LinearReaderOptions::default().with_record_length_limit(MAX_STREAM_RECORD_BYTES),
            ),
            channels: BTreeMap::new(),
            bytes_read: 0,
            done: false,
        }
    }

    /// Bytes consumed so far.
    pub fn bytes_read(&self) -> u64 {
        self.bytes_read
    }

    fn err(&self, detail: String) -> CouplerError {
        CouplerError::LogRead { path: self.name.clone(), offset: self.bytes_read, detail }
    }

    /// The next message; `Ok(None)` once the stream has ended cleanly (footer and magic).
    /// Blocks until a whole message has arrived.
    pub fn next_message(&mut self) -> Result<Option<StreamMessage>, CouplerError> {
        if self.done {
            return Ok(None);
        }
        loop {
            let event = match self.reader.next_event() {
                None => {
                    self.done = true;
                    return Ok(None);
                }
                Some(Ok(e)) => e,
                Some(Err(e)) => {
                    self.done = true;
                    let detail = match e {
                        mcap::McapError::UnexpectedEof => {
                            "the stream ended before its footer (the peer closed it or died)"
                                .to_string()
                        }
                        mcap::McapError::BadMagic => {
                            "not an MCAP stream (the first bytes are not the MCAP magic)"
                                .to_string()
                        }
                        other => format!("unreadable record: {other}"),
                    };
                    return Err(self.err(detail));
                }
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let need = need.clamp(1, 1 << 20);
                    let n = loop {
                        match self.source.read(self.reader.insert(need)) {
                            Ok(n) => break n,
                            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                            Err(e) => {
                                self.done = true;
                                let detail = format!("cannot read the stream: {e}");
                                return Err(self.err(detail));
                            }
                        }
                    };
                    self.bytes_read += n as u64;
                    self.reader.notify_read(n);
                }
                LinearReadEvent::Record { opcode, data } => {
                    let record = match mcap::parse_record(opcode, data) {
                        Ok(r) => r,
                        Err(e) => {
                            self.done = true;
                            let detail = format!("unreadable record: {e}");
                            return Err(self.err(detail));
                        }
                    };
                    match record {
                        Record::Channel(c) => {
                            self.channels.insert(c.id, Channel::from_topic(&c.topic));
                        }
                        Record::Message { header, data } => {
                            let channel = match self.channels.get(&header.channel_id) {
                                Some(Some(c)) => *c,
                                Some(None) => continue,
                                None => {
                                    self.done = true;
                                    let detail = format!(
                                        "message {} on channel {} that was never announced",
                                        header.sequence, header.channel_id
                                    );
                                    return Err(self.err(detail));
                                }
                            };
                            let message = Message::decode_json(channel, &data)?;
                            return Ok(Some(StreamMessage {
                                channel,
                                log_time_ns: header.log_time,
                                message,
                            }));
                        }
                        _ => {}
                    }
                }
            }
        }
    }
}
