//! MCAP logs: written through the background writer, read back with the mcap crate's reader
//! (counts, times, JSON content, schema and channel records, summary section), the drop
//! counter of a full queue, files cut short (`inspect` reports them, never panics), and the
//! write throughput.

use std::time::{Duration, Instant};

use foxglove::Encode;
use hw_driver::log::messages::{mode_name, JsonRecord};
use hw_driver::log::{
    inspect, inspect_file, ContactRecord, EstimateRecord, EventRecord, LoggerConfig, McapLogger, MpcStatsRecord,
    PlanRecord, StateRecord, TorqueRecord,
};
use hw_driver::{RobotMode, SensorSample};

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("amber-mcap-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn sample(k: usize) -> SensorSample {
    let t = k as f64 * 1e-3;
    SensorSample {
        stamp: t,
        joint_pos: [t, -t, 0.5 * t, 0.25],
        joint_vel: [1.0, -1.0, 0.5, 0.0],
        torso_pitch: 0.01 * t,
        torso_pitch_rate: 0.01,
    }
}

/// 1 s of a run: state and torques at 1 kHz, estimate at 500 Hz, plan / MPC stats at 100 Hz,
/// contact forces at 1 kHz, three events, and a custom channel at 10 Hz.
fn write_run(path: &std::path::Path, cfg: LoggerConfig) -> hw_driver::log::LogSummary {
    let mut log = McapLogger::with_config(path, cfg).unwrap();
    let h = log.handle();
    // A second thread logs the MPC's channels, as the MPC thread would.
    let h2 = log.handle();
    let mpc = std::thread::spawn(move || {
        for k in 0..100 {
            let t = k as f64 * 0.01;
            let nodes = 26;
            let plan = PlanRecord {
                stamp: t,
                t: (0..nodes).map(|i| t + 0.02 * i as f64).collect(),
                q: vec![[0.0, 0.82, 0.0, -0.3, 0.6, 0.3, 0.6]; nodes],
                qdot: vec![[0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]; nodes],
                tau: vec![[1.0, 2.0, 3.0, 4.0]; nodes - 1],
            };
            assert!(h2.log(&plan).unwrap());
            let st = MpcStatsRecord {
                stamp: t,
                solve_time: 0.004,
                sqp_iterations: 2,
                cost: k as f64,
                constraint_violation: 1e-8,
                status: "converged".into(),
            };
            assert!(h2.log(&st).unwrap());
            if k % 10 == 0 {
                assert!(h2.log_json("/custom/solver_debug", t, &serde_json::json!({ "k": k, "note": "x" })).unwrap());
            }
        }
    });
    for k in 0..1000 {
        let s = sample(k);
        assert!(h.log(&StateRecord::new(&s, RobotMode::Enabled, 0)).unwrap());
        let tau = [k as f64, 0.0, 0.0, -(k as f64)];
        let tr = TorqueRecord {
            stamp: s.stamp,
            commanded: tau,
            feedforward: tau,
            feedback: [0.0; 4],
            saturated: [false; 4],
        };
        assert!(h.log(&tr).unwrap());
        let c = ContactRecord {
            stamp: s.stamp,
            left: [0.0, 105.0],
            right: [0.0, 106.0],
            in_contact: [true, true],
            source: "measured".into(),
        };
        assert!(h.log(&c).unwrap());
        if k % 2 == 0 {
            let e = EstimateRecord { stamp: s.stamp, q: [0.0; 7], qdot: [0.0; 7], stance: "double".into() };
            assert!(h.log(&e).unwrap());
        }
        if k == 0 || k == 500 || k == 999 {
            assert!(h.log(&EventRecord::new(s.stamp, "info", "mark", format!("k = {k}"))).unwrap());
        }
    }
    mpc.join().unwrap();
    let summary = log.finish().unwrap();
    assert!(log.finish().is_err(), "a second finish is an error");
    assert!(h.log(&EventRecord::new(2.0, "info", "late", "after finish")).is_err());
    summary
}

/// Topic, schema, schema encoding, messages.
const EXPECTED: [(&str, &str, &str, u64); 8] = [
    ("/state", "amber.State", "jsonschema", 1000),
    ("/torques", "amber.Torques", "jsonschema", 1000),
    ("/contact_forces", "amber.ContactForces", "jsonschema", 1000),
    ("/estimate", "amber.Estimate", "jsonschema", 500),
    ("/events", "foxglove.Log", "protobuf", 3),
    ("/plan", "amber.Plan", "jsonschema", 100),
    ("/mpc_stats", "amber.MpcStats", "jsonschema", 100),
    ("/custom/solver_debug", "custom/solver_debug", "jsonschema", 10),
];

#[test]
fn a_log_reads_back_with_the_mcap_reader() {
    let path = tmp("run.mcap");
    let summary = write_run(&path, LoggerConfig::default());
    assert_eq!(summary.messages, 3713);
    assert_eq!(summary.dropped, 0);
    let bytes = std::fs::read(&path).unwrap();

    // The summary section: statistics, schemas, channels, chunk indexes.
    let s = mcap::Summary::read(&bytes).unwrap().expect("a summary section");
    let stats = s.stats.as_ref().expect("statistics record");
    assert_eq!(stats.message_count, 3713);
    assert_eq!(stats.channel_count, 8);
    assert_eq!(stats.schema_count, 8);
    assert_eq!(stats.message_start_time, 0);
    assert_eq!(stats.message_end_time, 999_000_000);
    assert!(!s.chunk_indexes.is_empty());
    for (topic, schema, encoding, n) in EXPECTED {
        let c = s.channels.values().find(|c| c.topic == topic).unwrap_or_else(|| panic!("no channel {topic}"));
        let sc = c.schema.as_ref().unwrap();
        assert_eq!(sc.name, schema);
        assert_eq!(sc.encoding, encoding);
        if encoding == "jsonschema" {
            assert_eq!(c.message_encoding, "json");
            let schema_json: serde_json::Value = serde_json::from_slice(&sc.data).unwrap();
            assert_eq!(schema_json["type"], "object");
        } else {
            // The SDK's file descriptor set.
            assert_eq!(c.message_encoding, "protobuf");
            assert_eq!(*sc.data, *foxglove::messages::Log::get_schema().unwrap().data);
        }
        assert_eq!(stats.channel_message_counts[&c.id], n, "{topic}");
    }
    let state_schema: serde_json::Value = serde_json::from_slice(
        &s.channels.values().find(|c| c.topic == "/state").unwrap().schema.as_ref().unwrap().data,
    )
    .unwrap();
    assert_eq!(state_schema, <StateRecord>::schema());

    // Every message: its time, its JSON.
    let mut states = Vec::new();
    let mut plans = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.log_time, m.publish_time);
        match m.channel.topic.as_str() {
            "/state" => {
                let r: StateRecord = serde_json::from_slice(&m.data).unwrap();
                assert_eq!(m.log_time, (r.stamp * 1e9).round() as u64);
                states.push(r);
            }
            "/plan" => {
                let p: PlanRecord = serde_json::from_slice(&m.data).unwrap();
                assert_eq!(p.q.len(), 26);
                assert_eq!(p.tau.len(), 25);
                plans += 1;
            }
            "/custom/solver_debug" => {
                let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                assert_eq!(v["note"], "x");
            }
            _ => {}
        }
    }
    assert_eq!(plans, 100);
    assert_eq!(states.len(), 1000);
    // serde_json's default float parser may be 1 ulp off: compare to 1e-15 relative.
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-15 * b.abs().max(1e-300);
    for (k, r) in states.iter().enumerate() {
        let e = StateRecord::new(&sample(k), RobotMode::Enabled, 0);
        let (a, b) = (serde_json::to_value(r).unwrap(), serde_json::to_value(&e).unwrap());
        let nums = |v: &serde_json::Value| -> Vec<f64> {
            let o = v.as_object().unwrap();
            let mut out = vec![o["stamp"].as_f64().unwrap(), o["torso_pitch"].as_f64().unwrap()];
            out.push(o["torso_pitch_rate"].as_f64().unwrap());
            for key in ["joint_pos", "joint_vel"] {
                out.extend(o[key].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()));
            }
            out
        };
        assert!(nums(&a).iter().zip(nums(&b)).all(|(x, y)| close(*x, y)), "state {k}: {r:?} vs {e:?}");
        assert_eq!(r.mode, mode_name(RobotMode::Enabled));
        assert_eq!(r.fault_code, 0);
    }

    // What `amber log info` prints.
    let info = inspect_file(&path).unwrap();
    println!("{info}");
    assert!(info.from_summary && info.problem.is_none());
    assert_eq!(info.messages, 3713);
    assert!((info.duration() - 0.999).abs() < 1e-12);
    let st = info.channel("/state").unwrap();
    assert_eq!((st.messages, st.schema.as_str(), st.schema_encoding.as_str()), (1000, "amber.State", "jsonschema"));
    // Rates over each channel's own span (from the message indexes).
    assert_eq!(st.span_ns, Some((0, 999_000_000)));
    assert!((st.rate - 1000.0).abs() < 1e-9, "{}", st.rate);
    assert!((info.channel("/plan").unwrap().rate - 100.0).abs() < 1e-9);
    assert!((info.channel("/estimate").unwrap().rate - 500.0).abs() < 1e-9);
    assert!((info.channel("/events").unwrap().rate - 2.0 / 0.999).abs() < 1e-9);
    let text = info.to_string();
    assert!(text.contains("complete") && text.contains("/mpc_stats"), "{text}");
    std::fs::remove_file(&path).ok();
}

#[test]
fn a_truncated_log_is_reported_and_read_as_far_as_it_goes() {
    let path = tmp("cut.mcap");
    // Small chunks, as a long run has many: a cut loses only the chunk it falls in.
    write_run(&path, LoggerConfig { chunk_size: 16 * 1024, ..LoggerConfig::default() });
    let bytes = std::fs::read(&path).unwrap();
    let full = inspect(&bytes);
    assert!(full.from_summary);
    assert!(full.chunks > 10, "{} chunks", full.chunks);
    let mut last = 0;
    for frac in [0.0, 0.001, 0.01, 0.1, 0.25, 0.5, 0.75, 0.9, 0.99, 0.999] {
        let cut = &bytes[..(bytes.len() as f64 * frac) as usize];
        let info = inspect(cut);
        assert!(!info.from_summary, "cut at {frac}: {info}");
        let p = info.problem.as_deref().unwrap();
        assert!(p.contains("truncated") || p.contains("not an MCAP") || p.contains("summary"), "{p}");
        // A cut in the summary section loses no message; one in the data section does.
        assert!(info.messages <= full.messages);
        if frac <= 0.9 {
            assert!(info.messages < full.messages, "cut at {frac}");
        }
        assert!(info.messages >= last, "more of the file, not fewer messages");
        last = info.messages;
        if frac == 0.5 {
            println!("cut at half:\n{info}");
            // The scan finds each channel's span: rates stay right for what was readable.
            assert!((info.channel("/state").unwrap().rate - 1000.0).abs() < 1e-6);
            assert!(info.messages > 1000, "{} messages readable in the first half", info.messages);
            assert!(info.to_string().contains("INCOMPLETE"));
        }
    }
    // Every cut point in a window (record boundaries included), and garbage: no panic.
    for n in (0..bytes.len()).step_by(997) {
        let _ = inspect(&bytes[..n]);
    }
    let mut junk = bytes.clone();
    for (i, b) in junk.iter_mut().enumerate().skip(5000).step_by(13) {
        *b ^= i as u8;
    }
    let _ = inspect(&junk);
    // Corruptions at other strides and phases (the file's bytes vary from run to run with the
    // interleaving of the two writer threads, so one pattern alone would test a random file).
    for stride in [7usize, 11, 13, 29, 101, 997] {
        for phase in 0..8u8 {
            let mut junk = bytes.clone();
            for (i, b) in junk.iter_mut().enumerate().skip(200 + phase as usize * 37).step_by(stride) {
                *b ^= (i as u8).wrapping_add(phase) | 1;
            }
            let info = inspect(&junk);
            assert!(info.messages <= full.messages + 1000, "{info}");
        }
    }
    let _ = inspect(b"not an mcap file at all");
    std::fs::remove_file(&path).ok();
}

/// `log info` on a file that is not MCAP at all says so (a damaged MCAP file is read as far as
/// it goes instead).
#[test]
fn a_file_that_is_not_mcap_is_an_error() {
    let path = std::env::temp_dir().join(format!("amber-not-mcap-{}.json", std::process::id()));
    std::fs::write(&path, br#"{"format": "amber-gait-library"}"#).unwrap();
    let err = inspect_file(&path).unwrap_err();
    assert!(matches!(err, hw_driver::log::LogError::NotMcap(_)), "{err}");
    assert!(err.to_string().contains("not an MCAP file"), "{err}");
    std::fs::remove_file(&path).ok();
}

#[test]
fn a_full_queue_drops_and_counts_instead_of_blocking() {
    let path = tmp("full.mcap");
    let mut log =
        McapLogger::with_config(&path, LoggerConfig { queue_capacity: 8, ..LoggerConfig::default() }).unwrap();
    let h = log.handle();
    let mut dropped = 0u64;
    let mut slowest = Duration::ZERO;
    for k in 0..20_000 {
        let t0 = Instant::now();
        if !h.log(&StateRecord::new(&sample(k), RobotMode::Enabled, 0)).unwrap() {
            dropped += 1;
        }
        slowest = slowest.max(t0.elapsed());
    }
    let s = log.finish().unwrap();
    println!("queue of 8: {} written, {} dropped, slowest call {:?}", s.messages, s.dropped, slowest);
    assert_eq!(s.dropped, dropped);
    assert_eq!(s.messages + s.dropped, 20_000);
    let info = inspect_file(&path).unwrap();
    assert_eq!(info.messages, s.messages);
    std::fs::remove_file(&path).ok();
}

#[test]
#[ignore = "real time: make test-realtime (idle machine, SCHED_FIFO)"]
fn write_throughput() {
    let path = tmp("bench.mcap");
    let n = 100_000;
    // A queue that holds everything: this measures the writer, not the drop policy.
    let mut log =
        McapLogger::with_config(&path, LoggerConfig { queue_capacity: n, ..LoggerConfig::default() }).unwrap();
    let h = log.handle();
    let t0 = Instant::now();
    let mut per_call = Vec::with_capacity(n);
    for k in 0..n {
        let t = Instant::now();
        h.log(&StateRecord::new(&sample(k), RobotMode::Enabled, 0)).unwrap();
        per_call.push(t.elapsed());
    }
    let queued = t0.elapsed();
    let s = log.finish().unwrap();
    let total = t0.elapsed();
    per_call.sort();
    println!(
        "{} state records: caller {:.2} us/call median, {:.2} us p99, {:.2} us p99.9, {:.0} us max (serialize + \
         enqueue); {} dropped; written and finished in {:.3} s = {:.0} messages/s, {:.1} MB/s of JSON, file {:.1} MB",
        n,
        per_call[n / 2].as_secs_f64() * 1e6,
        per_call[n * 99 / 100].as_secs_f64() * 1e6,
        per_call[n * 999 / 1000].as_secs_f64() * 1e6,
        per_call[n - 1].as_secs_f64() * 1e6,
        s.dropped,
        total.as_secs_f64(),
        s.messages as f64 / total.as_secs_f64(),
        s.payload_bytes as f64 / total.as_secs_f64() / 1e6,
        s.file_bytes as f64 / 1e6
    );
    let _ = queued;
    assert_eq!(s.dropped, 0);
    assert_eq!(s.messages, n as u64);
    // Far above the 1 kHz x a few channels a run needs.
    assert!(s.messages as f64 / total.as_secs_f64() > 20_000.0);
    std::fs::remove_file(&path).ok();
}

/// What logging costs a 1 kHz control loop: four records per cycle (state, torques, contact
/// forces, estimate) for 0.5 s, the loop at real-time priority as a control thread runs.
#[test]
#[ignore = "real time: make test-realtime (idle machine, SCHED_FIFO)"]
fn logging_from_a_1khz_loop_costs_microseconds() {
    let path = tmp("loop.mcap");
    let rt = hw_driver::net::set_realtime_priority(10);
    let mut log = McapLogger::create(&path).unwrap();
    let h = log.handle();
    let mut cost = Vec::with_capacity(500);
    let start = Instant::now();
    for k in 0..500 {
        let t0 = Instant::now();
        let s = sample(k);
        h.log(&StateRecord::new(&s, RobotMode::Enabled, 0)).unwrap();
        let tau = [1.0, 2.0, 3.0, 4.0];
        h.log(&TorqueRecord {
            stamp: s.stamp,
            commanded: tau,
            feedforward: tau,
            feedback: [0.0; 4],
            saturated: [false; 4],
        })
        .unwrap();
        h.log(&ContactRecord {
            stamp: s.stamp,
            left: [0.0, 100.0],
            right: [0.0, 110.0],
            in_contact: [true, true],
            source: "measured".into(),
        })
        .unwrap();
        h.log(&EstimateRecord { stamp: s.stamp, q: [0.1; 7], qdot: [0.0; 7], stance: "double".into() }).unwrap();
        cost.push(t0.elapsed());
        let next = start + Duration::from_millis(k as u64 + 1);
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    let s = log.finish().unwrap();
    cost.sort();
    let us = |d: Duration| d.as_secs_f64() * 1e6;
    println!(
        "1 kHz loop, 4 records/cycle (real-time priority: {rt:?}): {:.1} us median, {:.1} us p99, {:.1} us max per \
         cycle; {} written, {} dropped",
        us(cost[250]),
        us(cost[495]),
        us(cost[499]),
        s.messages,
        s.dropped
    );
    assert_eq!((s.messages, s.dropped), (2000, 0));
    assert!(cost[495] < Duration::from_micros(500), "p99 {:?} per cycle", cost[495]);
    std::fs::remove_file(&path).ok();
}
