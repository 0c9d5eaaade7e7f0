//! The driver of a planar biped (AMBER-3M's by default): robot interface, backends, low-level
//! control, estimation, safety, logs.
//!
//! This crate is what runs the whole-body MPC on a robot: the simulated one (MuJoCo, through the
//! `mujoco-rs` bindings to `libmujoco.so` 3.17.0) or the real one. It may depend on `models`
//! (robot description, planar dynamics) and `mpc-runtime`, never on `gait-synth` (or Ipopt): the
//! driver must build and run on a machine that has no gait-synthesis tool chain.
//!
//! Conventions (the project's, shared with `models`): sagittal plane x forward / z up, each joint
//! about +y or -y (its axis sign); generalized coordinates `q = (x, z, pitch, leg 0's joints from
//! the hip down, leg 1's)`: AMBER-3M's `(x, z, pitch, left_hip, left_knee, right_hip,
//! right_knee)` (d = 7), `qdot` their time derivatives. Joint vectors (`[f64; NJ]`) are in the
//! model's joint order ([`JOINT_NAMES`] for AMBER-3M). The robot interface, sensor models,
//! estimator, contact detector, safety layer, control law, the driver's loop and its planners,
//! its logs, the MuJoCo robot and the network robot (its protocol, `UdpRobot<NJ>`,
//! `RobotServer<R, NJ>`) are generic over the sizes (`NJ`, `NQ = NJ + 3`, ...) with AMBER-3M's as
//! defaults (`new()` / `connect()` build AMBER-3M's, `with_sizes()` / `connect_sized()` any
//! other); the nominal robot (the Poincare map's and Table I's closed loop) and the campaigns are
//! AMBER-3M's size.
//!
//! Modules:
//! - [`robot`]: the [`Robot`] trait every backend implements (sensor sample in, joint torques out,
//!   enable / disable, fault state, one control cycle).
//! - [`sensors`]: what the robot's sensors do to the truth: encoder quantization, Gaussian noise
//!   (seeded, deterministic), latency.
//! - [`backends`]: the robot backends; [`backends::mujoco`] (feature `mujoco`, on by default) is the
//!   simulated AMBER-3M over `models/amber3m.xml`.
//! - [`net`]: the network transport: a documented UDP protocol, [`net::UdpRobot`] (driver
//!   side) and [`net::RobotServer`] (robot side, in front of any robot), for any joint count.
//! - [`log`]: MCAP logs in Foxglove's schemas (the SDK's protobuf messages for the 3D view and
//!   the events, JSON with JSON Schemas for the rest; background writer), the live view
//!   (feature `live`: the SDK's WebSocket server), and reading them back.
//! - [`contact`]: which feet are on the ground, from the measured state (kinematics and the
//!   contact forces of eq. 12): the estimator's contact, and the touchdown events that re-time
//!   the MPC's contact schedule.
//! - [`estimator`]: base position and velocity from the IMU and stance-leg kinematics (Kalman
//!   filtered); the estimated state feeds the MPC and the controller.
//! - [`control`]: the 1 kHz low-level controller of eq. 23 (plan at the current time, eq. 14
//!   feed-forward, joint PD, friction compensation, optional Riccati feedback, saturation).
//! - [`safety`]: between controller and robot: saturation, soft position limits, speed limit,
//!   plan watchdog (hold, safe stop), communication loss, e-stop; faults latch until reset.
//! - [`hzd_pd`]: the "HZD + PD" controller of Table II (the gait's virtual constraints on a
//!   state-based phase, joint PD, no MPC) as a planner the driver runs like the MPC.
//! - [`driver`]: the loop (Fig. 3), generic over robot, [`clock`] (lock-step simulated or wall)
//!   and [`planner`] (MPC in the loop or in its own thread); it re-exports both.
//! - [`poincare`]: the Poincare map of the MPC closed loop itself (perturbed step-to-step map of
//!   the nominal closed loop); [`bench`](mod@bench): Table I's benchmark on the nominal closed
//!   loop. Every closed loop of the project runs through the [`driver`].
//! - [`campaign`] (feature `mujoco`): the randomized robustness campaign (`amber eval robust`)
//!   and the MuJoCo trial machinery the evaluations share.
//! - [`realtime`]: the threads' real-time policies (`SCHED_FIFO` for the control thread, the
//!   MPC's below or normal, memory locked), applied where permitted and reported.
//! - [`error`]: typed errors; nothing in this crate panics on bad input.

pub mod backends;
pub mod bench;
#[cfg(feature = "mujoco")]
pub mod campaign;
pub mod clock;
pub mod contact;
pub mod control;
pub mod driver;
pub mod error;
pub mod estimator;
pub mod hzd_pd;
pub mod imu_calibration;
pub mod log;
pub mod net;
pub mod planner;
pub mod poincare;
pub mod realtime;
pub mod robot;
pub mod safety;
pub mod sensors;
#[cfg(test)]
mod test_robots;

pub use error::RobotError;
pub use robot::{Fault, Robot, RobotMode, SensorSample, JOINT_NAMES, NQ, NUM_JOINTS};

#[cfg(feature = "mujoco")]
pub use backends::mujoco::{
    ContactParams, Integrator, MjcfNames, MujocoConfig, MujocoDynamics, MujocoError, MujocoRobot, Push, TorqueStats,
};
