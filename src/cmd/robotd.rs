//! `amber robotd`: the robot side of the network protocol (hw_driver::net) in front of the
//! simulated robot (MuJoCo; AMBER-3M by default, any planar point-foot biped of the model loader
//! by `--urdf`/`--model` with its MJCF), so that the whole hardware path runs on one machine:
//! `amber robotd --listen 127.0.0.1:PORT` here, a driver with `UdpRobot` (`amber run --robot
//! udp://127.0.0.1:PORT`) there. The datagrams carry the robot's joint count (`hw_driver::net`,
//! "Joint counts"); a driver of another joint count is refused.
//!
//! The robot starts standing in double support (hip height `--stand-height`, feet at
//! +-`--half-step`: `hw_driver::campaign::controllers::standing_pose_n`, any leg length), disabled,
//! and the simulation waits for the driver's first enable (frozen in the start pose, as a real robot hangs on its gantry; `--no-freeze` lets it run, and
//! collapse with its motors off, from the start). Ctrl-C stops it cleanly (and finishes
//! `--log`); a second Ctrl-C ends it at once.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use clap::Args;
use hw_driver::log::{ContactRecord, EventRecord, LogHandle, McapLogger, StateRecord};
use hw_driver::net::{CycleInfo, FaultInjection, RobotServer, ServerConfig};
use hw_driver::{MujocoRobot, Robot};
use models::Model;

/// Serve the simulated robot over UDP.
#[derive(Args)]
pub struct RobotdArgs {
    /// UDP address to listen on, e.g. 127.0.0.1:9870.
    #[arg(long)]
    pub listen: SocketAddr,
    /// The robot's MJCF; default: the robot's (models/NAME.xml, or FILE.xml beside --urdf FILE).
    #[arg(long)]
    pub mjcf: Option<PathBuf>,
    #[command(flatten)]
    pub model: crate::cmd::model::ModelArgs,
    /// Drop this fraction of the datagrams, in both directions (fault injection).
    #[arg(long, default_value_t = 0.0)]
    pub drop: f64,
    /// Duplicate this fraction of the datagrams, in both directions.
    #[arg(long, default_value_t = 0.0)]
    pub duplicate: f64,
    /// Hold back this fraction of the datagrams by one (reorder), in both directions.
    #[arg(long, default_value_t = 0.0)]
    pub reorder: f64,
    /// Flip one bit in this fraction of the datagrams, in both directions.
    #[arg(long, default_value_t = 0.0)]
    pub corrupt: f64,
    /// Seed of the fault injection.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stop after this many seconds (wall clock); default: run until Ctrl-C.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Safe torque off when enabled and no command arrived for this long (ms).
    #[arg(long, default_value_t = 20.0)]
    pub command_timeout_ms: f64,
    /// Initial hip height (m) of the standing pose; default the robot's (0.82 m for AMBER-3M:
    /// `amber settings`).
    #[arg(long)]
    pub stand_height: Option<f64>,
    /// Initial feet positions: x = +-half step (m) from the hip; default the robot's (0.12 m for
    /// AMBER-3M).
    #[arg(long)]
    pub half_step: Option<f64>,
    /// Step the simulation from the start, not from the driver's first enable.
    #[arg(long)]
    pub no_freeze: bool,
    /// Real-time priority (SCHED_FIFO 1..99) of the serving thread; 0 = normal scheduling.
    #[arg(long, default_value_t = 0)]
    pub rt_priority: i32,
    /// Write the robot's side to an MCAP log: /state (sensors), /robot/torques (in force and
    /// saturated), /contact_forces (MuJoCo's), /events.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Authenticate every datagram (HMAC-SHA-256, protocol version 2) with the key in this
    /// file (16 to 1024 bytes, mode 600); the driver needs the same file (`amber run
    /// --robot-key`). Without it the robot obeys only the address of the driver that enabled it,
    /// but anyone on the network can forge that address.
    #[arg(long)]
    pub key: Option<PathBuf>,
}

fn fraction(name: &str, v: f64) -> Result<f64, String> {
    if v.is_finite() && (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("--{name} {v} must be in [0, 1]"))
    }
}

/// The robot side knows the torque command in force and what saturation makes of it, not the
/// controller's parts (feed-forward, feedback) that `/torques` carries: its own channel.
const TORQUE_TOPIC: &str = "/robot/torques";

fn torque_schema(nj: usize) -> serde_json::Value {
    let vec = serde_json::json!({ "type": "array", "items": { "type": "number" }, "minItems": nj, "maxItems": nj });
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "amber.RobotTorques",
        "description": "Torque command in force on the robot and after saturation (N m)",
        "type": "object",
        "properties": { "stamp": { "type": "number" }, "command": vec, "applied": vec },
        "required": ["stamp", "command", "applied"],
        "additionalProperties": false,
    })
}

struct Logging {
    handle: LogHandle,
    last_code: u16,
    /// Refused datagrams (foreign, unauthenticated) already logged, and when (at most one
    /// such event per second of a flood).
    refused: (u64, u64),
    refused_t: f64,
}

impl Logging {
    /// Log one cycle, stamped with the simulation time; nothing before the simulation starts
    /// (it waits, frozen, for the driver's first enable).
    fn cycle<const NQ: usize, const NJ: usize>(&mut self, r: &mut MujocoRobot<NQ, NJ>, info: &CycleInfo<NJ>) {
        if r.steps() == 0 {
            return;
        }
        let t = r.time();
        if let Ok(s) = r.read_sample() {
            let _ = self.handle.log(&StateRecord::new(&s, info.mode, info.fault_code));
        }
        let tau = info.torques;
        let limits = r.torque_limits();
        let applied: [f64; NJ] = std::array::from_fn(|j| tau[j].clamp(limits[j][0], limits[j][1]));
        let _ = self.handle.log_json(
            TORQUE_TOPIC,
            t,
            &serde_json::json!({ "stamp": t, "command": &tau[..], "applied": &applied[..] }),
        );
        let f = r.foot_contact_forces();
        let _ = self.handle.log(&ContactRecord {
            stamp: t,
            left: f[0],
            right: f[1],
            in_contact: r.foot_in_contact(),
            source: "measured".into(),
        });
        if info.refused != self.refused && t - self.refused_t >= 1.0 {
            let (foreign, auth) = info.refused;
            let text = format!(
                "refused datagrams so far: {foreign} from other addresses than the paired driver's, {auth} failing authentication"
            );
            let _ = self.handle.log(&EventRecord::new(t, "warn", "refused", text));
            self.refused = info.refused;
            self.refused_t = t;
        }
        if info.fault_code != self.last_code {
            let text = format!(
                "fault code {} ({})",
                info.fault_code,
                hw_driver::net::proto::fault_code::name(info.fault_code)
            );
            let level = if info.fault_code == 0 { "info" } else { "error" };
            let _ = self.handle.log(&EventRecord::new(t, level, "fault", text));
            self.last_code = info.fault_code;
        }
    }
}

/// Run `amber robotd`.
pub fn run(a: RobotdArgs) -> Result<(), String> {
    // First, so that a Ctrl-C during the set-up (loading MuJoCo) is seen too.
    let stop = hw_driver::log::signal::install_stop_handler();
    let drop_fraction = fraction("drop", a.drop)?;
    let inject = |seed: u64| -> Result<FaultInjection, String> {
        Ok(FaultInjection {
            drop: drop_fraction,
            duplicate: fraction("duplicate", a.duplicate)?,
            reorder: fraction("reorder", a.reorder)?,
            corrupt: fraction("corrupt", a.corrupt)?,
            seed,
        })
    };
    if !(a.command_timeout_ms.is_finite() && a.command_timeout_ms > 0.0) {
        return Err(format!("--command-timeout-ms {} must be > 0", a.command_timeout_ms));
    }
    let duration = match a.duration {
        Some(d) if !(d.is_finite() && d > 0.0) => return Err(format!("--duration {d} must be > 0")),
        Some(d) => Some(Duration::from_secs_f64(d)),
        None => None,
    };
    let (inject_tx, inject_rx) = (inject(a.seed)?, inject(a.seed.wrapping_add(1))?);
    let model = a.model.load()?;
    models::with_nq!(model.nq(), N => {
        const NJ: usize = N - 3;
        serve::<N, NJ>(a, model, stop, duration, drop_fraction, inject_tx, inject_rx)
    })
}

/// Serve the simulated robot of `NQ` coordinates and `NJ` joints.
fn serve<const NQ: usize, const NJ: usize>(
    a: RobotdArgs,
    model: Model,
    stop: &'static std::sync::atomic::AtomicBool,
    duration: Option<Duration>,
    drop_fraction: f64,
    inject_tx: FaultInjection,
    inject_rx: FaultInjection,
) -> Result<(), String> {
    let cfg = a.model.mujoco_config(a.mjcf.as_deref(), &model)?;
    let mut robot = MujocoRobot::<NQ, NJ>::with_sizes(cfg).map_err(|e| e.to_string())?;
    hw_driver::backends::consistency::check_mjcf(robot.config(), &model).map_err(|e| e.to_string())?;
    let rs = a.model.settings(&model)?;
    let half_step = a.half_step.unwrap_or(rs.server_foot_split);
    // A leg of one joint (rigid) cannot set the hip's height: the split does.
    if model.joints_per_leg() < 2 && a.stand_height.is_some() {
        return Err("--stand-height is not free for a leg of one joint: the split sets it".into());
    }
    let q0 = hw_driver::campaign::controllers::standing_pose_n::<NQ>(
        &model,
        half_step,
        a.stand_height.unwrap_or(rs.stand_height),
        rs.heuristic_knee,
    )?;
    let stand_height = q0[1];
    robot.reset(&q0, &[0.0; NQ]).map_err(|e| e.to_string())?;
    let (lo, hi) = model.position_limits::<NQ>();
    if let Some(j) = (3..NQ).find(|&j| !(lo[j]..=hi[j]).contains(&q0[j])) {
        return Err(format!("the standing pose has q[{j}] = {} outside [{}, {}]", q0[j], lo[j], hi[j]));
    }
    let feet = robot.foot_positions();
    let off = [(feet[0][0] - half_step), feet[0][1], (feet[1][0] + half_step), feet[1][1]];
    if off.iter().any(|v| v.abs() > 2e-3) {
        return Err(format!("the standing pose does not put the feet on the ground at +-{half_step} m: {feet:?}"));
    }
    let auth = match &a.key {
        Some(p) => Some(hw_driver::net::AuthKey::from_file(p)?),
        None => None,
    };
    let server_cfg = ServerConfig {
        auth,
        listen: a.listen,
        command_timeout: Duration::from_secs_f64(a.command_timeout_ms * 1e-3),
        inject_tx,
        inject_rx,
        realtime_priority: (a.rt_priority != 0).then_some(a.rt_priority),
        freeze_until_enabled: !a.no_freeze,
        ..ServerConfig::default()
    };
    let mut server = RobotServer::bind(robot, server_cfg).map_err(|e| e.to_string())?;
    let addr = server.local_addr().map_err(|e| e.to_string())?;
    let mut logger = match &a.log {
        Some(p) => Some(McapLogger::create(p).map_err(|e| e.to_string())?),
        None => None,
    };
    let mut logging = match &logger {
        Some(l) => {
            let handle = l.handle();
            handle
                .register_channel(TORQUE_TOPIC, "amber.RobotTorques", &torque_schema(NJ))
                .map_err(|e| e.to_string())?;
            Some(Logging { handle, last_code: 0, refused: (0, 0), refused_t: f64::NEG_INFINITY })
        }
        None => None,
    };
    eprintln!(
        "amber robotd: MuJoCo {} ({NJ} joints) on udp://{addr}, standing at {:.3} m, disabled; drop {:.1} % \
         duplicate {:.1} % reorder {:.1} % corrupt {:.1} %; command timeout {} ms; {}; Ctrl-C to stop",
        model.name,
        stand_height,
        100.0 * drop_fraction,
        100.0 * a.duplicate,
        100.0 * a.reorder,
        100.0 * a.corrupt,
        a.command_timeout_ms,
        if a.key.is_some() { "datagrams authenticated (HMAC-SHA-256)" } else { "no authentication (--key)" }
    );
    let started = Instant::now();
    let mut last_status = Instant::now();
    let result = server.run_with(stop, duration, |r, info| {
        if let Some(l) = logging.as_mut() {
            l.cycle(r, info);
        }
        if last_status.elapsed() >= Duration::from_secs(1) {
            last_status = Instant::now();
            let q = r.q();
            eprintln!(
                "robot clock {:7.3} s  sim {:7.3} s  wall {:7.3} s  {:?} fault {}  hip z {:.3} m  pitch {:+.3} rad  refused {} foreign {} unauthenticated",
                info.robot_time,
                r.time(),
                info.wall.as_secs_f64(),
                info.mode,
                info.fault_code,
                q[1],
                q[2],
                info.refused.0,
                info.refused.1
            );
        }
    });
    let interrupted = stop.load(Ordering::Relaxed);
    let stats = result.map_err(|e| e.to_string())?;
    let wall = started.elapsed().as_secs_f64();
    eprintln!(
        "amber robotd: {} after {wall:.2} s: {} cycles ({:.1} Hz), {} late (max {:.2} ms); peer {}",
        if interrupted { "interrupted" } else { "done" },
        stats.cycles,
        stats.cycles as f64 / wall,
        stats.late_cycles,
        stats.max_lateness * 1e3,
        stats.peer.map(|p| p.to_string()).unwrap_or_else(|| "none".into())
    );
    eprintln!("  from the driver: {}", stats.rx);
    eprintln!(
        "  commands accepted {} (stale {}), states sent {}, datagrams sent {}, comm timeouts {}, e-stops {}",
        stats.commands_accepted,
        stats.commands_stale,
        stats.states_sent,
        stats.tx_datagrams,
        stats.comm_timeouts,
        stats.estops
    );
    eprintln!(
        "  pairings {}, datagrams from other addresses while paired {} (last from {}), authentication failures {}, \
         commands with a stale robot-time stamp {}",
        stats.pairings,
        stats.foreign,
        stats.last_foreign.map(|p| p.to_string()).unwrap_or_else(|| "none".into()),
        stats.auth_failures,
        stats.stale_stamps
    );
    if stats.other_joint_count > 0 {
        eprintln!(
            "  valid datagrams of a robot of another joint count {} (the last of {} joints; this robot has {NJ})",
            stats.other_joint_count,
            stats.other_joints.unwrap_or(0)
        );
    }
    eprintln!("  injected robot -> driver {:?}", stats.injected_tx);
    eprintln!("  injected driver -> robot {:?}", stats.injected_rx);
    if let Some(Err(e)) = &stats.realtime {
        eprintln!("  no real-time priority: {e}");
    }
    if let Some(mut l) = logger.take() {
        let s = l.finish().map_err(|e| e.to_string())?;
        eprintln!("  log {}: {} messages, {} dropped, {} bytes", s.path.display(), s.messages, s.dropped, s.file_bytes);
    }
    Ok(())
}
