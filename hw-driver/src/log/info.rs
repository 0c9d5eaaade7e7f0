//! Reading a log back: channels, message counts, duration and rates (`amber log info`).
//!
//! From the summary section when the file has one (its statistics record and channel
//! records); otherwise (a file whose writer was killed, or truncated) by scanning the data
//! section up to the first damaged record, reporting what was readable and why it stopped.
//! Never panics on any input.
//!
//! Every chunk's CRC (the CRC-32 of its records that MCAP stores in the chunk header) is
//! checked, whatever the summary says: a chunk that fails it makes the file incomplete, and
//! [`LogInfo::damaged_chunks`] says which.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use mcap::read::Options;

use super::LogError;

/// One channel.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelInfo {
    /// Channel id in the file.
    pub id: u16,
    /// Topic.
    pub topic: String,
    /// Schema name ("" without a schema).
    pub schema: String,
    /// Schema encoding (e.g. "jsonschema").
    pub schema_encoding: String,
    /// Message encoding (e.g. "json").
    pub message_encoding: String,
    /// Messages on the channel.
    pub messages: u64,
    /// Log time of the channel's first and last message (ns), when known (from the message
    /// indexes of a complete file, or from a scan).
    pub span_ns: Option<(u64, u64)>,
    /// Messages per second: `(messages - 1) / (last - first)` over the channel's own span when
    /// known, else `messages / duration` of the whole log; 0 when neither is positive.
    pub rate: f64,
}

/// What a log holds.
#[derive(Clone, Debug, PartialEq)]
pub struct LogInfo {
    /// File size (bytes).
    pub file_bytes: u64,
    /// True when the numbers come from the summary section; false: from a scan.
    pub from_summary: bool,
    /// Why the file is incomplete (no summary, truncated, damaged), if it is.
    pub problem: Option<String>,
    /// Channels by id.
    pub channels: Vec<ChannelInfo>,
    /// All messages.
    pub messages: u64,
    /// Earliest log time (ns).
    pub start_ns: u64,
    /// Latest log time (ns).
    pub end_ns: u64,
    /// Chunks (from the summary; 0 after a scan).
    pub chunks: u32,
    /// Chunks whose CRC was checked and matched.
    pub chunks_verified: u32,
    /// Chunks that failed their CRC (or could not be read): which, and why.
    pub damaged_chunks: Vec<String>,
}

impl LogInfo {
    /// `end - start` (s).
    pub fn duration(&self) -> f64 {
        self.end_ns.saturating_sub(self.start_ns) as f64 * 1e-9
    }

    /// The channel of a topic.
    pub fn channel(&self, topic: &str) -> Option<&ChannelInfo> {
        self.channels.iter().find(|c| c.topic == topic)
    }
}

fn rate(n: u64, duration: f64) -> f64 {
    if duration > 0.0 {
        n as f64 / duration
    } else {
        0.0
    }
}

fn channel_info(c: &mcap::Channel<'_>, messages: u64) -> ChannelInfo {
    let (schema, schema_encoding) = match &c.schema {
        Some(s) => (s.name.clone(), s.encoding.clone()),
        None => (String::new(), String::new()),
    };
    ChannelInfo {
        id: c.id,
        topic: c.topic.clone(),
        schema,
        schema_encoding,
        message_encoding: c.message_encoding.clone(),
        messages,
        span_ns: None,
        rate: 0.0,
    }
}

fn finish_rates(info: &mut LogInfo) {
    let d = info.duration();
    for c in &mut info.channels {
        c.rate = match c.span_ns {
            Some((a, b)) if b > a && c.messages >= 2 => (c.messages - 1) as f64 / ((b - a) as f64 * 1e-9),
            _ => rate(c.messages, d),
        };
    }
}

fn widen(span: &mut Option<(u64, u64)>, t: u64) {
    *span = Some(match *span {
        None => (t, t),
        Some((a, b)) => (a.min(t), b.max(t)),
    });
}

/// Per-channel first / last log times from the chunks' message indexes; `None` if any is
/// missing or unreadable.
fn spans_from_indexes(bytes: &[u8], s: &mcap::Summary) -> Option<BTreeMap<u16, (u64, u64)>> {
    let mut spans: BTreeMap<u16, Option<(u64, u64)>> = BTreeMap::new();
    for ci in &s.chunk_indexes {
        let idx = s.read_message_indexes(bytes, ci).ok()?;
        for (channel, entries) in idx {
            let span = spans.entry(channel.id).or_default();
            for e in entries {
                widen(span, e.log_time);
            }
        }
    }
    Some(spans.into_iter().filter_map(|(k, v)| v.map(|v| (k, v))).collect())
}

fn from_summary(bytes: &[u8], s: &mcap::Summary) -> Option<LogInfo> {
    let stats = s.stats.as_ref()?;
    let mut channels: Vec<ChannelInfo> = s
        .channels
        .values()
        .map(|c| channel_info(c, stats.channel_message_counts.get(&c.id).copied().unwrap_or(0)))
        .collect();
    channels.sort_by_key(|c| c.id);
    if let Some(spans) = guarded(|| spans_from_indexes(bytes, s)).ok().flatten() {
        for c in &mut channels {
            c.span_ns = spans.get(&c.id).copied();
        }
    }
    let mut info = LogInfo {
        file_bytes: bytes.len() as u64,
        from_summary: true,
        problem: None,
        channels,
        messages: stats.message_count,
        start_ns: stats.message_start_time,
        end_ns: stats.message_end_time,
        chunks: stats.chunk_count,
        chunks_verified: 0,
        damaged_chunks: Vec::new(),
    };
    finish_rates(&mut info);
    Some(info)
}

fn scan(bytes: &[u8], why: String) -> LogInfo {
    let mut info = LogInfo {
        file_bytes: bytes.len() as u64,
        from_summary: false,
        problem: Some(why),
        channels: Vec::new(),
        messages: 0,
        start_ns: 0,
        end_ns: 0,
        chunks: 0,
        chunks_verified: 0,
        damaged_chunks: Vec::new(),
    };
    let stream = match mcap::MessageStream::new_with_options(bytes, Options::IgnoreEndMagic.into()) {
        Ok(s) => s,
        Err(e) => {
            info.problem = Some(format!("not an MCAP file: {e}"));
            return info;
        }
    };
    let mut by_id: BTreeMap<u16, ChannelInfo> = BTreeMap::new();
    let (mut start, mut end) = (u64::MAX, 0u64);
    let mut damage: Option<String> = None;
    // The mcap crate (0.26) can panic on a corrupted record length (an unchecked subtraction
    // in its chunk reader); what was read before it stays counted.
    let read = guarded(|| {
        for m in stream {
            match m {
                Ok(m) => {
                    info.messages += 1;
                    start = start.min(m.log_time);
                    end = end.max(m.log_time);
                    let c = by_id.entry(m.channel.id).or_insert_with(|| channel_info(&m.channel, 0));
                    c.messages += 1;
                    widen(&mut c.span_ns, m.log_time);
                }
                Err(e) => {
                    damage = Some(e.to_string());
                    break;
                }
            }
        }
    });
    if let Err(panic) = read {
        damage = Some(format!("the MCAP reader failed on a corrupted record: {panic}"));
    }
    if let Some(e) = damage {
        let prev = info.problem.take().unwrap_or_default();
        info.problem = Some(format!("{prev}; the data section is damaged or truncated ({e})"));
    }
    if info.messages > 0 {
        info.start_ns = start;
        info.end_ns = end;
    }
    info.channels = by_id.into_values().collect();
    finish_rates(&mut info);
    info
}

/// Runs `f`, turning a panic inside the mcap crate into an error message (see `scan`).
fn guarded<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).map_err(|payload| {
        payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".into())
    })
}

/// Check the CRC of every chunk (uncompressed chunks: the CRC covers the chunk's data as
/// stored; a CRC of 0 means the writer did not compute one). Returns (verified, damaged).
fn verify_chunks(bytes: &[u8]) -> (u32, Vec<String>) {
    let mut verified = 0;
    let mut damaged = Vec::new();
    let Ok(reader) = mcap::read::LinearReader::new_with_options(bytes, Options::IgnoreEndMagic.into()) else {
        return (0, damaged);
    };
    let mut k = 0u32;
    let walk = guarded(|| {
        for r in reader {
            let Ok(mcap::records::Record::Chunk { header, data }) = r else {
                // Damage outside chunks is reported by the scan.
                if r.is_err() {
                    break;
                }
                continue;
            };
            k += 1;
            let what =
                || format!("chunk {k} (messages {} .. {} ns)", header.message_start_time, header.message_end_time);
            if !header.compression.is_empty() {
                damaged.push(format!("{}: compressed ({}), not checked", what(), header.compression));
            } else if header.uncompressed_crc != 0 {
                let computed = crate::net::crc::crc32(&data);
                if computed != header.uncompressed_crc {
                    damaged.push(format!(
                        "{}: CRC mismatch (header {:#010x}, data {computed:#010x})",
                        what(),
                        header.uncompressed_crc
                    ));
                    continue;
                }
                verified += 1;
            }
        }
    });
    if let Err(panic) = walk {
        damaged.push(format!("chunk {}: unreadable ({panic})", k + 1));
    }
    (verified, damaged)
}

/// Inspect a log held in memory.
pub fn inspect(bytes: &[u8]) -> LogInfo {
    let mut info = inspect_records(bytes);
    let (verified, damaged) = verify_chunks(bytes);
    if !damaged.is_empty() && info.from_summary {
        // A file with damaged chunks may have a damaged summary too (a corrupted statistics
        // record claimed 4e9 messages): count what is readable instead.
        info = scan(bytes, "chunks damaged: numbers not taken from the summary".into());
    }
    info.chunks_verified = verified;
    if !damaged.is_empty() {
        let what = format!("{} chunk(s) damaged: {}", damaged.len(), damaged.join("; "));
        info.problem = Some(match info.problem.take() {
            Some(p) => format!("{p}; {what}"),
            None => what,
        });
    }
    info.damaged_chunks = damaged;
    info
}

fn inspect_records(bytes: &[u8]) -> LogInfo {
    let summary = match guarded(|| mcap::Summary::read(bytes)) {
        Ok(read) => read.map_err(|e| e.to_string()),
        Err(panic) => Err(format!("the MCAP reader failed: {panic}")),
    };
    match summary {
        Ok(Some(s)) => match from_summary(bytes, &s) {
            Some(info) => info,
            None => scan(bytes, "the summary has no statistics record".into()),
        },
        Ok(None) => scan(bytes, "no summary section (the writer did not finish)".into()),
        Err(e) => scan(bytes, format!("no readable summary (file truncated or not finished: {e})")),
    }
}

/// Inspect a log file: [`LogError::NotMcap`] unless it begins with the MCAP magic; a damaged or
/// truncated MCAP file is read as far as it goes (see [`inspect`]).
pub fn inspect_file(path: impl AsRef<Path>) -> Result<LogInfo, LogError> {
    let path = path.as_ref();
    let bytes = models::files::read_bytes(path, models::files::MAX_LOG_BYTES, "log").map_err(LogError::Limit)?;
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(LogError::NotMcap(path.to_path_buf()));
    }
    Ok(inspect(&bytes))
}

impl fmt::Display for LogInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "size:      {} bytes", self.file_bytes)?;
        match &self.problem {
            None => writeln!(
                f,
                "status:    complete (summary section, {} chunks, {} CRCs checked)",
                self.chunks, self.chunks_verified
            )?,
            Some(p) if self.from_summary => writeln!(f, "status:    DAMAGED: {p}; numbers from the summary section")?,
            Some(p) => writeln!(f, "status:    INCOMPLETE: {p}; numbers from a scan of what is readable")?,
        }
        writeln!(f, "messages:  {}", self.messages)?;
        writeln!(
            f,
            "duration:  {:.3} s (log time {:.6} s .. {:.6} s)",
            self.duration(),
            self.start_ns as f64 * 1e-9,
            self.end_ns as f64 * 1e-9
        )?;
        writeln!(f, "channels:  {}", self.channels.len())?;
        let w = self.channels.iter().map(|c| c.topic.len()).max().unwrap_or(5).max(5);
        let ws = self.channels.iter().map(|c| c.schema.len()).max().unwrap_or(6).max(6);
        writeln!(f, "  {:<w$}  {:<ws$}  {:>10}  {:>12}  encoding", "topic", "schema", "messages", "rate (1/s)")?;
        for c in &self.channels {
            writeln!(
                f,
                "  {:<w$}  {:<ws$}  {:>10}  {:>12.2}  {} / {}",
                c.topic, c.schema, c.messages, c.rate, c.message_encoding, c.schema_encoding
            )?;
        }
        Ok(())
    }
}
