//! The live view (feature `live`): a Foxglove WebSocket server (Foxglove's SDK; WebSocket
//! subprotocol `foxglove.sdk.v1`) that streams every message the log writer writes, while the
//! robot runs. Open Foxglove, "Open connection", "Foxglove WebSocket", `ws://HOST:PORT`.
//!
//! The server has a channel for each of the log's channels, with the same schema and encoding,
//! and the writer thread hands it the bytes it encoded for the file ([`super::McapLogger::with_live`]):
//! a message is sent only to the clients that subscribe to its channel, and costs nothing when
//! none does. The server runs on the SDK's own tokio runtime (its threads, not the control
//! thread); a slow client loses messages (the SDK's bounded backlog per client), it never slows
//! the writer.

use std::sync::Arc;

use foxglove::{Context, WebSocketServer, WebSocketServerHandle};

use super::LogError;

/// Foxglove's default WebSocket port.
pub const DEFAULT_PORT: u16 = 8765;

/// The default address: this machine only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// Split `HOST:PORT` (a host name, an IPv4 address, or `[IPv6]`); port 0 picks a free one. The
/// error says what is wrong with `addr`.
pub fn parse_addr(addr: &str) -> Result<(String, u16), String> {
    let bad = |why: &str| format!("{addr}: {why} (expected HOST:PORT, e.g. {DEFAULT_ADDR})");
    let (host, port) = addr.rsplit_once(':').ok_or_else(|| bad("no port"))?;
    let port: u16 = port.parse().map_err(|_| bad("the port is not a number in 0..65535"))?;
    let host = host.strip_prefix('[').and_then(|h| h.strip_suffix(']')).unwrap_or(host);
    if host.is_empty() {
        return Err(bad("no host"));
    }
    Ok((host.to_string(), port))
}

/// A running live-view server.
pub struct LiveServer {
    ctx: Arc<Context>,
    server: Option<WebSocketServerHandle>,
    host: String,
    port: u16,
}

impl LiveServer {
    /// Serve on `host:port` (port 0: a free port; [`LiveServer::port`] says which).
    pub fn start(host: &str, port: u16) -> Result<Self, LogError> {
        let ctx = Context::new();
        let server = WebSocketServer::new()
            .name(concat!("amber ", env!("CARGO_PKG_VERSION")))
            .bind(host, port)
            .context(&ctx)
            .start_blocking()
            .map_err(|e| LogError::Live(format!("cannot serve on {host}:{port}: {e}")))?;
        let port = server.port();
        Ok(LiveServer { ctx, server: Some(server), host: host.to_string(), port })
    }

    /// The context whose channels the server streams (the log writer adds its channels here).
    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// The URL a Foxglove client opens.
    pub fn url(&self) -> String {
        if self.host.contains(':') {
            format!("ws://[{}]:{}", self.host, self.port)
        } else {
            format!("ws://{}:{}", self.host, self.port)
        }
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        self.server.as_ref().map_or(0, |s| s.client_count())
    }

    /// Close the connections and stop listening (waits for the server's tasks to end).
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        if let Some(s) = self.server.take() {
            s.stop().wait_blocking();
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_parse_or_say_why_not() {
        assert_eq!(parse_addr("127.0.0.1:8765").unwrap(), ("127.0.0.1".into(), 8765));
        assert_eq!(parse_addr("[::1]:0").unwrap(), ("::1".into(), 0));
        assert_eq!(parse_addr("localhost:9000").unwrap(), ("localhost".into(), 9000));
        for bad in ["8765", ":8765", "host:", "host:70000", "host:x"] {
            assert!(parse_addr(bad).is_err(), "{bad}");
        }
    }
}
