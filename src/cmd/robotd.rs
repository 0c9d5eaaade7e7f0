//! `amber robotd`: the robot side of the network protocol (hw_driver::net) in front of the
//! simulated robot (MuJoCo; AMBER-3M by default, any planar point-foot biped of the model loader
//! by `--urdf`/`--model` with its MJCF), so that the whole hardware path runs on one machine:
//! `amber robotd --listen 127.0.0.1:PORT` here, a driver with `UdpRobot` (`amber run --robot
//! udp://127.0.0.1:PORT`) there. The datagrams carry the robot's joint count (`hw_driver::net`,
//! "Joint counts"); a driver of another joint count is refused.
//!
//! The robot starts standing in double support (hip height `--stand-height`, feet at
//! +-`--half-step`; for a leg of other than two joints see [`split_pose`]), disabled, and the simulation waits for the driver's first enable (frozen
//! in the start pose, as a real robot hangs on its gantry; `--no-freeze` lets it run, and
//! collapse with its motors off, from the start). Ctrl-C stops it cleanly (and finishes
//! `--log`); a second Ctrl-C ends it at once.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use clap::Args;
use hw_driver::log::{ContactRecord, EventRecord, LogHandle, McapLogger, StateRecord};
use hw_driver::net::{CycleInfo, FaultInjection, RobotServer, ServerConfig};
use hw_driver::{MujocoRobot, Robot, SensorSample, NUM_JOINTS};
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
    /// saturated), /contact_forces (MuJoCo's), /events. AMBER-3M's joint count only (the log's
    /// /state record has four joints).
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
        if let Some(s) = r.read_sample().ok().as_ref().and_then(amber3m_sample) {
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

/// The sample as AMBER-3M's (the log's /state record has its four joints); `None` for a robot
/// of another joint count (`--log` is refused for those).
fn amber3m_sample<const NJ: usize>(s: &SensorSample<NJ>) -> Option<SensorSample> {
    (NJ == NUM_JOINTS).then(|| SensorSample {
        stamp: s.stamp,
        joint_pos: std::array::from_fn(|j| s.joint_pos[j]),
        joint_vel: std::array::from_fn(|j| s.joint_vel[j]),
        torso_pitch: s.torso_pitch,
        torso_pitch_rate: s.torso_pitch_rate,
    })
}

/// The standing pose of a robot of `NQ` coordinates (other than AMBER-3M's two joints per leg,
/// which `campaign::controllers::standing_pose` places by its closed-form leg IK): base at x 0,
/// torso upright, each leg's second joint bent (with the sign its limits allow; no such joint
/// for one joint per leg), its other joints straight, its first joint turned (Newton's method
/// on the forward kinematics) until the foot is at x = +`half_step` (leg 0) or -`half_step`
/// (leg 1), and the base lowered until the lower foot is on the ground (z = 0). The bend is the
/// one that gives the base height `height` (bisection: the height falls as the legs bend); with
/// one joint per leg the height is what the split leaves (`height` is then `None`). Returns the
/// pose, or why there is none.
pub fn split_pose<const NQ: usize>(model: &Model, half_step: f64, height: Option<f64>) -> Result<[f64; NQ], String> {
    use models::kinematics::forward_kinematics;
    let n = (NQ - 3) / 2;
    let pose = |bend: f64| -> Result<[f64; NQ], String> {
        let mut q = [0.0; NQ];
        for (j, jt) in model.joints.iter().enumerate() {
            let b = if jt.upper >= bend { bend } else { -bend };
            q[3 + j] = if j % n == 1 { b.clamp(jt.lower, jt.upper) } else { 0.0f64.clamp(jt.lower, jt.upper) };
        }
        for (leg, target) in [(0, half_step), (1, -half_step)] {
            let first = 3 + leg * n;
            let dx = |q: &[f64; NQ]| forward_kinematics(model, q).feet[leg][0] - target;
            for _ in 0..50 {
                let f = dx(&q);
                if f.abs() < 1e-12 {
                    break;
                }
                let mut qh = q;
                qh[first] += 1e-7;
                let slope = (dx(&qh) - f) / 1e-7;
                if slope.abs() < 1e-9 {
                    break;
                }
                q[first] -= f / slope;
            }
            if dx(&q).abs() > 1e-9 {
                return Err(format!("leg {leg} cannot put its foot at x = {target:+} m"));
            }
        }
        let kin = forward_kinematics(model, &q);
        q[1] = -kin.feet[0][1].min(kin.feet[1][1]);
        Ok(q)
    };
    let Some(height) = height else { return pose(0.0) };
    if n < 2 {
        return Err(format!("--stand-height is not free for a leg of {n} joint: the split sets it"));
    }
    // The bend joint's range in the direction it bends.
    let jt = &model.joints[1];
    let most = if jt.upper > 0.0 { jt.upper } else { -jt.lower };
    let (straight, bent) = (pose(0.0)?[1], pose(most)?[1]);
    if !(bent..=straight).contains(&height) {
        return Err(format!(
            "a stand height of {height} m is out of reach: {bent:.3} to {straight:.3} m at a split of +-{half_step} m"
        ));
    }
    let (mut lo, mut hi) = (0.0, most);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if pose(mid)?[1] > height {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    pose(0.5 * (lo + hi))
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
    if NJ != NUM_JOINTS && a.log.is_some() {
        return Err(format!(
            "--log is for robots of {NUM_JOINTS} joints (the log's /state record is AMBER-3M's); this robot has {NJ}"
        ));
    }
    let cfg = a.model.mujoco_config(a.mjcf.as_deref(), &model)?;
    let mut robot = MujocoRobot::<NQ, NJ>::with_sizes(cfg).map_err(|e| e.to_string())?;
    hw_driver::backends::consistency::check_mjcf(robot.config(), &model).map_err(|e| e.to_string())?;
    let rs = a.model.settings(&model)?;
    let half_step = a.half_step.unwrap_or(rs.server_foot_split);
    let q0: [f64; NQ] = if NQ == 7 {
        let stand_height = a.stand_height.unwrap_or(rs.stand_height);
        let q = hw_driver::campaign::controllers::standing_pose(&model, half_step, stand_height)?;
        std::array::from_fn(|i| q[i])
    } else {
        // One joint per leg: the split sets the height; otherwise the robot's (or the given) one.
        let height = if NJ >= 4 { Some(a.stand_height.unwrap_or(rs.stand_height)) } else { a.stand_height };
        split_pose::<NQ>(&model, half_step, height)?
    };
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

#[cfg(test)]
mod tests {
    use super::*;
    use models::kinematics::{foot_position, forward_kinematics};

    fn test_robot(name: &str) -> Model {
        Model::from_urdf_file(format!("{}/models/tests/{name}.urdf", env!("CARGO_MANIFEST_DIR"))).unwrap()
    }

    /// The heron's pose at its settings' stand height and split: that base height, both feet on
    /// the ground at +-half step, torso upright, the joints within their limits, the knees bent
    /// alike; the compass's: the height the split leaves, a given one refused, as is a height out
    /// of reach.
    #[test]
    fn the_split_pose_of_another_leg_length_stands_on_both_feet_at_the_split() {
        let heron = test_robot("heron");
        let rs = models::robot_settings::RobotSettings::load(&heron, None).unwrap();
        let (h, half) = (rs.stand_height, rs.server_foot_split);
        let q = split_pose::<9>(&heron, half, Some(h)).unwrap();
        assert!((q[1] - h).abs() < 1e-9, "base at {} m, wanted {h}", q[1]);
        assert_eq!((q[0], q[2]), (0.0, 0.0));
        let kin = forward_kinematics(&heron, &q);
        for (leg, x) in [(0, half), (1, -half)] {
            let f = foot_position(&kin, leg);
            assert!((f[0] - x).abs() < 1e-9 && f[1].abs() < 1e-9, "foot {leg}: {f:?}");
        }
        let (lo, hi) = heron.position_limits::<9>();
        assert!((3..9).all(|j| (lo[j]..=hi[j]).contains(&q[j])), "{q:?}");
        assert!(q[4] > 0.1 && q[4] == q[7], "knees {} {}", q[4], q[7]);
        let e = split_pose::<9>(&heron, half, Some(2.0 * h)).unwrap_err();
        assert!(e.contains("out of reach"), "{e}");

        let compass = test_robot("compass");
        let q = split_pose::<5>(&compass, 0.1, None).unwrap();
        let kin = forward_kinematics(&compass, &q);
        let f = [foot_position(&kin, 0), foot_position(&kin, 1)];
        assert!((f[0][0] - 0.1).abs() < 1e-9 && (f[1][0] + 0.1).abs() < 1e-9, "{f:?}");
        assert!(f[0][1].abs() < 1e-9 && f[1][1].abs() < 1e-9, "{f:?}");
        assert!(split_pose::<5>(&compass, 0.1, Some(0.7)).unwrap_err().contains("the split sets it"));
    }
}
