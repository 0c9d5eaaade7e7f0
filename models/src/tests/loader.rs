use crate::model::Model;
use crate::sampling::Rng;
use crate::urdf::{ModelError, AMBER3M_URDF};

fn load_modified(from: &str, to: &str) -> Result<Model, ModelError> {
    assert!(AMBER3M_URDF.contains(from), "test edit not applicable: {from}");
    Model::from_urdf_str(&AMBER3M_URDF.replacen(from, to, 1))
}

/// The `<joint name="NAME" ...> ... </joint>` element.
fn joint_element(name: &str) -> &'static str {
    let start = AMBER3M_URDF.find(&format!("<joint name=\"{name}\"")).unwrap();
    let end = start + AMBER3M_URDF[start..].find("</joint>").unwrap() + "</joint>".len();
    &AMBER3M_URDF[start..end]
}

#[test]
fn missing_file_and_malformed_text_are_reported() {
    let e = Model::from_urdf_file("/nonexistent/robot.urdf").unwrap_err();
    assert!(matches!(e, ModelError::Io { .. }));
    assert!(e.to_string().contains("/nonexistent/robot.urdf"));
    assert!(matches!(Model::from_urdf_str("not xml at all <<<").unwrap_err(), ModelError::Malformed { .. }));
    assert!(matches!(Model::from_urdf_str("").unwrap_err(), ModelError::Malformed { .. }));
}

#[test]
fn wrong_or_missing_axis_is_reported_with_the_joint_name() {
    let knee = joint_element("left_knee");
    let e = load_modified(knee, &knee.replace("<axis xyz=\"0 1 0\"/>", "<axis xyz=\"1 0 0\"/>")).unwrap_err();
    assert_eq!(e, ModelError::NotPitchAxis { joint: "left_knee".into(), axis: Some([1.0, 0.0, 0.0]) });
    let e = load_modified(knee, &knee.replace("<axis xyz=\"0 1 0\"/>", "")).unwrap_err();
    assert_eq!(e, ModelError::NotPitchAxis { joint: "left_knee".into(), axis: None });
    assert!(e.to_string().contains("left_knee"));
    // -y is the pitch axis too, with the opposite sign convention.
    let m = load_modified(knee, &knee.replace("<axis xyz=\"0 1 0\"/>", "<axis xyz=\"0 -1 0\"/>")).unwrap();
    assert_eq!(m.links[2].axis_sign, -1.0);
}

#[test]
fn revolute_joint_without_limits_is_rejected() {
    let hip = joint_element("right_hip");
    let limit = &hip[hip.find("<limit").unwrap()..];
    let limit = &limit[..limit.find("/>").unwrap() + 2];
    let e = load_modified(hip, &hip.replace(limit, "")).unwrap_err();
    assert!(matches!(&e, ModelError::BadLimit { joint, .. } if joint == "right_hip"), "{e}");
    let e = load_modified(limit, "<limit lower=\"1\" upper=\"-1\" effort=\"100\" velocity=\"4\"/>").unwrap_err();
    assert!(matches!(e, ModelError::BadLimit { .. }));
}

#[test]
fn non_physical_or_missing_inertials_are_rejected() {
    let e = load_modified("<mass value=\"0.85216\"/>", "<mass value=\"0\"/>").unwrap_err();
    assert!(matches!(&e, ModelError::BadInertial { link, .. } if link == "left_shin"), "{e}");
    let e = load_modified("iyy=\"0.0389\"", "iyy=\"-0.0389\"").unwrap_err();
    assert!(matches!(&e, ModelError::BadInertial { link, .. } if link == "left_thigh"), "{e}");
    let start = AMBER3M_URDF.find("<inertial>").unwrap();
    let end = AMBER3M_URDF.find("</inertial>").unwrap() + "</inertial>".len();
    let e = load_modified(&AMBER3M_URDF[start..end], "").unwrap_err();
    assert!(matches!(&e, ModelError::BadInertial { link, reason } if link == "torso" && reason == "missing"), "{e}");
}

#[test]
fn missing_foot_frame_and_duplicate_names_are_rejected() {
    let fj = joint_element("left_foot_fixed");
    let text = AMBER3M_URDF.replacen(fj, "", 1).replacen("<link name=\"left_foot\"/>", "", 1);
    let e = Model::from_urdf_str(&text).unwrap_err();
    assert_eq!(e, ModelError::MissingFoot { shin: "left_shin".into() });
    let e = load_modified("<link name=\"right_foot\"/>", "<link name=\"right_foot\"/><link name=\"right_foot\"/>")
        .unwrap_err();
    assert_eq!(e, ModelError::DuplicateName { kind: "link", name: "right_foot".into() });
    let e = load_modified("<joint name=\"right_knee\"", "<joint name=\"left_knee\"").unwrap_err();
    assert!(matches!(e, ModelError::DuplicateName { kind: "joint", .. }), "{e}");
}

#[test]
fn out_of_plane_geometry_and_bad_transmissions_are_rejected() {
    let knee = joint_element("right_knee");
    let e = load_modified(knee, &knee.replace("xyz=\"0 0 -0.4064\"", "xyz=\"0 0.1 -0.4064\"")).unwrap_err();
    assert!(matches!(e, ModelError::NotPlanar { .. }), "{e}");
    let e = load_modified(
        "<mechanicalReduction>91.4286</mechanicalReduction>",
        "<mechanicalReduction>fast</mechanicalReduction>",
    )
    .unwrap_err();
    assert!(matches!(e, ModelError::BadTransmission { .. }), "{e}");
}

#[test]
fn no_input_makes_the_loader_panic() {
    // Truncations and random byte edits of the shipped file: every outcome is Ok or a ModelError.
    let bytes = AMBER3M_URDF.as_bytes();
    let mut rng = Rng::new(99);
    for i in 0..300 {
        let mut b = bytes.to_vec();
        if i % 2 == 0 {
            b.truncate((rng.uniform() * b.len() as f64) as usize);
        } else {
            for _ in 0..1 + i % 7 {
                let k = (rng.uniform() * b.len() as f64) as usize;
                b[k] = b"<>/\"= 0-.1xyzeE\n"[(rng.next_u64() % 16) as usize];
            }
        }
        let text = String::from_utf8_lossy(&b);
        let _ = Model::from_urdf_str(&text);
    }
}
