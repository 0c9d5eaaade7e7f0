//! The 3D view, in Foxglove's own schemas: the robot's frames as `foxglove.FrameTransforms`
//! (`/tf`), its body as `foxglove.SceneUpdate` primitives fixed to those frames
//! (`/scene/robot`), the MPC plan's predicted feet and torso (hip) paths (`/scene/plan`) and the
//! foot contact forces as arrows (`/scene/contact_forces`).
//!
//! Frames: `world` (x forward, z up, the ground at z = 0, the sagittal plane y = 0) is the root;
//! the torso's frame (at the hip axis) is its child through the floating base
//! `(x, z, pitch)`, each leg link the child of its parent link through its joint, each foot the
//! child of its link; all named as in the URDF. Every transform comes from the model's forward
//! kinematics ([`models::kinematics::forward_kinematics`]): the parent-to-child rotation is the
//! difference of the two links' world pitch angles about +y, the translation the joint's origin
//! in the parent frame. The body is simple shapes (the URDF has no meshes): a box for the
//! torso, cylinders for the thighs and shins (left blue, right orange), spheres for the feet.

use foxglove::bytes::BufMut;
use foxglove::messages::{
    line_primitive, scene_entity_deletion, ArrowPrimitive, Color, CubePrimitive, CylinderPrimitive, FrameTransform,
    FrameTransforms, LinePrimitive, Point3, Pose, Quaternion, SceneEntity, SceneEntityDeletion, SceneUpdate,
    SpherePrimitive, Vector3,
};
use foxglove::{Encode, Schema};
use models::kinematics::{foot_position, forward_kinematics};
use models::Model;

use super::messages::{timestamp, LogRecord};

/// The root frame.
pub const WORLD_FRAME: &str = "world";

/// Length of a contact force's arrow per newton (m/N: the robot's weight, about 300 N, is a
/// 0.6 m arrow split over the feet).
pub const ARROW_M_PER_N: f64 = 0.002;

/// Robot time between two `/tf` messages (s): the 3D view at 100 Hz of robot time.
pub const TRANSFORM_PERIOD: f64 = 0.01;

/// The robot time of the 3D view's next message after one at `t` ([`TRANSFORM_PERIOD`] later;
/// half a control cycle early, as the cycles' robot times are not exact multiples of it).
pub fn next_view(t: f64) -> f64 {
    t + TRANSFORM_PERIOD - 5e-4
}

/// Robot time between two `/scene/robot` messages (s): the body does not change, but a client
/// that joins a live view late, or a player that seeks, needs one.
pub const BODY_PERIOD: f64 = 1.0;

macro_rules! scene_record {
    ($(#[$doc:meta])* $name:ident, $msg:ty, $topic:literal) => {
        $(#[$doc])*
        #[derive(Clone, Debug, PartialEq)]
        pub struct $name {
            /// Robot time (s).
            pub stamp: f64,
            /// The message.
            pub msg: $msg,
        }

        impl Encode for $name {
            type Error = <$msg as Encode>::Error;
            fn get_schema() -> Option<Schema> {
                <$msg>::get_schema()
            }
            fn get_message_encoding() -> String {
                <$msg>::get_message_encoding()
            }
            fn encode(&self, buf: &mut impl BufMut) -> Result<(), Self::Error> {
                self.msg.encode(buf)
            }
            fn encoded_len(&self) -> Option<usize> {
                self.msg.encoded_len()
            }
        }

        impl LogRecord for $name {
            const TOPIC: &'static str = $topic;
            fn stamp(&self) -> f64 {
                self.stamp
            }
        }
    };
}

scene_record!(
    /// `/tf`: the frames of world, torso, links and feet ([`link_transforms`]).
    TransformsRecord,
    FrameTransforms,
    "/tf"
);
scene_record!(
    /// `/scene/robot`: the robot's body on its link frames ([`robot_body`]).
    RobotSceneRecord,
    SceneUpdate,
    "/scene/robot"
);
scene_record!(
    /// `/scene/plan`: the plan's predicted paths ([`plan_paths`]).
    PlanSceneRecord,
    SceneUpdate,
    "/scene/plan"
);
scene_record!(
    /// `/scene/contact_forces`: contact forces as arrows at the feet ([`contact_arrows`]).
    ContactSceneRecord,
    SceneUpdate,
    "/scene/contact_forces"
);

fn vec3(x: f64, z: f64) -> Vector3 {
    Vector3 { x, y: 0.0, z }
}

fn point(p: [f64; 2]) -> Point3 {
    Point3 { x: p[0], y: 0.0, z: p[1] }
}

/// Rotation by `angle` about +y (the pitch axis; a link's pitch turns its +x toward -z).
fn pitch(angle: f64) -> Quaternion {
    let (s, c) = (0.5 * angle).sin_cos();
    Quaternion { x: 0.0, y: s, z: 0.0, w: c }
}

fn pose(position: [f64; 2], angle: f64) -> Pose {
    Pose { position: Some(vec3(position[0], position[1])), orientation: Some(pitch(angle)) }
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

const TORSO_COLOR: (f64, f64, f64) = (0.62, 0.64, 0.68);
const LEG_COLORS: [(f64, f64, f64); 2] = [(0.20, 0.45, 0.85), (0.95, 0.55, 0.15)];

fn color((r, g, b): (f64, f64, f64)) -> Color {
    rgba(r, g, b, 1.0)
}

/// The leg (0 left, 1 right) of a link, `None` for the torso.
fn leg_of(model: &Model, link: usize) -> Option<usize> {
    (0..2).find(|&leg| model.leg_links(leg).contains(&link))
}

/// The frames of the robot at `q` (`x, z, pitch`, joints), stamped `stamp`: world -> torso ->
/// links -> feet.
pub fn link_transforms<const NQ: usize>(model: &Model, q: &[f64; NQ], stamp: f64) -> FrameTransforms {
    let kin = forward_kinematics(model, q);
    let ts = timestamp(stamp);
    let frame = |parent: &str, child: &str, translation: [f64; 2], angle: f64| FrameTransform {
        timestamp: Some(ts),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Some(vec3(translation[0], translation[1])),
        rotation: Some(pitch(angle)),
    };
    let mut transforms = Vec::with_capacity(model.links.len() + model.feet.len());
    for (i, link) in model.links.iter().enumerate() {
        transforms.push(match link.parent {
            None => frame(WORLD_FRAME, &link.name, kin.base, kin.angle[i]),
            Some(p) => frame(&model.links[p].name, &link.name, link.joint_origin, kin.angle[i] - kin.angle[p]),
        });
    }
    for foot in &model.feet {
        transforms.push(frame(&model.links[foot.link].name, &foot.name, foot.offset, 0.0));
    }
    FrameTransforms { transforms }
}

/// The robot's body, one entity per link on the link's frame (frame-locked: it moves with the
/// frame's transforms): a box over the torso's centre of mass, a cylinder from each leg link's
/// joint to the next joint (or foot), a sphere at each foot.
pub fn robot_body(model: &Model, stamp: f64) -> SceneUpdate {
    let ts = timestamp(stamp);
    let entity = |frame: &str, id: String| SceneEntity {
        timestamp: Some(ts),
        frame_id: frame.into(),
        id,
        frame_locked: true,
        ..Default::default()
    };
    let mut entities = Vec::new();
    for (i, link) in model.links.iter().enumerate() {
        let mut e = entity(&link.name, format!("body/{}", link.name));
        match leg_of(model, i) {
            None => {
                let h = (2.0 * link.com[1].abs()).max(0.1);
                e.cubes.push(CubePrimitive {
                    pose: Some(pose([link.com[0], 0.5 * h * link.com[1].signum()], 0.0)),
                    size: Some(Vector3 { x: 0.08, y: 0.16, z: h }),
                    color: Some(color(TORSO_COLOR)),
                });
            }
            Some(leg) => {
                // The segment to the child's joint, or to the foot on this link.
                let end = model
                    .links
                    .iter()
                    .find(|c| c.parent == Some(i))
                    .map(|c| c.joint_origin)
                    .or_else(|| model.feet.iter().find(|f| f.link == i).map(|f| f.offset))
                    .unwrap_or([0.0, 0.0]);
                let length = end[0].hypot(end[1]);
                // A cylinder's axis is its +z: turned onto the segment.
                e.cylinders.push(CylinderPrimitive {
                    pose: Some(pose([0.5 * end[0], 0.5 * end[1]], end[0].atan2(end[1]))),
                    size: Some(Vector3 { x: 0.035, y: 0.035, z: length }),
                    bottom_scale: 1.0,
                    top_scale: 1.0,
                    color: Some(color(LEG_COLORS[leg])),
                });
            }
        }
        entities.push(e);
    }
    for (f, foot) in model.feet.iter().enumerate() {
        let mut e = entity(&foot.name, format!("body/{}", foot.name));
        e.spheres.push(SpherePrimitive {
            pose: Some(pose([0.0, 0.0], 0.0)),
            size: Some(Vector3 { x: 0.045, y: 0.045, z: 0.045 }),
            color: Some(color(LEG_COLORS[f])),
        });
        entities.push(e);
    }
    SceneUpdate { deletions: Vec::new(), entities }
}

fn line(points: Vec<Point3>, c: Color) -> LinePrimitive {
    LinePrimitive {
        r#type: line_primitive::Type::LineStrip as i32,
        pose: Some(pose([0.0, 0.0], 0.0)),
        thickness: 0.01,
        scale_invariant: false,
        points,
        color: Some(c),
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

/// The plan's predicted paths in the world frame from the states `x` of its nodes (`q` first):
/// each foot's (its leg's colour) and the torso's hip point (grey), line strips of one entity
/// `plan` that each new plan replaces. `NQ`: the robot's coordinate count (the model's).
pub fn plan_paths<const NQ: usize, X: AsRef<[f64]>>(model: &Model, x: &[X], stamp: f64) -> SceneUpdate {
    let mut feet = [Vec::with_capacity(x.len()), Vec::with_capacity(x.len())];
    let mut hip = Vec::with_capacity(x.len());
    for xk in x {
        let Ok(q) = <[f64; NQ]>::try_from(&xk.as_ref()[..NQ]) else { continue };
        let kin = forward_kinematics(model, &q);
        for (f, path) in feet.iter_mut().enumerate() {
            path.push(point(foot_position(&kin, f)));
        }
        hip.push(point(kin.base));
    }
    let [left, right] = feet;
    let (r, g, b) = TORSO_COLOR;
    let lines = vec![
        line(left, rgba(LEG_COLORS[0].0, LEG_COLORS[0].1, LEG_COLORS[0].2, 0.8)),
        line(right, rgba(LEG_COLORS[1].0, LEG_COLORS[1].1, LEG_COLORS[1].2, 0.8)),
        line(hip, rgba(r, g, b, 0.8)),
    ];
    let entity = SceneEntity {
        timestamp: Some(timestamp(stamp)),
        frame_id: WORLD_FRAME.into(),
        id: "plan".into(),
        lines,
        ..Default::default()
    };
    SceneUpdate { deletions: Vec::new(), entities: vec![entity] }
}

/// Contact forces (world `(f_x, f_z)` on each foot, N) as arrows from the feet of the robot at
/// `q` along the force, [`ARROW_M_PER_N`] long per newton; one entity per foot and `source`
/// (`measured`: green, `planned`: magenta), deleted while its foot is off the ground.
pub fn contact_arrows<const NQ: usize>(
    model: &Model,
    q: &[f64; NQ],
    forces: [[f64; 2]; 2],
    in_contact: [bool; 2],
    source: &str,
    stamp: f64,
) -> SceneUpdate {
    let kin = forward_kinematics(model, q);
    let ts = timestamp(stamp);
    let c = if source == "planned" { rgba(0.85, 0.2, 0.8, 0.9) } else { rgba(0.15, 0.75, 0.3, 0.9) };
    let mut update = SceneUpdate::default();
    for (f, foot) in model.feet.iter().enumerate().take(2) {
        let id = format!("{source}/{}", foot.name);
        let [fx, fz] = forces[f];
        let magnitude = fx.hypot(fz);
        if !(in_contact[f] && magnitude.is_finite() && magnitude > 1e-6) {
            update.deletions.push(SceneEntityDeletion {
                timestamp: Some(ts),
                r#type: scene_entity_deletion::Type::MatchingId as i32,
                id,
            });
            continue;
        }
        // The arrow's axis is its +x: turned by atan2(-f_z, f_x) about +y onto the force.
        let arrow = ArrowPrimitive {
            pose: Some(pose(foot_position(&kin, f), (-fz).atan2(fx))),
            shaft_length: magnitude * ARROW_M_PER_N,
            shaft_diameter: 0.015,
            head_length: 0.04,
            head_diameter: 0.035,
            color: Some(c),
        };
        update.entities.push(SceneEntity {
            timestamp: Some(ts),
            frame_id: WORLD_FRAME.into(),
            id,
            arrows: vec![arrow],
            ..Default::default()
        });
    }
    update
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rotate `v` by the unit quaternion `r`.
    fn rotate(r: &Quaternion, v: [f64; 3]) -> [f64; 3] {
        let (qv, w) = ([r.x, r.y, r.z], r.w);
        let cross = |a: [f64; 3], b: [f64; 3]| {
            [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
        };
        let t = cross(qv, v).map(|x| 2.0 * x);
        let u = cross(qv, t);
        [v[0] + w * t[0] + u[0], v[1] + w * t[1] + u[1], v[2] + w * t[2] + u[2]]
    }

    /// The world position of a frame's origin by chaining the transforms from the world.
    fn world_origin(tf: &FrameTransforms, frame: &str) -> ([f64; 3], Quaternion) {
        if frame == WORLD_FRAME {
            return ([0.0; 3], Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 });
        }
        let t = tf.transforms.iter().find(|t| t.child_frame_id == frame).expect("frame");
        let (p, r) = world_origin(tf, &t.parent_frame_id);
        let tr = t.translation.unwrap();
        let o = rotate(&r, [tr.x, tr.y, tr.z]);
        let c = t.rotation.unwrap();
        // r * c
        let q = Quaternion {
            w: r.w * c.w - r.x * c.x - r.y * c.y - r.z * c.z,
            x: r.w * c.x + r.x * c.w + r.y * c.z - r.z * c.y,
            y: r.w * c.y - r.x * c.z + r.y * c.w + r.z * c.x,
            z: r.w * c.z + r.x * c.y - r.y * c.x + r.z * c.w,
        };
        ([p[0] + o[0], p[1] + o[1], p[2] + o[2]], q)
    }

    #[test]
    fn the_chained_frames_put_the_feet_where_the_kinematics_does() {
        let model = Model::amber3m();
        let q = [0.3, 0.78, 0.1, 0.4, 0.5, -0.3, 0.2];
        let tf = link_transforms(&model, &q, 1.5);
        assert_eq!(tf.transforms.len(), model.links.len() + model.feet.len());
        assert_eq!(tf.transforms[0].parent_frame_id, WORLD_FRAME);
        assert_eq!(tf.transforms[0].child_frame_id, model.links[0].name);
        let kin = forward_kinematics(&model, &q);
        for (f, foot) in model.feet.iter().enumerate() {
            let (p, _) = world_origin(&tf, &foot.name);
            let want = foot_position(&kin, f);
            assert!(
                (p[0] - want[0]).abs() < 1e-12 && p[1].abs() < 1e-12 && (p[2] - want[1]).abs() < 1e-12,
                "{p:?} vs {want:?}"
            );
        }
        for (i, link) in model.links.iter().enumerate() {
            let (p, r) = world_origin(&tf, &link.name);
            assert!((p[0] - kin.base[0] - kin.joint_pos[i][0]).abs() < 1e-12);
            assert!((p[2] - kin.base[1] - kin.joint_pos[i][1]).abs() < 1e-12);
            // The link's +x in the world is the kinematics' (cos, -sin) of its pitch.
            let x = rotate(&r, [1.0, 0.0, 0.0]);
            assert!((x[0] - kin.angle[i].cos()).abs() < 1e-12 && (x[2] + kin.angle[i].sin()).abs() < 1e-12);
        }
    }

    #[test]
    fn arrows_point_along_the_force_and_leave_with_the_contact() {
        let model = Model::amber3m();
        let q = [0.0, 0.8, 0.0, 0.2, 0.3, -0.2, 0.1];
        let u = contact_arrows(&model, &q, [[30.0, 150.0], [0.0, 0.0]], [true, false], "measured", 2.0);
        assert_eq!(u.entities.len(), 1);
        assert_eq!(u.deletions.len(), 1);
        assert!(u.deletions[0].id.ends_with(&model.feet[1].name));
        let a = &u.entities[0].arrows[0];
        let d = rotate(a.pose.as_ref().unwrap().orientation.as_ref().unwrap(), [1.0, 0.0, 0.0]);
        let n = 30f64.hypot(150.0);
        assert!((d[0] - 30.0 / n).abs() < 1e-12 && (d[2] - 150.0 / n).abs() < 1e-12, "{d:?}");
        assert!((a.shaft_length - n * ARROW_M_PER_N).abs() < 1e-12);
        let p = a.pose.as_ref().unwrap().position.as_ref().unwrap();
        let want = foot_position(&forward_kinematics(&model, &q), 0);
        assert!((p.x - want[0]).abs() < 1e-12 && (p.z - want[1]).abs() < 1e-12);
    }

    #[test]
    fn the_body_has_an_entity_per_link_and_foot_and_the_plan_three_paths() {
        let model = Model::amber3m();
        let body = robot_body(&model, 0.0);
        assert_eq!(body.entities.len(), model.links.len() + model.feet.len());
        assert!(body.entities.iter().all(|e| e.frame_locked));
        let shin = &body.entities[2].cylinders[0];
        assert!((shin.size.as_ref().unwrap().z - model.feet[0].offset[1].abs()).abs() < 1e-12);
        let x = vec![[0.0; 14]; 5];
        let plan = plan_paths::<7, _>(&model, &x, 1.0);
        assert_eq!(plan.entities[0].lines.len(), 3);
        assert!(plan.entities[0].lines.iter().all(|l| l.points.len() == 5));
    }
}
