//! The simulated robot: [`MujocoRobot`] implements [`Robot`] (see the module doc of
//! [`super`] for the timing of a step). It is generic over the robot's size (`NQ` coordinates,
//! `NJ = NQ - 3` joints; AMBER-3M's by default): [`MujocoRobot::new`] builds AMBER-3M's size,
//! [`MujocoRobot::with_sizes`] any other the MJCF has.

use std::fmt;
use std::sync::Arc;

use mujoco_rs::prelude::{MjData, MjModel, MjtWarning};

use crate::error::RobotError;
use crate::robot::{Fault, Motors, Robot, RobotMode, SensorSample, NQ as AMBER_NQ, NUM_JOINTS};
use crate::sensors::{ActuationDelay, SensorModel};

use super::{
    check_state, load_model, substeps, Integrator, Layout, MujocoConfig, MujocoDynamics, MujocoError, STATE_BOUND,
};

/// A push: a constant force on the torso over `[start, start + duration)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Push {
    /// World-frame force (N): (x, z).
    pub force: [f64; 2],
    /// Start time (s, simulation time); rounded to the nearest step.
    pub start: f64,
    /// Duration (s); rounded to a whole number of steps (at least one).
    pub duration: f64,
    /// Point of application in the torso frame (x, z; m, origin at the hip axis); `None` = the
    /// torso's centre of mass (a pure force). Elsewhere the push also carries the moment
    /// `r x F` about the torso COM.
    pub point: Option<[f64; 2]>,
}

#[derive(Clone, Copy, Debug)]
struct ScheduledPush {
    force: [f64; 2],
    /// Application point minus torso COM, torso frame (x, z).
    arm: [f64; 2],
    first_step: u64,
    end_step: u64,
}

/// Torque bookkeeping of a run (since the last reset). Requested = as written, applied = after
/// saturation to the torque limits.
#[derive(Clone, Debug, PartialEq)]
pub struct TorqueStats<const NJ: usize = NUM_JOINTS> {
    /// Largest |requested torque| per joint (N m).
    pub peak_requested: [f64; NJ],
    /// Largest |applied torque| per joint (N m).
    pub peak_applied: [f64; NJ],
    /// Number of accepted writes that were saturated, per joint.
    pub saturated_writes: [u64; NJ],
    /// Number of accepted writes.
    pub writes: u64,
    /// Number of simulated steps.
    pub steps: u64,
}

impl<const NJ: usize> Default for TorqueStats<NJ> {
    fn default() -> Self {
        TorqueStats {
            peak_requested: [0.0; NJ],
            peak_applied: [0.0; NJ],
            saturated_writes: [0; NJ],
            writes: 0,
            steps: 0,
        }
    }
}

/// The contact and integration parameters in force: state them beside every closed-loop result.
#[derive(Clone, Debug, PartialEq)]
pub struct ContactParams {
    /// Effective contact solref of foot-floor pairs (solmix-weighted mix, as MuJoCo mixes).
    pub solref: [f64; 2],
    /// Effective contact solimp.
    pub solimp: [f64; 5],
    /// Sliding friction coefficient (max of the pair, as MuJoCo combines).
    pub friction: f64,
    /// Foot sphere radius (m).
    pub foot_radius: f64,
    /// Friction cone: "pyramidal" or "elliptic".
    pub cone: &'static str,
    /// impratio (friction-to-normal impedance ratio).
    pub impratio: f64,
    /// Timestep (s).
    pub timestep: f64,
    /// Integrator.
    pub integrator: Option<Integrator>,
    /// Gravity (m/s^2, positive down).
    pub gravity: f64,
}

impl fmt::Display for ContactParams {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "MuJoCo contact solref=({}, {}) solimp=({}, {}, {}, {}, {}) mu={} foot_r={} m cone={} \
             impratio={} dt={} s integrator={} g={}",
            self.solref[0],
            self.solref[1],
            self.solimp[0],
            self.solimp[1],
            self.solimp[2],
            self.solimp[3],
            self.solimp[4],
            self.friction,
            self.foot_radius,
            self.cone,
            self.impratio,
            self.timestep,
            self.integrator.map(Integrator::name).unwrap_or("?"),
            self.gravity
        )
    }
}

/// The simulated robot of `NQ` coordinates and `NJ` joints (AMBER-3M's by default). See the
/// module doc.
pub struct MujocoRobot<const NQ: usize = AMBER_NQ, const NJ: usize = NUM_JOINTS> {
    data: MjData<Arc<MjModel>>,
    scratch: MujocoDynamics,
    cfg: MujocoConfig,
    ids: Layout,
    /// Hip height with every angle zero and the feet on the floor (m).
    straight_height: f64,
    /// The control period (s), `substeps` MuJoCo timesteps.
    dt: f64,
    substeps: u32,
    t0: f64,
    /// Control cycles since the last reset.
    steps: u64,
    limits: [[f64; 2]; NJ],
    stats: TorqueStats<NJ>,
    /// Mode, fault and the (clipped) torque command.
    motors: Motors<NJ>,
    pushes: Vec<ScheduledPush>,
    torso_com: [f64; 2],
    sensors: SensorModel<NJ>,
    actuation: ActuationDelay<NJ>,
    cycles_since_command: u64,
    warnings_seen: [i32; 3],
    /// Set when the simulation diverged; cleared by `set_state` / `reset`.
    needs_state: bool,
}

impl MujocoRobot {
    /// AMBER-3M's size of [`MujocoRobot::with_sizes`] (two joints per leg).
    pub fn new(cfg: MujocoConfig) -> Result<Self, MujocoError> {
        Self::with_sizes(cfg)
    }
}

impl<const NQ: usize, const NJ: usize> MujocoRobot<NQ, NJ> {
    /// Load the model, apply the configuration, and start disabled, at time 0, in
    /// [`MujocoRobot::default_q`] at rest; the MJCF must have `NQ` coordinates
    /// (`MujocoRobot::<NQ, NJ>::with_sizes`).
    pub fn with_sizes(cfg: MujocoConfig) -> Result<Self, MujocoError> {
        const { assert!(NQ == NJ + 3, "q is (x, z, pitch, joints)") };
        let (model, ids) = load_model(&cfg)?;
        if ids.nq() != NQ {
            return Err(MujocoError::ModelStructure(format!(
                "the simulated robot was built for {NQ} coordinates ({} joints per leg); this MJCF has {}",
                NJ / 2,
                ids.nq()
            )));
        }
        let sensors = SensorModel::<NJ>::with_sizes(cfg.sensors.clone()).map_err(MujocoError::InvalidConfig)?;
        let actuation = ActuationDelay::<NJ>::with_sizes(cfg.sensors.actuation_latency_cycles);
        let mut scratch = MujocoDynamics::from_model(model.clone(), ids)?;
        let straight_height = -scratch.foot_positions(&[0.0; NQ])?[0][1];
        let (dt, substeps) = substeps(model.opt().timestep, cfg.control_period)?;
        let mut limits = [[0.0; 2]; NJ];
        for (j, l) in limits.iter_mut().enumerate() {
            *l = model.actuator_ctrlrange()[ids.actuators()[j]];
        }
        let ipos = model.body_ipos()[ids.torso];
        let torso_com = [ipos[0], ipos[2]];
        let data = MjData::try_new(model).map_err(|e| MujocoError::Mujoco(e.to_string()))?;
        let mut robot = MujocoRobot {
            data,
            scratch,
            cfg,
            ids,
            straight_height,
            dt,
            substeps,
            t0: 0.0,
            steps: 0,
            limits,
            stats: TorqueStats::default(),
            motors: Motors::<NJ>::default(),
            pushes: Vec::new(),
            torso_com,
            actuation,
            sensors,
            cycles_since_command: 0,
            warnings_seen: [0; 3],
            needs_state: false,
        };
        let q = robot.default_q();
        robot.reset(&q, &[0.0; NQ])?;
        Ok(robot)
    }

    /// Standing straight with both feet at x = 0 on the floor: hip at z = thigh + shin length
    /// (foot 0's, from the MJCF), all angles zero.
    pub fn default_q(&self) -> [f64; NQ] {
        let mut q = [0.0; NQ];
        q[1] = self.straight_height;
        q
    }

    /// The configuration in force.
    pub fn config(&self) -> &MujocoConfig {
        &self.cfg
    }

    /// The MuJoCo model (read-only).
    pub fn mj_model(&self) -> &MjModel {
        self.data.model()
    }

    /// The MuJoCo data (read-only), for logs and tests.
    pub fn mj_data(&self) -> &MjData<Arc<MjModel>> {
        &self.data
    }

    /// The control cycle (s), integrated in [`MujocoRobot::substeps`] MuJoCo steps.
    pub fn timestep(&self) -> f64 {
        self.dt
    }

    /// MuJoCo steps per control cycle (the control period over the MJCF's timestep).
    pub fn substeps(&self) -> u32 {
        self.substeps
    }

    /// Simulation time (s): `t0 + steps * dt` (no accumulated rounding).
    pub fn time(&self) -> f64 {
        self.t0 + self.steps as f64 * self.dt
    }

    /// Steps taken since the last reset.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Start over: time 0, state `(q, qdot)`, disabled, no fault, no pushes, zero command,
    /// cleared torque statistics and sensor history.
    pub fn reset(&mut self, q: &[f64; NQ], qdot: &[f64; NQ]) -> Result<(), MujocoError> {
        check_state(q, qdot)?;
        self.data.reset();
        self.t0 = 0.0;
        self.steps = 0;
        self.motors.mode = RobotMode::Disabled;
        self.motors.fault = None;
        self.pushes.clear();
        self.motors.command = [0.0; NJ];
        self.stats = TorqueStats::default();
        self.cycles_since_command = 0;
        self.actuation.reset();
        self.set_state(q, qdot)
    }

    /// Replace the state (time, mode, pushes and command are kept; the sensor history starts
    /// again from this state).
    pub fn set_state(&mut self, q: &[f64; NQ], qdot: &[f64; NQ]) -> Result<(), MujocoError> {
        check_state(q, qdot)?;
        self.ids.set_q(q, self.data.qpos_mut());
        self.ids.set_qdot(qdot, self.data.qvel_mut());
        self.data.qacc_warmstart_mut().fill(0.0);
        self.data.xfrc_applied_mut().iter_mut().for_each(|w| *w = [0.0; 6]);
        let t = self.time();
        self.data.set_time(t);
        self.data.forward();
        self.warnings_seen = self.warning_counts();
        self.needs_state = false;
        self.sensors.reset(t, q, qdot);
        Ok(())
    }

    fn warning_counts(&self) -> [i32; 3] {
        let w = self.data.warning();
        [
            w[MjtWarning::mjWARN_BADQACC as usize].number,
            w[MjtWarning::mjWARN_BADQPOS as usize].number,
            w[MjtWarning::mjWARN_BADQVEL as usize].number,
        ]
    }

    /// Advance one control cycle ([`MujocoRobot::substeps`] MuJoCo steps under the same
    /// command and pushes). Fails only when the simulation has diverged
    /// ([`Fault::SimulationDiverged`]; reset or set a state, then clear the fault).
    pub fn step(&mut self) -> Result<(), RobotError> {
        if self.needs_state {
            let f = self.motors.fault.clone().unwrap_or(Fault::Backend("simulation diverged".into()));
            return Err(RobotError::Faulted(f));
        }
        if self.motors.mode == RobotMode::Enabled {
            self.cycles_since_command += 1;
            if let Some(n) = self.cfg.command_timeout_cycles {
                if self.cycles_since_command > n {
                    self.set_fault(Fault::CommandTimeout { time: self.time(), cycles: self.cycles_since_command });
                }
            }
        }
        let ctrl = self.motors.acting();
        let ctrl = self.actuation.apply(ctrl);
        let out = self.data.ctrl_mut();
        for (j, &a) in self.ids.actuators().iter().enumerate() {
            out[a] = ctrl[j];
        }
        let wrench = self.push_wrench(self.steps);
        self.data.xfrc_applied_mut()[self.ids.torso] = wrench;

        for _ in 0..self.substeps {
            self.data.step();
        }
        self.steps += 1;
        self.stats.steps += 1;
        let t = self.time();
        self.data.set_time(t);
        self.pushes.retain(|p| p.end_step > self.steps);

        if let Some(detail) = self.divergence() {
            let fault = Fault::SimulationDiverged { time: t, detail };
            self.needs_state = true;
            self.set_fault(fault.clone());
            return Err(RobotError::Faulted(fault));
        }
        // Kinematics at the new state (mj_step leaves them at the state before integration).
        self.data.forward_kinematics();
        let (q, qdot) = (self.q(), self.qdot());
        self.sensors.measure(t, &q, &qdot);
        Ok(())
    }

    /// Advance `n` steps (stops at the first error).
    pub fn step_n(&mut self, n: u64) -> Result<(), RobotError> {
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    fn divergence(&mut self) -> Option<String> {
        let seen = self.warning_counts();
        let names = ["BADQACC", "BADQPOS", "BADQVEL"];
        for k in 0..3 {
            if seen[k] > self.warnings_seen[k] {
                self.warnings_seen = seen;
                return Some(format!("MuJoCo warning {} (MuJoCo reset the data)", names[k]));
            }
        }
        let bad = |v: &f64| !(v.is_finite() && v.abs() < STATE_BOUND);
        if self.data.qpos().iter().any(bad) || self.data.qvel().iter().any(bad) {
            return Some("non-finite or exploding state".into());
        }
        None
    }

    fn set_fault(&mut self, fault: Fault) {
        if self.motors.fault.is_none() {
            self.motors.fault = Some(fault);
        }
        self.motors.mode = RobotMode::Faulted;
        self.motors.command = [0.0; NJ];
    }

    fn push_wrench(&self, step: u64) -> [f64; 6] {
        let mut w = [0.0; 6];
        let pitch = self.data.qpos()[self.ids.qpos[2]];
        let (s, c) = pitch.sin_cos();
        for p in &self.pushes {
            if step >= p.first_step && step < p.end_step {
                let [fx, fz] = p.force;
                // Lever arm in the world: rotation about +y maps (x, z) to
                // (c x + s z, -s x + c z).
                let rx = c * p.arm[0] + s * p.arm[1];
                let rz = -s * p.arm[0] + c * p.arm[1];
                w[0] += fx;
                w[2] += fz;
                w[4] += rz * fx - rx * fz; // (r x F)_y
            }
        }
        w
    }

    /// Push the torso with `force` (world x, z; N) at its COM for `duration` seconds from now.
    pub fn push(&mut self, force: [f64; 2], duration: f64) -> Result<(), MujocoError> {
        self.schedule_push(Push { force, start: self.time(), duration, point: None })
    }

    /// Schedule a push. Its steps: from `round((start - t0) / dt)` for `round(duration / dt)`
    /// steps, so its impulse is exactly `force * steps * dt`.
    pub fn schedule_push(&mut self, push: Push) -> Result<(), MujocoError> {
        let bad = |s: String| MujocoError::InvalidPush(s);
        if !push.force.iter().all(|f| f.is_finite()) {
            return Err(bad(format!("force {:?} is not finite", push.force)));
        }
        if !(push.start.is_finite() && push.duration.is_finite() && push.duration > 0.0) {
            return Err(bad(format!("start {} / duration {} invalid", push.start, push.duration)));
        }
        let first = ((push.start - self.t0) / self.dt).round();
        if first < self.steps as f64 {
            return Err(bad(format!("start {} s is in the past (now {} s)", push.start, self.time())));
        }
        let n = (push.duration / self.dt).round();
        if n < 1.0 {
            return Err(bad(format!("duration {} s is shorter than half a step", push.duration)));
        }
        if first + n > 1e15 {
            return Err(bad("push too far in the future or too long".into()));
        }
        let point = push.point.unwrap_or(self.torso_com);
        if !point.iter().all(|v| v.is_finite()) {
            return Err(bad(format!("point {point:?} is not finite")));
        }
        let arm = [point[0] - self.torso_com[0], point[1] - self.torso_com[1]];
        let first_step = first as u64;
        self.pushes.push(ScheduledPush { force: push.force, arm, first_step, end_step: first_step + n as u64 });
        Ok(())
    }

    /// Cancel every push.
    pub fn clear_pushes(&mut self) {
        self.pushes.clear();
    }

    /// The push force (x, z) that acts during the next step.
    pub fn push_force(&self) -> [f64; 2] {
        let w = self.push_wrench(self.steps);
        [w[0], w[2]]
    }

    // ---- ground truth ----

    /// Full `q` (x, z, pitch, joints).
    pub fn q(&self) -> [f64; NQ] {
        self.ids.q(self.data.qpos())
    }

    /// Full `qdot`.
    pub fn qdot(&self) -> [f64; NQ] {
        self.ids.qdot(self.data.qvel())
    }

    /// World (x, z) of the foot points (shin ends = sphere centres), left then right.
    pub fn foot_positions(&self) -> [[f64; 2]; 2] {
        let xs = self.data.site_xpos();
        let mut out = [[0.0; 2]; 2];
        for (k, &s) in self.ids.foot_sites.iter().enumerate() {
            if let Some(p) = xs.get(s) {
                out[k] = [p[0], p[2]];
            }
        }
        out
    }

    /// Whole-robot centre of mass, world (x, z).
    pub fn com(&self) -> [f64; 2] {
        let c = self.data.subtree_com().get(self.ids.torso).copied().unwrap_or([0.0; 3]);
        [c[0], c[2]]
    }

    /// Ground reaction force on each foot, world frame (x, z; N), left then right: the sum over
    /// that foot's contacts of the force the constraint solver applied during the last step.
    pub fn foot_contact_forces(&self) -> [[f64; 2]; 2] {
        let mut out = [[0.0; 2]; 2];
        for (i, c) in self.data.contact().iter().enumerate() {
            if c.exclude != 0 {
                continue; // in the margin gap, not a constraint
            }
            for (k, &g) in self.ids.foot_geoms.iter().enumerate() {
                let sign = if c.geom2 == g as i32 {
                    1.0
                } else if c.geom1 == g as i32 {
                    -1.0
                } else {
                    continue;
                };
                let Ok(f) = self.data.try_contact_force(i) else {
                    continue;
                };
                // Contact frame rows: normal (from geom1 to geom2), tangent 1, tangent 2; the
                // force on geom2 in the world is frame^T f.
                let fr = &c.frame;
                for (axis, out_k) in [(0usize, 0usize), (2, 1)] {
                    out[k][out_k] += sign * (f[0] * fr[axis] + f[1] * fr[3 + axis] + f[2] * fr[6 + axis]);
                }
            }
        }
        out
    }

    /// Whether each foot has a contact (left, right).
    pub fn foot_in_contact(&self) -> [bool; 2] {
        let mut out = [false; 2];
        for c in self.data.contact().iter().filter(|c| c.exclude == 0) {
            for (k, &g) in self.ids.foot_geoms.iter().enumerate() {
                if c.geom1 == g as i32 || c.geom2 == g as i32 {
                    out[k] = true;
                }
            }
        }
        out
    }

    /// Total mass (kg).
    pub fn total_mass(&self) -> f64 {
        self.data.model().body_mass().iter().sum()
    }

    /// Gravity (m/s^2, positive down).
    pub fn gravity(&self) -> f64 {
        -self.data.model().opt().gravity[2]
    }

    /// `D(q)` at the current state (MuJoCo's, armature included).
    pub fn mass_matrix(&mut self) -> [[f64; NQ]; NQ] {
        let q = self.q();
        self.scratch.mass_matrix(&q).unwrap_or([[f64::NAN; NQ]; NQ])
    }

    /// `h(q, qdot)` at the current state (MuJoCo's `qfrc_bias`).
    pub fn bias_forces(&mut self) -> [f64; NQ] {
        let (q, v) = (self.q(), self.qdot());
        self.scratch.bias_forces(&q, &v).unwrap_or([f64::NAN; NQ])
    }

    /// Whole-robot linear momentum (x, z; kg m/s): rows x and z of `D(q) qdot`.
    pub fn linear_momentum(&mut self) -> [f64; 2] {
        let m = self.mass_matrix();
        let v = self.qdot();
        let row = |r: usize| (0..NQ).map(|c| m[r][c] * v[c]).sum::<f64>();
        [row(0), row(1)]
    }

    /// Torque limits (ctrlrange) per joint, [min, max] (N m).
    pub fn torque_limits(&self) -> [[f64; 2]; NJ] {
        self.limits
    }

    /// The torques acting now (saturated; zero unless enabled).
    pub fn applied_torques(&self) -> [f64; NJ] {
        if self.motors.mode == RobotMode::Enabled {
            self.motors.command
        } else {
            [0.0; NJ]
        }
    }

    /// Torque statistics since the last reset (peak torques against the limits).
    pub fn torque_stats(&self) -> &TorqueStats<NJ> {
        &self.stats
    }

    /// Contact and integration parameters in force.
    pub fn contact_params(&self) -> ContactParams {
        let m = self.data.model();
        let (a, b) = (self.ids.floor, self.ids.foot_geoms[0]);
        let (ma, mb) = (m.geom_solmix()[a], m.geom_solmix()[b]);
        let wa = if ma + mb > 0.0 { ma / (ma + mb) } else { 0.5 };
        let mix = |x: f64, y: f64| wa * x + (1.0 - wa) * y;
        let (sa, sb) = (m.geom_solref()[a], m.geom_solref()[b]);
        let (ia, ib) = (m.geom_solimp()[a], m.geom_solimp()[b]);
        let mut solimp = [0.0; 5];
        for (k, v) in solimp.iter_mut().enumerate() {
            *v = mix(ia[k], ib[k]);
        }
        let opt = m.opt();
        ContactParams {
            solref: [mix(sa[0], sb[0]), mix(sa[1], sb[1])],
            solimp,
            friction: m.geom_friction()[a][0].max(m.geom_friction()[b][0]),
            foot_radius: m.geom_size()[b][0],
            cone: if opt.cone == 1 { "elliptic" } else { "pyramidal" },
            impratio: opt.impratio,
            timestep: opt.timestep,
            integrator: Integrator::from_mj(opt.integrator),
            gravity: -opt.gravity[2],
        }
    }

    fn edit_model(&mut self, edit: impl FnOnce(&mut MjModel)) -> Result<(), MujocoError> {
        let mut m = self.data.model().clone();
        edit(&mut m);
        let m = Arc::new(m);
        let err = |e: mujoco_rs::error::MjDataError| MujocoError::Mujoco(e.to_string());
        self.data.try_swap_model(m.clone()).map_err(err)?;
        self.scratch.data.try_swap_model(m).map_err(err)?;
        Ok(())
    }
}

/// The per-joint settings of [`MujocoConfig`] are AMBER-3M's four joints.
impl MujocoRobot {
    /// Change the joint damping (N m s/rad) during a run.
    pub fn set_joint_damping(&mut self, damping: [f64; NUM_JOINTS]) -> Result<(), MujocoError> {
        let cfg = MujocoConfig { joint_damping: damping, ..self.cfg.clone() };
        cfg.validate()?;
        let ids = self.ids;
        self.edit_model(|m| {
            for (j, &d) in damping.iter().enumerate() {
                m.dof_damping_mut()[ids.joint_dof(j)] = d;
            }
        })?;
        self.cfg.joint_damping = damping;
        Ok(())
    }

    /// Change the joint Coulomb friction (N m) during a run.
    pub fn set_joint_frictionloss(&mut self, friction: [f64; NUM_JOINTS]) -> Result<(), MujocoError> {
        let cfg = MujocoConfig { joint_frictionloss: friction, ..self.cfg.clone() };
        cfg.validate()?;
        let ids = self.ids;
        self.edit_model(|m| {
            for (j, &f) in friction.iter().enumerate() {
                m.dof_frictionloss_mut()[ids.joint_dof(j)] = f;
            }
        })?;
        self.cfg.joint_frictionloss = friction;
        Ok(())
    }
}

impl<const NQ: usize, const NJ: usize> Robot<NJ> for MujocoRobot<NQ, NJ> {
    fn cycle_period(&self) -> f64 {
        self.dt
    }

    fn read_sample(&mut self) -> Result<SensorSample<NJ>, RobotError> {
        self.sensors.delivered().ok_or_else(|| RobotError::Backend("no sample measured yet".into()))
    }

    fn write_torques(&mut self, tau: &[f64; NJ]) -> Result<(), RobotError> {
        self.motors.check_write(tau)?;
        for (j, &t) in tau.iter().enumerate() {
            // The actuators' own limit (ctrlrange), as a robot's drives clip: the hardware's
            // limit, not the controller's saturation (the safety layer's, before the write).
            let [lo, hi] = self.limits[j];
            let applied = t.clamp(lo, hi);
            if applied != t {
                self.stats.saturated_writes[j] += 1;
            }
            self.stats.peak_requested[j] = self.stats.peak_requested[j].max(t.abs());
            self.stats.peak_applied[j] = self.stats.peak_applied[j].max(applied.abs());
            self.motors.command[j] = applied;
        }
        self.stats.writes += 1;
        self.cycles_since_command = 0;
        Ok(())
    }

    fn enable(&mut self) -> Result<(), RobotError> {
        self.motors.enable()?;
        self.cycles_since_command = 0;
        Ok(())
    }

    fn disable(&mut self) -> Result<(), RobotError> {
        self.motors.disable();
        Ok(())
    }

    fn mode(&self) -> RobotMode {
        self.motors.mode
    }

    fn fault(&self) -> Option<&Fault> {
        self.motors.fault.as_ref()
    }

    fn clear_fault(&mut self) -> Result<(), RobotError> {
        if self.needs_state {
            return Err(RobotError::CannotClearFault(
                "the simulation diverged: set a state (set_state / reset) first".into(),
            ));
        }
        self.motors.clear_fault();
        Ok(())
    }

    fn wait_next_cycle(&mut self) -> Result<(), RobotError> {
        self.step()
    }
}
