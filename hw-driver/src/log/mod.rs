//! MCAP logs in Foxglove's schemas, written by a background thread, readable by Foxglove and by
//! `amber log info`, and (feature `live`) streamed at the same time to Foxglove over a WebSocket
//! ([`live`]).
//!
//! - [`McapLogger::create`] opens the file and starts the writer thread; [`LogHandle`]s
//!   (cheap clones, `Send + Sync`) log from any thread: [`LogHandle::log`] for the standard
//!   records of [`messages`] (`/state`, `/estimate`, `/plan`, `/torques`, `/contact_forces`,
//!   `/mpc_stats`, `/events`) and of the 3D view ([`scene`]: `/tf`, `/scene/robot`,
//!   `/scene/plan`, `/scene/contact_forces`), [`LogHandle::log_json`] for any serializable value
//!   on any topic (a channel added later; [`LogHandle::register_channel`] gives it a real schema).
//! - Channels: one schema per channel, from the record's [`foxglove::Encode`]: the SDK's
//!   protobuf messages (schema encoding `protobuf`, the SDK's file descriptor set; message
//!   encoding `protobuf`) where the SDK has one, else JSON (`jsonschema` / `json`).
//!   Messages: log time = publish time = the record's robot time stamp, in ns.
//! - Not blocking a 1 kHz loop: a call encodes the record (a few us) and hands it to a
//!   bounded queue ([`LoggerConfig::queue_capacity`]) with `try_send`; when the queue is full
//!   the message is dropped and counted ([`LogHandle::dropped`]). Only the first message of a
//!   new channel waits for room (its channel record must not be lost).
//! - Building and encoding nothing on the producer's thread: a [`RecordSource`] attached with
//!   [`LogHandle::attach_source`] is drained by the writer thread, which builds and encodes its
//!   records there ([`Feed`]: the producer hands plain fixed-size data over its own bounded
//!   queue; [`driver::DriverLog`] for the control loop, [`contacts::ContactLog`] for a
//!   simulator's contact forces).
//! - The writer encodes each message once: the same bytes go to the file and to the live
//!   view's channel (only while a client subscribes to it).
//! - Finishing: [`McapLogger::finish`] (or dropping the logger) drains the queue and writes the
//!   summary section (schemas, channels, statistics, chunk indexes, message indexes; what
//!   the mcap crate's `Writer::finish` writes) and the footer. For Ctrl-C, install
//!   [`signal::install_stop_handler`] and stop the run when its flag is set; the logger is
//!   then finished on the normal path. Chunks are also closed every
//!   [`LoggerConfig::flush_interval`] (default 1 s), so a process killed outright leaves at most
//!   that much unreadable at the end (see [`info`] for reading such a file).
//! - Chunks are not compressed (the crate is built without zstd / lz4; Foxglove reads
//!   uncompressed chunks).

pub mod contacts;
pub mod driver;
pub mod info;
#[cfg(feature = "live")]
pub mod live;
pub mod messages;
pub mod scene;
pub mod signal;

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TryRecvError, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Serialize;

pub use info::{inspect, inspect_file, ChannelInfo, LogInfo};
pub use messages::{
    ContactRecord, EstimateRecord, EventRecord, JsonRecord, LogRecord, MpcStatsRecord, PlanRecord, StateRecord,
    TorqueRecord,
};

/// Errors of the logs.
#[derive(Debug)]
pub enum LogError {
    /// A file operation failed.
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        error: std::io::Error,
    },
    /// The mcap crate failed (writing, or reading a damaged file).
    Mcap(String),
    /// A value could not be serialized to JSON.
    Json(String),
    /// A record could not be encoded (its topic and why).
    Encode(String),
    /// The live view's server could not start, or a channel could not be added to it.
    Live(String),
    /// The logger was finished (or its thread died); nothing more can be logged.
    Closed,
    /// A channel name or schema is unusable.
    InvalidChannel(String),
    /// The file does not begin with the MCAP magic bytes.
    NotMcap(PathBuf),
    /// The file cannot be read within the limits (not a regular file, too large).
    Limit(String),
}

impl fmt::Display for LogError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LogError::Io { path, error } => write!(f, "{}: {error}", path.display()),
            LogError::Mcap(s) => write!(f, "MCAP: {s}"),
            LogError::Json(s) => write!(f, "JSON: {s}"),
            LogError::Encode(s) => write!(f, "encoding {s}"),
            LogError::Live(s) => write!(f, "live view: {s}"),
            LogError::Closed => write!(f, "the log is finished"),
            LogError::InvalidChannel(s) => write!(f, "invalid channel: {s}"),
            LogError::NotMcap(path) => {
                write!(f, "{}: not an MCAP file (it does not begin with the MCAP magic)", path.display())
            }
            LogError::Limit(s) => write!(f, "{s}"),
        }
    }
}

impl std::error::Error for LogError {}

/// An error of the mcap crate with its cause (the OS error of a failed write: "No space left on
/// device", "File too large"), which its own message leaves out.
fn mcap_error(e: mcap::McapError) -> LogError {
    use std::error::Error as _;
    match e.source() {
        Some(cause) => LogError::Mcap(format!("{e}: {cause}")),
        None => LogError::Mcap(e.to_string()),
    }
}

/// Set-up of a [`McapLogger`].
#[derive(Clone, Debug, PartialEq)]
pub struct LoggerConfig {
    /// Messages the queue holds before new ones are dropped.
    pub queue_capacity: usize,
    /// Target (uncompressed) chunk size in bytes.
    pub chunk_size: u64,
    /// Close the current chunk at least this often (bounds what a crash loses).
    pub flush_interval: Option<Duration>,
}

impl Default for LoggerConfig {
    fn default() -> Self {
        LoggerConfig { queue_capacity: 16384, chunk_size: 1 << 20, flush_interval: Some(Duration::from_secs(1)) }
    }
}

/// Sleep of the writer thread between drains of the queue (the default queue of 16384 holds
/// 8 M messages/s of it).
pub const WRITER_POLL: Duration = Duration::from_millis(2);

/// Plain data that the writer thread turns into records: building and encoding them there
/// keeps the producer (the 1 kHz control thread) to a copy into a bounded queue.
pub trait RecordSource: Send {
    /// Build and write what is queued (called on the writer thread at every poll and once more
    /// when the log is finished).
    fn drain(&mut self, sink: &mut RecordSink<'_>);
}

/// A producer's bounded queue of plain entries `E` that the writer thread turns into records
/// (`write`, on the writer thread): the producer copies an entry into the queue and goes on (no
/// allocation, no encoding); a full queue drops the entry and counts it
/// ([`LogHandle::dropped`]).
pub struct Feed<E> {
    tx: SyncSender<E>,
    handle: LogHandle,
}

impl<E: Send + 'static> Feed<E> {
    /// A queue of `capacity` entries drained by `handle`'s writer through `write`.
    pub fn attach(
        handle: &LogHandle,
        capacity: usize,
        write: impl FnMut(E, &mut RecordSink<'_>) + Send + 'static,
    ) -> Result<Self, LogError> {
        let (tx, rx) = sync_channel(capacity);
        handle.attach_source(Box::new(FeedSource { rx, write }))?;
        Ok(Feed { tx, handle: handle.clone() })
    }

    /// Hand `entry` over without waiting; dropped and counted when the queue is full or the log
    /// finished. `true`: queued.
    pub fn send(&self, entry: E) -> bool {
        let queued = self.tx.try_send(entry).is_ok();
        if !queued {
            self.handle.count_dropped(1);
        }
        queued
    }

    /// Count an entry the producer dropped itself.
    pub fn count_dropped(&self) {
        self.handle.count_dropped(1);
    }

    /// Hand `entry` over, waiting while the queue is full (a lock-step run: waiting costs no robot
    /// time, and its log is complete however slow the writer); dropped and counted only when
    /// the log finished. `true`: queued.
    pub fn send_waiting(&self, entry: E) -> bool {
        let queued = self.tx.send(entry).is_ok();
        if !queued {
            self.handle.count_dropped(1);
        }
        queued
    }
}

struct FeedSource<E, W> {
    rx: Receiver<E>,
    write: W,
}

impl<E: Send, W: FnMut(E, &mut RecordSink<'_>) + Send> RecordSource for FeedSource<E, W> {
    fn drain(&mut self, sink: &mut RecordSink<'_>) {
        while let Ok(entry) = self.rx.try_recv() {
            (self.write)(entry, sink);
        }
    }
}

/// Where a [`RecordSource`] writes its records, on the writer thread.
pub struct RecordSink<'a> {
    w: &'a mut Writer,
}

impl RecordSink<'_> {
    /// Encode `record` and write it on its channel (registering the channel on first use).
    pub fn log<R: LogRecord>(&mut self, record: &R) {
        if let Err(err) = self.try_log(record) {
            self.w.note(err);
        }
    }

    fn try_log<R: LogRecord>(&mut self, record: &R) -> Result<(), LogError> {
        let id = {
            let mut map = self.w.shared.channels.lock().unwrap_or_else(|e| e.into_inner());
            match map.get(R::TOPIC) {
                Some(&id) => id,
                None => {
                    let id = u16::try_from(map.len() + 1)
                        .map_err(|_| LogError::InvalidChannel("too many channels".into()))?;
                    self.w.st.apply(Cmd::Channel { id, spec: ChannelSpec::of::<R>() })?;
                    map.insert(R::TOPIC.to_string(), id);
                    id
                }
            }
        };
        // Another thread registered the channel and its channel record is still queued.
        if !self.w.st.channels.contains_key(&id) {
            self.w.drain_queue();
        }
        // One buffer for every record the writer encodes.
        let mut buf = std::mem::take(&mut self.w.buf);
        buf.clear();
        let written = encode(record, &mut buf).and_then(|()| self.w.st.write(id, stamp_to_ns(record.stamp()), &buf));
        self.w.buf = buf;
        written
    }

    /// Count a record lost before it reached the writer (its source's queue was full).
    pub fn count_dropped(&mut self, n: u64) {
        self.w.shared.dropped.fetch_add(n, Ordering::Relaxed);
    }
}

/// Encode `record` into `buf` (appending).
fn encode<R: LogRecord>(record: &R, buf: &mut Vec<u8>) -> Result<(), LogError> {
    record.encode(buf).map_err(|e| LogError::Encode(format!("{}: {e}", R::TOPIC)))
}

/// A channel: its topic, schema and message encoding.
struct ChannelSpec {
    topic: String,
    schema: Option<foxglove::Schema>,
    message_encoding: String,
}

impl ChannelSpec {
    fn of<R: LogRecord>() -> Self {
        ChannelSpec { topic: R::TOPIC.into(), schema: R::get_schema(), message_encoding: R::get_message_encoding() }
    }

    fn json(topic: &str, schema_name: String, schema: Vec<u8>) -> Self {
        ChannelSpec {
            topic: topic.into(),
            schema: Some(foxglove::Schema::new(schema_name, "jsonschema", schema)),
            message_encoding: "json".into(),
        }
    }
}

enum Cmd {
    Channel { id: u16, spec: ChannelSpec },
    Message { id: u16, log_time: u64, data: Vec<u8> },
    Source(Box<dyn RecordSource>),
    Flush,
    Finish,
}

#[derive(Default)]
struct Shared {
    channels: Mutex<HashMap<String, u16>>,
    dropped: AtomicU64,
    queued: AtomicU64,
    closed: AtomicBool,
    /// The writer's first failure (a full disk, an I/O error), as soon as it happens.
    failure: std::sync::OnceLock<String>,
}

/// Per-channel outcome of a finished log.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelSummary {
    /// Topic.
    pub topic: String,
    /// Messages written.
    pub messages: u64,
}

/// What [`McapLogger::finish`] reports.
#[derive(Clone, Debug, PartialEq)]
pub struct LogSummary {
    /// The file.
    pub path: PathBuf,
    /// Messages written.
    pub messages: u64,
    /// Messages dropped because the queue was full (or logged after finishing).
    pub dropped: u64,
    /// Per channel.
    pub channels: Vec<ChannelSummary>,
    /// Bytes of encoded message data written.
    pub payload_bytes: u64,
    /// File size.
    pub file_bytes: u64,
    /// Wall time from creation to finish.
    pub wall: Duration,
}

/// Robot time (s) to MCAP time (ns); negative and non-finite times become 0.
pub fn stamp_to_ns(stamp: f64) -> u64 {
    if stamp.is_finite() && stamp > 0.0 {
        (stamp * 1e9).round().min(u64::MAX as f64) as u64
    } else {
        0
    }
}

/// A handle to log through (clone it into every thread that logs).
#[derive(Clone)]
pub struct LogHandle {
    tx: SyncSender<Cmd>,
    shared: Arc<Shared>,
}

impl LogHandle {
    fn channel_id(&self, topic: &str, spec: impl FnOnce() -> ChannelSpec) -> Result<u16, LogError> {
        let mut map = self.shared.channels.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(&id) = map.get(topic) {
            return Ok(id);
        }
        if topic.is_empty() {
            return Err(LogError::InvalidChannel("empty topic".into()));
        }
        let id = u16::try_from(map.len() + 1).map_err(|_| LogError::InvalidChannel("too many channels".into()))?;
        // Blocking send while holding the lock: the channel record is queued before any message
        // of the channel from any thread.
        self.tx.send(Cmd::Channel { id, spec: spec() }).map_err(|_| LogError::Closed)?;
        map.insert(topic.to_string(), id);
        Ok(id)
    }

    fn enqueue(&self, id: u16, stamp: f64, data: Vec<u8>) -> Result<bool, LogError> {
        if self.shared.closed.load(Ordering::Relaxed) {
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            return Err(LogError::Closed);
        }
        match self.tx.try_send(Cmd::Message { id, log_time: stamp_to_ns(stamp), data }) {
            Ok(()) => {
                self.shared.queued.fetch_add(1, Ordering::Relaxed);
                Ok(true)
            }
            Err(TrySendError::Full(_)) => {
                self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                Ok(false)
            }
            Err(TrySendError::Disconnected(_)) => {
                self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                Err(LogError::Closed)
            }
        }
    }

    /// Log a standard record on its channel (encoded on the calling thread). `Ok(false)`:
    /// dropped (queue full).
    pub fn log<R: LogRecord>(&self, record: &R) -> Result<bool, LogError> {
        let id = self.channel_id(R::TOPIC, ChannelSpec::of::<R>)?;
        let mut data = Vec::with_capacity(record.encoded_len().unwrap_or(256));
        encode(record, &mut data)?;
        self.enqueue(id, record.stamp(), data)
    }

    /// Log any serializable value on `topic` at robot time `stamp` (s). A topic not seen before
    /// gets a permissive schema (`{"type": "object"}`) unless registered first with
    /// [`LogHandle::register_channel`]. `Ok(false)`: dropped (queue full).
    pub fn log_json(&self, topic: &str, stamp: f64, value: &impl Serialize) -> Result<bool, LogError> {
        let id = self.channel_id(topic, || {
            ChannelSpec::json(
                topic,
                topic.trim_start_matches('/').to_string(),
                messages::generic_schema(topic).to_string().into_bytes(),
            )
        })?;
        let data = serde_json::to_vec(value).map_err(|e| LogError::Json(e.to_string()))?;
        self.enqueue(id, stamp, data)
    }

    /// Add a channel with its own JSON Schema (before its first message). Errors when the topic
    /// exists already or the schema is not JSON.
    pub fn register_channel(&self, topic: &str, schema_name: &str, schema: &serde_json::Value) -> Result<(), LogError> {
        if self.shared.channels.lock().unwrap_or_else(|e| e.into_inner()).contains_key(topic) {
            return Err(LogError::InvalidChannel(format!("{topic} exists already")));
        }
        self.channel_id(topic, || ChannelSpec::json(topic, schema_name.to_string(), schema.to_string().into_bytes()))
            .map(|_| ())
    }

    /// Have the writer thread drain `source` from now on (see [`RecordSource`]).
    pub fn attach_source(&self, source: Box<dyn RecordSource>) -> Result<(), LogError> {
        if self.shared.closed.load(Ordering::Relaxed) {
            return Err(LogError::Closed);
        }
        self.tx.send(Cmd::Source(source)).map_err(|_| LogError::Closed)
    }

    /// Count messages lost before they were queued (a [`RecordSource`]'s full queue).
    pub fn count_dropped(&self, n: u64) {
        self.shared.dropped.fetch_add(n, Ordering::Relaxed);
    }

    /// Close the current chunk (so far everything is readable even if the process dies).
    pub fn flush(&self) -> Result<(), LogError> {
        self.tx.send(Cmd::Flush).map_err(|_| LogError::Closed)
    }

    /// The writer thread's first failure (e.g. no space left on the device), as soon as it
    /// happened: the log is lost from there on, and a run should stop rather than go on
    /// unlogged to its end.
    pub fn failure(&self) -> Option<&str> {
        self.shared.failure.get().map(|s| s.as_str())
    }

    /// Messages dropped so far.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    /// Messages queued so far.
    pub fn queued(&self) -> u64 {
        self.shared.queued.load(Ordering::Relaxed)
    }
}

/// What the writer thread hands back: messages per channel, message bytes.
type WriterResult = Result<(Vec<ChannelSummary>, u64), LogError>;

/// Where the writer writes besides the file.
#[derive(Default)]
struct WriterTargets {
    #[cfg(feature = "live")]
    live: Option<Arc<foxglove::Context>>,
}

/// The logger: owns the writer thread. Finished on [`McapLogger::finish`] or on drop.
pub struct McapLogger {
    handle: LogHandle,
    path: PathBuf,
    thread: Option<JoinHandle<WriterResult>>,
    started: Instant,
}

/// One channel on the writer's side.
struct ChannelOut {
    /// The channel's id in the file (none without a file).
    mcap: u16,
    topic: String,
    messages: u64,
    /// The same channel in the live view.
    #[cfg(feature = "live")]
    live: Option<std::sync::Arc<foxglove::RawChannel>>,
}

struct WriterState {
    /// The file (none: live view only).
    writer: Option<mcap::Writer<BufWriter<File>>>,
    /// Our id -> the channel.
    channels: BTreeMap<u16, ChannelOut>,
    payload_bytes: u64,
    dirty: bool,
    /// The live view's context (its WebSocket server is a sink of it).
    #[cfg(feature = "live")]
    live: Option<Arc<foxglove::Context>>,
}

impl WriterState {
    fn apply(&mut self, cmd: Cmd) -> Result<(), LogError> {
        match cmd {
            Cmd::Channel { id, spec } => self.add_channel(id, spec)?,
            Cmd::Message { id, log_time, data } => self.write(id, log_time, &data)?,
            Cmd::Flush => self.flush()?,
            Cmd::Source(_) | Cmd::Finish => {}
        }
        Ok(())
    }

    fn add_channel(&mut self, id: u16, spec: ChannelSpec) -> Result<(), LogError> {
        let e = mcap_error;
        let mcap = match &mut self.writer {
            Some(w) => {
                let sid = match &spec.schema {
                    Some(s) => w.add_schema(&s.name, &s.encoding, &s.data).map_err(e)?,
                    None => 0,
                };
                w.add_channel(sid, &spec.topic, &spec.message_encoding, &BTreeMap::new()).map_err(e)?
            }
            None => 0,
        };
        #[cfg(feature = "live")]
        let live = match &self.live {
            Some(ctx) => Some(
                ctx.channel_builder(spec.topic.clone())
                    .message_encoding(spec.message_encoding.clone())
                    .schema(spec.schema.clone())
                    .build_raw()
                    .map_err(|err| LogError::Live(format!("{}: {err}", spec.topic)))?,
            ),
            None => None,
        };
        self.channels.insert(
            id,
            ChannelOut {
                mcap,
                topic: spec.topic,
                messages: 0,
                #[cfg(feature = "live")]
                live,
            },
        );
        Ok(())
    }

    /// Write one encoded message to the file and the live view.
    fn write(&mut self, id: u16, log_time: u64, data: &[u8]) -> Result<(), LogError> {
        let Some(ch) = self.channels.get_mut(&id) else {
            return Err(LogError::InvalidChannel(format!("message on unknown channel {id}")));
        };
        if let Some(w) = &mut self.writer {
            let header = mcap::records::MessageHeader {
                channel_id: ch.mcap,
                sequence: ch.messages as u32,
                log_time,
                publish_time: log_time,
            };
            w.write_to_known_channel(&header, data).map_err(mcap_error)?;
            self.dirty = true;
        }
        #[cfg(feature = "live")]
        if let Some(l) = &ch.live {
            // A no-op while no client subscribes to the channel.
            l.log_with_meta(data, foxglove::PartialMetadata { log_time: Some(log_time) });
        }
        ch.messages += 1;
        self.payload_bytes += data.len() as u64;
        Ok(())
    }

    fn flush(&mut self) -> Result<(), LogError> {
        if let (true, Some(w)) = (self.dirty, &mut self.writer) {
            w.flush().map_err(mcap_error)?;
            self.dirty = false;
        }
        Ok(())
    }
}

/// The writer thread: the file, the queue, the attached sources.
struct Writer {
    st: WriterState,
    /// The buffer records are encoded into.
    buf: Vec<u8>,
    rx: Receiver<Cmd>,
    shared: Arc<Shared>,
    /// Sources attached while the sources were being drained (moved to `sources` after).
    attached: Vec<Box<dyn RecordSource>>,
    first_error: Option<LogError>,
    finishing: bool,
}

impl Writer {
    fn note(&mut self, err: LogError) {
        let _ = self.shared.failure.set(err.to_string());
        self.first_error.get_or_insert(err);
    }

    /// Apply everything queued; a finish request (or every handle gone) sets `finishing`.
    fn drain_queue(&mut self) {
        loop {
            match self.rx.try_recv() {
                // What was queued before the finish request is still written.
                Ok(Cmd::Finish) => self.finishing = true,
                Err(TryRecvError::Disconnected) => {
                    self.finishing = true;
                    return;
                }
                Ok(Cmd::Source(s)) => self.attached.push(s),
                Ok(cmd) => {
                    if let Err(err) = self.st.apply(cmd) {
                        self.note(err);
                    }
                }
                Err(TryRecvError::Empty) => return,
            }
        }
    }
}

/// The writer polls: it drains the queue and the sources, then sleeps [`WRITER_POLL`]. So a
/// producer never has to wake a sleeping writer (no futex call on the logging path: measured
/// 20 us per cycle of four records with a blocking receive, a few us without).
fn writer_loop(
    st: WriterState,
    rx: Receiver<Cmd>,
    flush_interval: Option<Duration>,
    shared: Arc<Shared>,
) -> WriterResult {
    let mut w = Writer { st, rx, shared, buf: Vec::new(), attached: Vec::new(), first_error: None, finishing: false };
    let mut sources: Vec<Box<dyn RecordSource>> = Vec::new();
    let mut last_flush = Instant::now();
    loop {
        w.drain_queue();
        sources.append(&mut w.attached);
        for s in &mut sources {
            s.drain(&mut RecordSink { w: &mut w });
        }
        if w.finishing {
            break;
        }
        if flush_interval.is_some_and(|f| last_flush.elapsed() >= f) {
            if let Err(err) = w.st.flush() {
                w.note(err);
            }
            last_flush = Instant::now();
        }
        std::thread::sleep(WRITER_POLL);
    }
    // Whatever is still queued (from handles that logged before the finish request).
    w.drain_queue();
    sources.append(&mut w.attached);
    for s in &mut sources {
        s.drain(&mut RecordSink { w: &mut w });
    }
    let Writer { mut st, first_error, .. } = w;
    if let Some(writer) = &mut st.writer {
        writer.finish().map_err(mcap_error)?;
    }
    if let Some(err) = first_error {
        return Err(err);
    }
    let channels = st.channels.into_values().map(|c| ChannelSummary { topic: c.topic, messages: c.messages }).collect();
    Ok((channels, st.payload_bytes))
}

impl McapLogger {
    /// Create (truncate) `path` and start the writer thread, default configuration.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, LogError> {
        Self::with_config(path, LoggerConfig::default())
    }

    /// Create (truncate) `path` and start the writer thread.
    pub fn with_config(path: impl AsRef<Path>, cfg: LoggerConfig) -> Result<Self, LogError> {
        Self::start(Some(path.as_ref()), cfg, WriterTargets::default())
    }

    /// Log to `path` (when given) and stream every message to `server`'s clients.
    #[cfg(feature = "live")]
    pub fn with_live(path: Option<&Path>, cfg: LoggerConfig, server: &live::LiveServer) -> Result<Self, LogError> {
        Self::start(path, cfg, WriterTargets { live: Some(server.context().clone()) })
    }

    fn start(path: Option<&Path>, cfg: LoggerConfig, targets: WriterTargets) -> Result<Self, LogError> {
        if cfg.queue_capacity == 0 || cfg.chunk_size == 0 {
            return Err(LogError::InvalidChannel("queue_capacity and chunk_size must be > 0".into()));
        }
        let writer = match path {
            Some(path) => {
                let file = File::create(path).map_err(|error| LogError::Io { path: path.into(), error })?;
                let opts = mcap::WriteOptions::new()
                    .compression(None)
                    .chunk_size(Some(cfg.chunk_size))
                    .profile("")
                    .library(concat!("amber hw-driver ", env!("CARGO_PKG_VERSION"), " / mcap-rs + foxglove"));
                Some(opts.create(BufWriter::with_capacity(1 << 16, file)).map_err(mcap_error)?)
            }
            None => None,
        };
        let path = path.map(Path::to_path_buf).unwrap_or_default();
        let WriterTargets {
            #[cfg(feature = "live")]
            live,
        } = targets;
        let (tx, rx) = sync_channel(cfg.queue_capacity);
        let st = WriterState {
            writer,
            channels: BTreeMap::new(),
            payload_bytes: 0,
            dirty: false,
            #[cfg(feature = "live")]
            live,
        };
        let flush = cfg.flush_interval;
        let shared = Arc::new(Shared::default());
        let writer_shared = shared.clone();
        let thread = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || writer_loop(st, rx, flush, writer_shared))
            .map_err(|error| LogError::Io { path: path.clone(), error })?;
        Ok(McapLogger { handle: LogHandle { tx, shared }, path, thread: Some(thread), started: Instant::now() })
    }

    /// A handle to log through.
    pub fn handle(&self) -> LogHandle {
        self.handle.clone()
    }

    /// The file (empty when streaming to the live view only).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// [`LogHandle::log`] on the logger's own handle.
    pub fn log<R: LogRecord>(&self, record: &R) -> Result<bool, LogError> {
        self.handle.log(record)
    }

    /// [`LogHandle::log_json`] on the logger's own handle.
    pub fn log_json(&self, topic: &str, stamp: f64, value: &impl Serialize) -> Result<bool, LogError> {
        self.handle.log_json(topic, stamp, value)
    }

    /// Drain the queue, write the summary section and the footer, close the file. Later logging
    /// through any handle fails with [`LogError::Closed`] (and counts as dropped). A second call
    /// returns [`LogError::Closed`].
    pub fn finish(&mut self) -> Result<LogSummary, LogError> {
        let thread = self.thread.take().ok_or(LogError::Closed)?;
        self.handle.shared.closed.store(true, Ordering::Relaxed);
        // A blocking send: waits for room in a full queue, never drops the request.
        let _ = self.handle.tx.send(Cmd::Finish);
        let (channels, payload_bytes) =
            thread.join().map_err(|_| LogError::Mcap("the writer thread panicked".into()))??;
        let file_bytes = std::fs::metadata(&self.path).map(|m| m.len()).unwrap_or(0);
        Ok(LogSummary {
            path: self.path.clone(),
            messages: channels.iter().map(|c| c.messages).sum(),
            dropped: self.handle.dropped(),
            channels,
            payload_bytes,
            file_bytes,
            wall: self.started.elapsed(),
        })
    }
}

impl Drop for McapLogger {
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.finish();
        }
    }
}
