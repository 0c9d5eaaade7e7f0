//! Robots of other leg lengths (one to four joints per leg): loading, the tree's structure, the
//! generic algorithms against forward-mode derivatives, the MJCF and the scaled settings.

use super::{compass, for_every_leg_length, heron, rel_err};
use crate::dual::Dual;
use crate::kinematics::{contact_jacobian, foot_position, forward_kinematics, supports};
use crate::model::{Model, NB};
use crate::sampling::{random_state, Rng};
use crate::urdf::ModelError;

#[test]
fn robots_of_one_two_and_three_joints_per_leg_load_with_their_structure() {
    for (m, n, leg) in [(compass(), 1, 0.8), (Model::amber3m(), 2, 0.8731), (heron(), 3, 0.72)] {
        assert_eq!(m.joints_per_leg(), n, "{}", m.name);
        assert_eq!((m.nq(), m.nj(), m.links.len()), (NB + 2 * n, 2 * n, 1 + 2 * n));
        for leg_i in 0..2 {
            let links: Vec<usize> = m.leg_links(leg_i).collect();
            assert_eq!(links, (1 + leg_i * n..1 + (leg_i + 1) * n).collect::<Vec<_>>());
            // Each leg a chain from the torso, its last link carrying the foot.
            assert_eq!(m.links[links[0]].parent, Some(0));
            for w in links.windows(2) {
                assert_eq!(m.links[w[1]].parent, Some(w[0]));
            }
            assert_eq!(m.feet[leg_i].link, *links.last().unwrap());
            assert!((m.leg_length(leg_i) - leg).abs() < 1e-4, "{} leg {}", m.name, m.leg_length(leg_i));
        }
        assert!(m.require_nq(m.nq(), "this").is_ok());
    }
    let heron = heron();
    let names: Vec<&str> = heron.joints.iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names, ["left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle"]);
    let e = heron.require_nq(7, "the MPC").unwrap_err();
    assert!(matches!(e, ModelError::Unsupported { .. }));
    assert_eq!(e.to_string(), "the MPC supports 2 joints per leg; robot 'heron' has 3 (9 coordinates)");
}

#[test]
fn legs_of_different_lengths_and_too_long_legs_are_refused() {
    let text = include_str!("../../tests/heron.urdf");
    // Cut the right leg after its knee: no ankle joint, no tarsus, the tibia carries the foot.
    let cut = |text: &str, open: &str, close: &str| {
        let a = text.find(open).expect("element present");
        let b = a + text[a..].find(close).expect("element closed") + close.len();
        format!("{}{}", &text[..a], &text[b..])
    };
    let uneven = cut(text, "<joint name=\"right_ankle\"", "</joint>");
    let uneven = cut(&uneven, "<link name=\"right_tarsus\">", "</link>");
    let uneven = cut(&uneven, "<transmission name=\"right_ankle_transmission\">", "</transmission>");
    let uneven = uneven.replace(
        "<parent link=\"right_tarsus\"/>\n    <child link=\"right_foot\"/>",
        "<parent link=\"right_tibia\"/>\n    <child link=\"right_foot\"/>",
    );
    let e = Model::from_urdf_str(&uneven).unwrap_err();
    assert!(e.to_string().contains("the legs differ"), "{e}");
    // A chain of five joints on each leg.
    let mut long = text.to_string();
    for side in ["left", "right"] {
        let foot = format!("<parent link=\"{side}_tarsus\"/>\n    <child link=\"{side}_foot\"/>");
        assert!(long.contains(&foot));
        let mut extra = String::new();
        let mut parent = format!("{side}_tarsus");
        for k in 0..2 {
            let link = format!("{side}_extra{k}");
            extra += &format!(
                "<link name=\"{link}\"><inertial><mass value=\"0.1\"/><inertia ixx=\"1e-3\" ixy=\"0\" ixz=\"0\" \
                 iyy=\"1e-3\" iyz=\"0\" izz=\"1e-3\"/></inertial></link>\n<joint name=\"{link}_joint\" \
                 type=\"revolute\"><parent link=\"{parent}\"/><child link=\"{link}\"/><origin xyz=\"0 0 -0.05\"/>\
                 <axis xyz=\"0 1 0\"/><limit lower=\"-1\" upper=\"1\" effort=\"10\" velocity=\"5\"/></joint>\n"
            );
            parent = link;
        }
        long = long.replace(&foot, &format!("<parent link=\"{parent}\"/>\n    <child link=\"{side}_foot\"/>"));
        long = long.replace("</robot>", &format!("{extra}</robot>"));
    }
    let e = Model::from_urdf_str(&long).unwrap_err();
    assert!(e.to_string().contains("more than 4 joints"), "{e}");
}

#[test]
fn a_joint_moves_exactly_the_links_below_it_in_its_leg() {
    // `supports` by index arithmetic against the tree's parent links.
    fn check<const N: usize, const NJ: usize, const NX: usize>(m: &Model) {
        for link in 0..m.links.len() {
            for k in 0..N {
                let mut on_path = k < NB;
                let mut l = Some(link);
                while let Some(i) = l {
                    on_path |= i > 0 && NB + i - 1 == k;
                    l = m.links[i].parent;
                }
                assert_eq!(supports::<N>(k, link), on_path, "{}: coordinate {k}, link {link}", m.name);
            }
        }
    }
    for_every_leg_length!(check);
}

#[test]
fn contact_jacobians_are_the_derivatives_of_the_foot_positions() {
    // The generic kinematics over models' own dual numbers, one direction per coordinate.
    fn check<const N: usize, const NJ: usize, const NX: usize>(m: &Model) {
        let mut rng = Rng::new(21);
        for _ in 0..50 {
            let x: [f64; NX] = random_state(m, &mut rng);
            let q: [f64; N] = core::array::from_fn(|i| x[i]);
            let qd: [Dual<N>; N] = core::array::from_fn(|i| Dual::variable(q[i], i));
            let kd = forward_kinematics(m, &qd);
            let jc = contact_jacobian(m, &forward_kinematics(m, &q));
            for f in 0..2 {
                let p = foot_position(&kd, f);
                for c in 0..2 {
                    assert!(rel_err(&jc[2 * f + c], &p[c].eps) < 1e-13, "{} foot {f}", m.name);
                }
            }
        }
    }
    for_every_leg_length!(check);
}

#[test]
fn the_dispatch_gives_the_generic_algorithms_the_model_size() {
    for m in [compass(), Model::amber3m(), heron()] {
        let (n, d00) = crate::with_nq!(m.nq(), N => (N, crate::dynamics::mass_matrix(&m, &[0.0; N])[0][0]));
        assert_eq!(n, m.nq());
        assert!((d00 - m.total_mass()).abs() < 1e-12);
    }
}

#[test]
fn the_mjcf_of_a_longer_leg_has_a_body_joint_and_motor_per_joint() {
    let m = heron();
    let xml = crate::mjcf::mjcf(&m);
    for j in &m.joints {
        assert_eq!(xml.matches(&format!("<joint name=\"{}\"", j.name)).count(), 1, "{}", j.name);
        assert_eq!(xml.matches(&format!("joint=\"{}\"", j.name)).count(), 1, "motor of {}", j.name);
    }
    for l in &m.links[1..] {
        assert_eq!(xml.matches(&format!("<body name=\"{}\"", l.name)).count(), 1);
    }
    // Bodies nest down each leg: the tarsus inside the tibia inside the femur.
    let (femur, tibia, tarsus, foot) = (
        xml.find("<body name=\"left_femur\"").unwrap(),
        xml.find("<body name=\"left_tibia\"").unwrap(),
        xml.find("<body name=\"left_tarsus\"").unwrap(),
        xml.find("<geom name=\"left_foot\"").unwrap(),
    );
    assert!(femur < tibia && tibia < tarsus && tarsus < foot);
    assert_eq!(xml.matches("<body").count(), xml.matches("</body>").count());
    // The ankle turns about -y and its frame is pitched by 0.1 rad.
    assert!(xml.contains("<joint name=\"left_ankle\" class=\"actuated\" axis=\"0 -1 0\""));
    assert!(xml.contains("euler=\"0 0.1 0\""));
}

#[test]
fn settings_scale_for_every_leg_length() {
    let amber = crate::robot_settings::RobotSettings::for_model(&Model::amber3m());
    for m in [compass(), heron()] {
        let s = crate::robot_settings::RobotSettings::for_model(&m);
        let ratio = m.leg_length(0) / Model::amber3m().leg_length(0);
        assert!((s.stand_height / amber.stand_height - ratio).abs() < 1e-12);
        let inertia = crate::robot_settings::joint_inertia(&m);
        assert!(inertia > 0.0 && s.hzd_pd[0] > 0.0, "{}", m.name);
    }
}
