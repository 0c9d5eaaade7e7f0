//! `amber log info FILE`: what an MCAP log holds: channels (topic, schema, message count,
//! rate), duration, and whether the file is complete. From the file's summary section; a file
//! without one (the writer was killed, or the file is truncated) is scanned as far as it is
//! readable and reported as incomplete. Every chunk's CRC is checked; a damaged chunk makes the
//! file incomplete too. Exit status 0 all the same (the numbers are printed), or 1 with
//! `--verify` when the file is incomplete or damaged.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use hw_driver::log::inspect_file;

/// Inspect MCAP logs.
#[derive(Subcommand)]
pub enum LogCmd {
    /// Print channels (topic, schema, messages, rate), duration and completeness of a log.
    Info(InfoArgs),
}

/// Arguments of `log info`.
#[derive(Args)]
pub struct InfoArgs {
    /// The MCAP file.
    pub file: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Exit with status 1 when the file is incomplete or a chunk fails its CRC (every chunk's
    /// CRC is checked in any case).
    #[arg(long)]
    pub verify: bool,
}

/// Run a `log` subcommand.
pub fn run(cmd: LogCmd) -> Result<(), String> {
    match cmd {
        LogCmd::Info(a) => info(a),
    }
}

fn info(a: InfoArgs) -> Result<(), String> {
    let info = inspect_file(&a.file).map_err(|e| e.to_string())?;
    if a.json {
        let channels: Vec<serde_json::Value> = info
            .channels
            .iter()
            .map(|c| {
                serde_json::json!({
                    "id": c.id,
                    "topic": c.topic,
                    "schema": c.schema,
                    "schema_encoding": c.schema_encoding,
                    "message_encoding": c.message_encoding,
                    "messages": c.messages,
                    "first_ns": c.span_ns.map(|s| s.0),
                    "last_ns": c.span_ns.map(|s| s.1),
                    "rate": c.rate,
                })
            })
            .collect();
        let v = serde_json::json!({
            "file": a.file.display().to_string(),
            "file_bytes": info.file_bytes,
            "complete": info.problem.is_none(),
            "from_summary": info.from_summary,
            "problem": info.problem,
            "messages": info.messages,
            "start_ns": info.start_ns,
            "end_ns": info.end_ns,
            "duration": info.duration(),
            "chunks": info.chunks,
            "chunks_verified": info.chunks_verified,
            "damaged_chunks": info.damaged_chunks,
            "channels": channels,
        });
        println!("{}", serde_json::to_string_pretty(&v).map_err(|e| e.to_string())?);
    } else {
        println!("file:      {}", a.file.display());
        print!("{info}");
    }
    match &info.problem {
        Some(p) if a.verify => Err(format!("{}: {p}", a.file.display())),
        _ => Ok(()),
    }
}
