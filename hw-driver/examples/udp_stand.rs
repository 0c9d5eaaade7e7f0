//! A minimal driver over the network: connect to `amber robotd` (or any robot speaking the
//! protocol), enable, hold the standing pose of robotd's default start with a joint PD, print
//! the link statistics.
//!
//! ```sh
//! amber robotd --listen 127.0.0.1:9870 --drop 0.1 &
//! cargo run -p hw-driver --example udp_stand -- 127.0.0.1:9870 2.0
//! ```

use std::time::{Duration, Instant};

use hw_driver::net::{UdpConfig, UdpRobot};
use hw_driver::{Robot, RobotError};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let addr = args.next().ok_or("usage: udp_stand HOST:PORT [SECONDS]")?.parse()?;
    let secs: f64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(2.0);
    let mut robot = UdpRobot::connect(UdpConfig::new(addr))?;
    // The joint angles robotd starts with: hold them.
    let q0 = robot.read_sample()?.joint_pos;
    robot.enable()?;
    let (kp, kd) = (800.0, 40.0);
    let start = Instant::now();
    let mut stale = 0u64;
    while start.elapsed() < Duration::from_secs_f64(secs) {
        match robot.read_sample() {
            Ok(s) => {
                let tau: [f64; 4] = std::array::from_fn(|j| kp * (q0[j] - s.joint_pos[j]) - kd * s.joint_vel[j]);
                robot.write_torques(&tau)?;
            }
            Err(RobotError::StaleState { .. }) => stale += 1,
            Err(e) => return Err(e.into()),
        }
        robot.wait_next_cycle()?;
    }
    robot.disable()?;
    let l = robot.link_stats();
    println!("mode {:?}, fault {:?}, stale reads {stale}", robot.mode(), robot.fault());
    println!("from the robot: {}", l.rx);
    println!(
        "states {} commands {} heartbeats {}; heartbeat RTT median {:.0} us (n = {}), command -> state median {:.0} us",
        l.states,
        l.commands_sent,
        l.heartbeats_sent,
        l.heartbeat_rtt.median * 1e6,
        l.heartbeat_rtt.count,
        l.command_to_state.median * 1e6
    );
    Ok(())
}
