//! The live view's server (feature `live`) accepts a WebSocket client on loopback and streams
//! the log's messages to it: lock-step, no timing assertions. The client speaks Foxglove's
//! protocol (subprotocol `foxglove.sdk.v1`): it sees the server's info and the channels
//! advertised with the SDK's schemas, subscribes, and receives every message logged after its
//! subscription took effect, byte for byte the ones the log writer encoded for the file.
#![cfg(feature = "live")]

use std::net::TcpStream;
use std::time::Duration;

use foxglove::messages::FrameTransforms;
use foxglove::Decode;
use hw_driver::log::live::LiveServer;
use hw_driver::log::scene::{link_transforms, TransformsRecord};
use hw_driver::log::{EventRecord, LoggerConfig, McapLogger};
use models::Model;
use serde_json::{json, Value};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

type Client = WebSocket<TcpStream>;

fn connect(port: u16) -> Client {
    let mut request = format!("ws://127.0.0.1:{port}/").into_client_request().unwrap();
    request.headers_mut().insert("sec-websocket-protocol", "foxglove.sdk.v1".parse().unwrap());
    let stream = TcpStream::connect(("127.0.0.1", port)).expect("connect to the live server");
    // Only a guard against hanging forever on a broken server, not a timing assertion.
    stream.set_read_timeout(Some(Duration::from_secs(120))).unwrap();
    let (ws, response) = tungstenite::client::client(request, stream).expect("WebSocket handshake");
    assert_eq!(response.headers()["sec-websocket-protocol"], "foxglove.sdk.v1");
    ws
}

/// The next JSON message with `op` (binary and other ops skipped).
fn next_op(ws: &mut Client, op: &str) -> Value {
    loop {
        match ws.read().expect("read from the server") {
            Message::Text(t) => {
                let v: Value = serde_json::from_str(&t).unwrap();
                if v["op"] == op {
                    return v;
                }
            }
            Message::Close(c) => panic!("the server closed the connection: {c:?}"),
            _ => {}
        }
    }
}

/// The next binary message: (subscription id, log time, payload).
fn next_data(ws: &mut Client) -> (u32, u64, Vec<u8>) {
    loop {
        if let Message::Binary(b) = ws.read().expect("read from the server") {
            assert_eq!(b[0], 1, "opcode of message data");
            let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
            let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
            return (sub, t, b[13..].to_vec());
        }
    }
}

#[test]
fn the_live_server_streams_the_logs_messages_to_a_websocket_client() {
    let server = LiveServer::start("127.0.0.1", 0).expect("start the live server");
    assert!(server.url().starts_with("ws://127.0.0.1:"));
    let mut ws = connect(server.port());
    let info = next_op(&mut ws, "serverInfo");
    assert!(info["name"].as_str().unwrap().starts_with("amber"));

    // Live only: no file.
    let mut log = McapLogger::with_live(None, LoggerConfig::default(), &server).unwrap();
    let h = log.handle();
    let model = Model::amber3m();
    let q = [0.0, 0.8, 0.05, 0.3, 0.4, -0.2, 0.1];
    // The first message registers the channels; the server advertises them.
    h.log(&TransformsRecord { stamp: 0.0, msg: link_transforms(&model, &q, 0.0) }).unwrap();
    h.log(&EventRecord::new(0.0, "info", "start", "live test")).unwrap();
    let mut channels = Vec::new();
    while channels.len() < 2 {
        let adv = next_op(&mut ws, "advertise");
        channels.extend(adv["channels"].as_array().unwrap().iter().cloned());
    }
    let tf = channels.iter().find(|c| c["topic"] == "/tf").expect("/tf advertised");
    assert_eq!(tf["encoding"], "protobuf");
    assert_eq!(tf["schemaName"], "foxglove.FrameTransforms");
    assert_eq!(tf["schemaEncoding"], "protobuf");
    let events = channels.iter().find(|c| c["topic"] == "/events").expect("/events advertised");
    assert_eq!(events["schemaName"], "foxglove.Log");

    let subscribe = json!({ "op": "subscribe", "subscriptions": [{ "id": 7, "channelId": tf["id"] }] });
    ws.send(Message::Text(subscribe.to_string().into())).unwrap();
    // Lock-step: wait until the server has the subscription (no message is logged before).
    let raw = server.context().get_channel_by_topic("/tf").expect("the /tf channel");
    let mut polls = 0;
    while !raw.has_sinks() {
        polls += 1;
        assert!(polls < 60_000, "the subscription never reached the server");
        std::thread::sleep(Duration::from_millis(1));
    }

    const N: usize = 50;
    for k in 1..=N {
        let t = k as f64 * 0.01;
        let mut qk = q;
        qk[0] = t;
        h.log(&TransformsRecord { stamp: t, msg: link_transforms(&model, &qk, t) }).unwrap();
    }
    for k in 1..=N {
        let (sub, time, payload) = next_data(&mut ws);
        assert_eq!(sub, 7);
        assert_eq!(time, k as u64 * 10_000_000, "log time of message {k}");
        let msg = FrameTransforms::decode(&payload[..]).expect("a FrameTransforms");
        assert_eq!(msg.transforms[0].child_frame_id, "torso");
        assert!((msg.transforms[0].translation.unwrap().x - k as f64 * 0.01).abs() < 1e-12);
    }
    let summary = log.finish().unwrap();
    assert_eq!(summary.messages, N as u64 + 2);
    assert_eq!(summary.dropped, 0);
    assert_eq!(server.clients(), 1);
    let _ = ws.close(None);
    server.stop();
}
