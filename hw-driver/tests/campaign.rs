//! The randomized campaign's machinery (`hw_driver::campaign`): seeded draws reproduce and stay
//! within their ranges, bad specs are clear errors, a trial that must fail is reported failed,
//! a trial is a pure function of (spec, seed, controller), and so is a push trial of `amber eval
//! push` (`campaign::push`). Lock-step, deterministic. (The CLI's
//! resume and a small seeded campaign with a success-rate floor: tests/eval_robust.rs.)

use hw_driver::campaign::push::{push_trial, PushController, PushSetup, PushSpec};
use hw_driver::campaign::spec::{CommandSpec, DisturbanceSpec, PlantSpec, SensorSpec, CONTROL_PERIOD};
use hw_driver::campaign::{trial_seed, Campaign, CampaignSpec, Controller, Draw};
use models::gait::GaitLibrary;
use models::Model;

fn library() -> GaitLibrary {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../gaits/amber3m.json");
    GaitLibrary::load(std::path::Path::new(path), &Model::amber3m()).expect("gaits/amber3m.json")
}

/// Every field of a draw lies in its spec range.
fn assert_within(spec: &CampaignSpec, d: &Draw, speeds: &[f64]) {
    let inside = |name: &str, v: f64, r: [f64; 2]| assert!(v >= r[0] && v <= r[1], "{name} = {v} outside {r:?}");
    let p = &spec.plant;
    for b in 0..5 {
        inside("link_mass", d.link_mass[b], p.link_mass);
        inside("link_com", d.link_com[b], p.link_com);
        inside("link_inertia", d.link_inertia[b], p.link_inertia);
    }
    for j in 0..4 {
        inside("armature", d.armature[j], p.armature);
        inside("joint_viscous", d.joint_viscous[j], p.joint_viscous);
        inside("joint_coulomb", d.joint_coulomb[j], p.joint_coulomb);
    }
    inside("ground_friction", d.ground_friction, p.ground_friction);
    inside("solref_time", d.solref[0], p.solref_time);
    inside("solref_damping", d.solref[1], p.solref_damping);
    inside("solimp_dmin", d.solimp[0], p.solimp_dmin);
    assert!(d.solimp[1] >= d.solimp[0] && d.solimp[1] <= p.solimp_dmax[1].max(d.solimp[0]));
    inside("solimp_width", d.solimp[2], p.solimp_width);
    inside("foot_radius", d.foot_radius, p.foot_radius);
    let s = &spec.sensors;
    assert_eq!(d.encoder_counts_per_rev, 8192);
    inside("joint_vel_std", d.joint_vel_std, s.joint_vel_std);
    inside("imu_pitch_std", d.imu_pitch_std, s.imu_pitch_std);
    inside("imu_rate_std", d.imu_rate_std, s.imu_rate_std);
    inside("imu_pitch_bias", d.imu_pitch_bias, s.imu_pitch_bias);
    inside("imu_rate_bias", d.imu_rate_bias, s.imu_rate_bias);
    for (name, v, r) in [
        ("sensor_latency", d.sensor_latency, s.sensor_latency),
        ("actuation_latency", d.actuation_latency, s.actuation_latency),
    ] {
        inside(name, v, r);
        let cycles = v / CONTROL_PERIOD;
        assert!((cycles - cycles.round()).abs() < 1e-9, "{name} {v} is not whole cycles");
    }
    let t = &spec.disturbances;
    for (x, f, dur) in [("push", d.push, t.push_duration), ("kick", d.kick, t.kick_duration)] {
        inside(x, f.force.abs(), if x == "push" { t.push_force } else { t.kick_force });
        inside(x, f.duration, dur);
        inside(x, f.start, [t.window[0] * spec.duration, t.window[1] * spec.duration]);
    }
    assert!(speeds.contains(&d.speed), "speed {}", d.speed);
    assert!(speeds.contains(&d.speed2.unwrap()));
    let c = spec.commands.speed_change.unwrap();
    inside("change_at", d.change_at.unwrap(), [c[0] * spec.duration, c[1] * spec.duration]);
    assert_eq!(d.stop_at, Some(spec.commands.stop.unwrap() * spec.duration));
}

#[test]
fn seeded_draws_reproduce_and_stay_within_their_ranges() {
    let spec = CampaignSpec::default();
    let speeds = library().speeds();
    let mut seen_latency = [false; 5];
    let (mut forward, mut backward) = (0, 0);
    for i in 0..500 {
        let seed = trial_seed(7, i);
        let a = spec.draw(seed, &speeds).unwrap();
        assert_eq!(a, spec.draw(seed, &speeds).unwrap(), "draw {i} does not reproduce");
        assert_within(&spec, &a, &speeds);
        seen_latency[(a.sensor_latency / CONTROL_PERIOD).round() as usize] = true;
        if a.push.force > 0.0 {
            forward += 1;
        } else {
            backward += 1;
        }
    }
    // Every whole-cycle latency 0..=4 ms occurs; pushes go both ways.
    assert!(seen_latency.iter().all(|&s| s), "{seen_latency:?}");
    assert!(forward > 150 && backward > 150, "{forward} forward, {backward} backward");
    // Seeds differ, draws differ; the campaign seed changes every trial's seed.
    assert_ne!(spec.draw(trial_seed(7, 0), &speeds).unwrap(), spec.draw(trial_seed(7, 1), &speeds).unwrap());
    assert_ne!(trial_seed(7, 3), trial_seed(8, 3));
    // A range can be fixed, and the spec parses back from its JSON.
    let json = spec.to_json();
    assert_eq!(CampaignSpec::from_json(&json).unwrap(), spec);
    let fixed = CampaignSpec::from_json(r#"{"plant": {"ground_friction": [0.7, 0.7]}}"#).unwrap();
    assert_eq!(fixed.draw(3, &speeds).unwrap().ground_friction, 0.7);
}

#[test]
fn bad_specs_are_clear_errors() {
    for (text, needle) in [
        (r#"{"plant": {"ground_friction": [1.0, 0.4]}}"#, "plant.ground_friction"),
        (r#"{"plant": {"solref_time": [0.0005, 0.02]}}"#, "plant.solref_time"),
        (r#"{"plant": {"frobnicate": 1}}"#, "frobnicate"),
        (r#"{"duration": -1}"#, "duration"),
        (r#"{"commands": {"speeds": [0.0]}}"#, "commands.speeds"),
        (r#"{"disturbances": {"window": [0.5, 2.0]}}"#, "disturbances.window"),
        ("not json", "campaign spec"),
    ] {
        let e = CampaignSpec::from_json(text).unwrap_err();
        assert!(e.contains(needle), "{text}: {e}");
    }
    let spec = CampaignSpec::from_json(r#"{"commands": {"speeds": [1.5]}}"#).unwrap();
    let e = Campaign::new(spec, library(), None).err().unwrap();
    assert!(e.contains("1.5"), "{e}");
}

/// A spec without randomization: the shipped plant, ideal sensors, no disturbance.
fn nominal_spec(duration: f64) -> CampaignSpec {
    let p = PlantSpec {
        link_mass: [0.0; 2],
        link_com: [0.0; 2],
        link_inertia: [0.0; 2],
        armature: [0.0; 2],
        joint_viscous: [0.0; 2],
        joint_coulomb: [0.0; 2],
        ground_friction: [0.6; 2],
        solref_time: [0.002; 2],
        solref_damping: [1.0; 2],
        solimp_dmin: [0.9; 2],
        solimp_dmax: [0.95; 2],
        solimp_width: [0.001; 2],
        foot_radius: [0.005; 2],
    };
    let s = SensorSpec {
        encoder_counts_per_rev: 0,
        joint_vel_std: [0.0; 2],
        imu_pitch_std: [0.0; 2],
        imu_rate_std: [0.0; 2],
        imu_pitch_bias: [0.0; 2],
        imu_rate_bias: [0.0; 2],
        sensor_latency: [0.0; 2],
        actuation_latency: [0.0; 2],
    };
    CampaignSpec {
        duration,
        plant: p,
        sensors: s,
        disturbances: DisturbanceSpec { push_force: [0.0; 2], kick_force: [0.0; 2], ..Default::default() },
        commands: CommandSpec { speeds: vec![0.5], speed_change: None, stop: None, ..Default::default() },
        ..Default::default()
    }
}

#[test]
fn trials_that_must_fail_are_reported_failed() {
    // The nominal plant walks (the control for the two failures below).
    let c = Campaign::new(nominal_spec(4.0), library(), None).unwrap();
    let ok = c.run_trial(11, Controller::HzdPd).unwrap();
    assert!(ok.survived, "nominal plant: {:?}", ok.failure);
    assert!(ok.distance > 1.0, "walked {} m", ok.distance);
    // A 500 N push for 0.5 s from 1.5 s.
    let mut push = nominal_spec(4.0);
    push.disturbances.push_force = [500.0; 2];
    push.disturbances.push_duration = [0.5; 2];
    push.disturbances.window = [1.5 / 4.0; 2];
    let c = Campaign::new(push, library(), None).unwrap();
    for (seed, ctl) in [(11, Controller::HzdPd), (12, Controller::HzdPd), (11, Controller::MpcHzd(0.5))] {
        let r = c.run_trial(seed, ctl).unwrap();
        let force = r.draw.push.force;
        assert_eq!(force.abs(), 500.0);
        assert!(!r.survived, "{} survived {force} N", ctl.key());
        let t = r.failure_time.unwrap();
        assert!((1.5..4.0).contains(&t), "{}: failed at {t} s: {:?}", ctl.key(), r.failure);
        assert_eq!((r.speed_error, r.step_asymmetry), (None, None));
    }
}

#[test]
fn a_trial_is_a_pure_function_of_spec_seed_and_controller() {
    let spec = CampaignSpec { duration: 3.0, ..Default::default() };
    let c = Campaign::new(spec, library(), None).unwrap();
    let seed = trial_seed(5, 2);
    for ctl in [Controller::HzdPd, Controller::MpcHzd(0.2)] {
        let a = c.run_trial(seed, ctl).unwrap();
        let b = c.run_trial(seed, ctl).unwrap();
        assert_eq!(a.draw, b.draw);
        assert_eq!((a.survived, a.failure.clone(), a.steps), (b.survived, b.failure.clone(), b.steps));
        assert_eq!(a.distance.to_bits(), b.distance.to_bits(), "{}", ctl.key());
        assert_eq!(a.trace, b.trace);
    }
}

#[test]
fn a_push_trial_is_a_pure_function_of_its_inputs() {
    let model = Model::amber3m();
    let robot = models::robot_settings::RobotSettings::load(&model, None).unwrap();
    let settings = mpc_runtime::MpcSettings::for_robot(&model, &robot);
    let spec = PushSpec { push_at: 1.0, push_duration: 0.5, watch: 1.0, ..PushSpec::DEFAULT };
    let s = PushSetup::new(model, settings, library(), spec.clone()).unwrap();
    let row = |c, h, f| {
        let mut samples = 0;
        let t = push_trial(&s, c, h, f, 1, |_| samples += 1).unwrap();
        // 2.5 s sampled every 10 ms (fewer after a fall).
        assert!((100..=251).contains(&samples), "{samples} samples");
        let r = t.csv_row(c, h, spec.push_at);
        (t, r.rsplit_once(',').unwrap().0.to_string())
    };
    // HZD + PD walks through no push and falls at 40 N (as `amber eval push` measures it).
    let (walk, _) = row(PushController::HzdPd, None, 0.0);
    assert!(walk.survived && walk.reason.is_none() && walk.steps.len() >= 4, "{walk:?}");
    assert!((walk.speed_before - spec.speed).abs() < 0.05, "speed {}", walk.speed_before);
    let (a, ra) = row(PushController::HzdPd, Some(0.5), 40.0);
    let (b, rb) = row(PushController::HzdPd, None, 40.0);
    assert!(!a.survived && a.reason.as_deref().unwrap().starts_with("fell"), "{a:?}");
    assert_eq!(ra, rb, "same trial, same row (HZD + PD has no horizon)");
    assert!(ra.starts_with("hzd_pd,,40,false,"), "{ra}");
    assert_eq!(a.steps, b.steps);
    // Bad inputs are clear errors.
    let err = |c, h, f| push_trial(&s, c, h, f, 1, |_| {}).unwrap_err();
    assert!(err(PushController::Hzd, None, 10.0).contains("horizon"));
    assert!(err(PushController::HzdPd, None, f64::NAN).contains("not finite"));
    assert!(PushController::parse("mpc-foo").unwrap_err().contains("unknown push controller"));
    assert_eq!(PushController::parse("no-terminal"), Ok(PushController::NoTerminal));
    let bad = PushSpec { watch: 0.0, ..PushSpec::DEFAULT };
    assert!(PushSetup::new(Model::amber3m(), mpc_runtime::MpcSettings::default(), library(), bad).is_err());
}

/// A stop on soft ground (trial 40 of seed 1, default spec: solref 0.020 s, 0.5 then 0.4 m/s,
/// a -35 N push, the stop at 24 s). Before the stop's last step opened the stance and standing
/// put the centre of mass over the feet, its last step landed 8 cm from the other foot and the
/// robot crept over the front one and fell at 28.75 s. Now it stands still on a stance at least
/// 15 cm wide (0.2 m is planned; the MPC's feet may land up to 5 cm off).
#[test]
fn a_stop_on_soft_ground_ends_standing_on_a_wide_stance() {
    use models::kinematics::{foot_position, forward_kinematics};
    let c = Campaign::new(CampaignSpec::default(), library(), None).unwrap();
    let r = c.run_trial(trial_seed(1, 40), Controller::MpcHzd(0.5)).unwrap();
    assert!(r.draw.solref[0] > 0.015 && r.draw.stop_at == Some(24.0), "{:?}", r.draw);
    assert!(r.survived, "{:?} at {:?}", r.failure, r.failure_time);
    let (t1, q1) = *r.trace.last().unwrap();
    let (t0, q0) = r.trace.iter().find(|(t, _)| *t >= t1 - 1.0).copied().unwrap();
    let m = Model::amber3m();
    let kin = forward_kinematics(&m, &q1);
    let split = (foot_position(&kin, 0)[0] - foot_position(&kin, 1)[0]).abs();
    assert!(split > 0.15, "feet {split} m apart");
    let drift = (q1[0] - q0[0]).abs() / (t1 - t0);
    assert!(drift < 0.005, "the hip still moves {drift} m/s over the last second");
}
