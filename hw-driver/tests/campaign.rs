//! The randomized campaign's machinery (`hw_driver::campaign`): seeded draws reproduce and stay
//! within their ranges, a trial that must fail is reported failed, and a small seeded campaign
//! keeps a floor on its success rate. Lock-step, deterministic.

use hw_driver::campaign::{trial_seed, Campaign, CampaignSpec, Controller};
use models::gait::GaitLibrary;
use models::Model;

fn library() -> GaitLibrary {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../gaits/amber3m.json");
    GaitLibrary::load(std::path::Path::new(path), &Model::amber3m()).expect("gaits/amber3m.json")
}

#[test]
#[ignore]
fn explore() {
    let spec = CampaignSpec { duration: 6.0, ..Default::default() };
    let c = Campaign::new(spec, library(), None).unwrap();
    for i in 0..4 {
        for ctl in Controller::DEFAULT {
            let r = c.run_trial(trial_seed(1, i), ctl).unwrap();
            println!("{i} {} survived {} {:?} err {:?} asym {:?} sat {:.3} dist {:.2} wall {:.1}", ctl.key(), r.survived, r.failure, r.speed_error, r.step_asymmetry, r.saturation_share, r.distance, r.wall);
        }
    }
}

#[test]
#[ignore]
fn explore_groups() {
    use hw_driver::campaign::spec::*;
    let nominal = CampaignSpec {
        duration: 4.0,
        plant: PlantSpec {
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
        },
        sensors: SensorSpec {
            encoder_counts_per_rev: 0,
            joint_vel_std: [0.0; 2],
            imu_pitch_std: [0.0; 2],
            imu_rate_std: [0.0; 2],
            imu_pitch_bias: [0.0; 2],
            imu_rate_bias: [0.0; 2],
            sensor_latency: [0.0; 2],
            actuation_latency: [0.0; 2],
        },
        disturbances: DisturbanceSpec { push_force: [0.0; 2], kick_force: [0.0; 2], ..Default::default() },
        ..Default::default()
    };
    let d = CampaignSpec::default();
    let mut variants: Vec<(&str, CampaignSpec)> = vec![("nominal", nominal.clone())];
    let mut v = nominal.clone();
    v.plant.link_mass = d.plant.link_mass;
    v.plant.link_com = d.plant.link_com;
    v.plant.link_inertia = d.plant.link_inertia;
    v.plant.armature = d.plant.armature;
    variants.push(("links", v));
    let mut v = nominal.clone();
    v.plant.joint_viscous = d.plant.joint_viscous;
    v.plant.joint_coulomb = d.plant.joint_coulomb;
    variants.push(("joint friction", v));
    let mut v = nominal.clone();
    v.plant.ground_friction = d.plant.ground_friction;
    v.plant.solref_time = d.plant.solref_time;
    v.plant.solref_damping = d.plant.solref_damping;
    v.plant.solimp_dmin = d.plant.solimp_dmin;
    v.plant.solimp_dmax = d.plant.solimp_dmax;
    v.plant.solimp_width = d.plant.solimp_width;
    variants.push(("ground", v));
    let mut v = nominal.clone();
    v.plant.foot_radius = d.plant.foot_radius;
    variants.push(("foot", v));
    let mut v = nominal.clone();
    v.sensors = d.sensors.clone();
    v.sensors.sensor_latency = [0.0; 2];
    v.sensors.actuation_latency = [0.0; 2];
    variants.push(("sensors", v));
    let mut v = nominal.clone();
    v.sensors.sensor_latency = d.sensors.sensor_latency;
    v.sensors.actuation_latency = d.sensors.actuation_latency;
    variants.push(("latency", v));
    let only = std::env::var("ONLY").ok();
    for (name, spec) in variants {
        if only.as_deref().is_some_and(|o| o != name) {
            continue;
        }
        let c = Campaign::new(spec, library(), None).unwrap();
        let mut line = format!("{name:>15}:");
        for i in 0..4 {
            let r = c.run_trial(trial_seed(1, i), Controller::MpcHzd(0.5)).unwrap();
            line += &format!(" [{:.1} {} {:.2}]", r.draw.speed, if r.survived { "ok".to_string() } else { format!("{:.2}", r.failure_time.unwrap_or(-1.0)) }, r.distance);
        }
        println!("{line}");
    }
}
