//! The record types of the standard channels and their encodings.
//!
//! Every record is a [`foxglove::Encode`] (its schema, message encoding and encoder): where
//! Foxglove's SDK has a schema for it, the SDK's protobuf message (`/events`: `foxglove.Log`;
//! the 3D view's records in [`super::scene`]); elsewhere ([`JsonRecord`]) one JSON object whose
//! schema (draft 2020-12) lists every property with its type, all required, no others (schema
//! encoding `jsonschema`), so Foxglove shows and plots the fields.
//! `stamp` is the robot time in s (the message's log and publish time in ns). Vectors of the
//! joints are in the model's joint order (AMBER-3M's `JOINT_NAMES`: left leg from the hip down,
//! then the right), `q` / `qdot` in the project's order `(x, z, pitch, joints)`. The records of
//! joints and coordinates are generic over their counts (`NJ`, `NQ`; AMBER-3M's by default), so
//! that their schemas give the exact lengths. Non-finite numbers are written as `null` (JSON has
//! no NaN).

use foxglove::bytes::BufMut;
use foxglove::messages::{log, Log, Timestamp};
use foxglove::{Encode, Schema};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

use crate::robot::{RobotMode, SensorSample, NUM_JOINTS};

/// Serde of fixed-size arrays of any length (serde's own arrays stop at 32 and are not generic):
/// a JSON array, as serde writes its own.
mod array {
    use serde::de::Error;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer, T: Serialize, const N: usize>(a: &[T; N], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(a)
    }

    pub fn deserialize<'de, D: Deserializer<'de>, T: Deserialize<'de>, const N: usize>(
        d: D,
    ) -> Result<[T; N], D::Error> {
        let v = Vec::<T>::deserialize(d)?;
        let n = v.len();
        v.try_into().map_err(|_| D::Error::invalid_length(n, &format!("an array of {N}").as_str()))
    }

    /// A list of fixed-size arrays.
    pub mod list {
        use serde::de::Error;
        use serde::{Deserialize, Deserializer, Serialize, Serializer};

        pub fn serialize<S: Serializer, T: Serialize, const N: usize>(v: &[[T; N]], s: S) -> Result<S::Ok, S::Error> {
            s.collect_seq(v.iter().map(|a| a.as_slice()))
        }

        pub fn deserialize<'de, D: Deserializer<'de>, T: Deserialize<'de>, const N: usize>(
            d: D,
        ) -> Result<Vec<[T; N]>, D::Error> {
            Vec::<Vec<T>>::deserialize(d)?
                .into_iter()
                .map(|v| {
                    let n = v.len();
                    v.try_into().map_err(|_| D::Error::invalid_length(n, &format!("an array of {N}").as_str()))
                })
                .collect()
        }
    }
}

/// A record of one of the standard channels: its topic and time stamp; schema and encoding
/// from [`Encode`].
pub trait LogRecord: Encode {
    /// Channel topic.
    const TOPIC: &'static str;
    /// Robot time of the record (s).
    fn stamp(&self) -> f64;
}

/// A record written as JSON with its own JSON Schema (no schema of Foxglove's SDK fits it).
pub trait JsonRecord: Serialize {
    /// Schema name.
    const SCHEMA_NAME: &'static str;
    /// JSON Schema of the serialized record.
    fn schema() -> Value;
}

/// [`Encode`] of [`JsonRecord`]s: schema encoding `jsonschema`, message encoding `json`.
macro_rules! json_encode {
    ($($t:ty $(: $($n:ident),+)?);*) => {$(
        impl$(<$(const $n: usize),+>)? Encode for $t {
            type Error = serde_json::Error;
            fn get_schema() -> Option<Schema> {
                Some(Schema::new(
                    <$t as JsonRecord>::SCHEMA_NAME,
                    "jsonschema",
                    <$t as JsonRecord>::schema().to_string().into_bytes(),
                ))
            }
            fn get_message_encoding() -> String {
                "json".into()
            }
            fn encode(&self, buf: &mut impl BufMut) -> Result<(), Self::Error> {
                serde_json::to_writer(buf.writer(), self)
            }
        }
    )*};
}

json_encode!(StateRecord<NJ>: NJ; EstimateRecord<NQ>: NQ; PlanRecord<NQ, NJ>: NQ, NJ; TorqueRecord<NJ>: NJ; ContactRecord; MpcStatsRecord);

fn number() -> Value {
    json!({ "type": "number" })
}

fn integer() -> Value {
    json!({ "type": "integer", "minimum": 0 })
}

fn string() -> Value {
    json!({ "type": "string" })
}

fn boolean() -> Value {
    json!({ "type": "boolean" })
}

fn fixed(n: usize, item: Value) -> Value {
    json!({ "type": "array", "items": item, "minItems": n, "maxItems": n })
}

fn list(item: Value) -> Value {
    json!({ "type": "array", "items": item })
}

fn object(title: &str, description: &str, props: &[(&str, Value)]) -> Value {
    let mut properties = serde_json::Map::new();
    for (k, v) in props {
        properties.insert((*k).to_string(), v.clone());
    }
    let required: Vec<&str> = props.iter().map(|(k, _)| *k).collect();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": required,
        "additionalProperties": false,
    })
}

/// The name of a mode in the logs.
pub fn mode_name(m: RobotMode) -> &'static str {
    match m {
        RobotMode::Disabled => "disabled",
        RobotMode::Enabled => "enabled",
        RobotMode::Faulted => "faulted",
    }
}

/// `/state`: a sensor sample with the robot's mode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StateRecord<const NJ: usize = NUM_JOINTS> {
    /// Measurement time (s).
    pub stamp: f64,
    /// Joint angles (rad).
    #[serde(with = "array")]
    pub joint_pos: [f64; NJ],
    /// Joint velocities (rad/s).
    #[serde(with = "array")]
    pub joint_vel: [f64; NJ],
    /// Torso pitch (rad).
    pub torso_pitch: f64,
    /// Torso pitch rate (rad/s).
    pub torso_pitch_rate: f64,
    /// "disabled", "enabled" or "faulted".
    pub mode: String,
    /// Fault code (0 = none; see `net::proto::fault_code`).
    pub fault_code: u16,
}

impl<const NJ: usize> StateRecord<NJ> {
    /// From a sample, a mode and a fault code.
    pub fn new(s: &SensorSample<NJ>, mode: RobotMode, fault_code: u16) -> Self {
        StateRecord {
            stamp: s.stamp,
            joint_pos: s.joint_pos,
            joint_vel: s.joint_vel,
            torso_pitch: s.torso_pitch,
            torso_pitch_rate: s.torso_pitch_rate,
            mode: mode_name(mode).to_string(),
            fault_code,
        }
    }
}

impl<const NJ: usize> JsonRecord for StateRecord<NJ> {
    const SCHEMA_NAME: &'static str = "amber.State";
    fn schema() -> Value {
        object(
            Self::SCHEMA_NAME,
            "Measured state: joint encoders and torso IMU",
            &[
                ("stamp", number()),
                ("joint_pos", fixed(NJ, number())),
                ("joint_vel", fixed(NJ, number())),
                ("torso_pitch", number()),
                ("torso_pitch_rate", number()),
                ("mode", json!({ "type": "string", "enum": ["disabled", "enabled", "faulted"] })),
                ("fault_code", integer()),
            ],
        )
    }
}

impl<const NJ: usize> LogRecord for StateRecord<NJ> {
    const TOPIC: &'static str = "/state";
    fn stamp(&self) -> f64 {
        self.stamp
    }
}

/// `/estimate`: the estimated full state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimateRecord<const NQ: usize = { models::NQ }> {
    /// Time of the estimate (s).
    pub stamp: f64,
    /// Estimated q.
    #[serde(with = "array")]
    pub q: [f64; NQ],
    /// Estimated qdot.
    #[serde(with = "array")]
    pub qdot: [f64; NQ],
    /// Stance: "left", "right", "double" or "flight".
    pub stance: String,
}

impl<const NQ: usize> JsonRecord for EstimateRecord<NQ> {
    const SCHEMA_NAME: &'static str = "amber.Estimate";
    fn schema() -> Value {
        object(
            Self::SCHEMA_NAME,
            "Estimated generalized coordinates and velocities (x, z, pitch, then the joints)",
            &[("stamp", number()), ("q", fixed(NQ, number())), ("qdot", fixed(NQ, number())), ("stance", string())],
        )
    }
}

impl<const NQ: usize> LogRecord for EstimateRecord<NQ> {
    const TOPIC: &'static str = "/estimate";
    fn stamp(&self) -> f64 {
        self.stamp
    }
}

/// `/plan`: the MPC's predicted trajectory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanRecord<const NQ: usize = { models::NQ }, const NJ: usize = NUM_JOINTS> {
    /// Time the plan was made for (s).
    pub stamp: f64,
    /// Node times (s, robot clock).
    pub t: Vec<f64>,
    /// Predicted q at each node.
    #[serde(with = "array::list")]
    pub q: Vec<[f64; NQ]>,
    /// Predicted qdot at each node.
    #[serde(with = "array::list")]
    pub qdot: Vec<[f64; NQ]>,
    /// Planned joint torques on each interval (N m; one fewer than nodes, or as many).
    #[serde(with = "array::list")]
    pub tau: Vec<[f64; NJ]>,
}

impl<const NQ: usize, const NJ: usize> JsonRecord for PlanRecord<NQ, NJ> {
    const SCHEMA_NAME: &'static str = "amber.Plan";
    fn schema() -> Value {
        object(
            Self::SCHEMA_NAME,
            "Predicted trajectory of the MPC",
            &[
                ("stamp", number()),
                ("t", list(number())),
                ("q", list(fixed(NQ, number()))),
                ("qdot", list(fixed(NQ, number()))),
                ("tau", list(fixed(NJ, number()))),
            ],
        )
    }
}

impl<const NQ: usize, const NJ: usize> LogRecord for PlanRecord<NQ, NJ> {
    const TOPIC: &'static str = "/plan";
    fn stamp(&self) -> f64 {
        self.stamp
    }
}

/// `/torques`: the torque command of a control cycle and its parts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TorqueRecord<const NJ: usize = NUM_JOINTS> {
    /// Cycle time (s).
    pub stamp: f64,
    /// Commanded torques after saturation (N m).
    #[serde(with = "array")]
    pub commanded: [f64; NJ],
    /// Feed-forward part (N m).
    #[serde(with = "array")]
    pub feedforward: [f64; NJ],
    /// Feedback part (PD, Riccati) (N m).
    #[serde(with = "array")]
    pub feedback: [f64; NJ],
    /// Which joints were saturated.
    #[serde(with = "array")]
    pub saturated: [bool; NJ],
}

impl<const NJ: usize> JsonRecord for TorqueRecord<NJ> {
    const SCHEMA_NAME: &'static str = "amber.Torques";
    fn schema() -> Value {
        object(
            Self::SCHEMA_NAME,
            "Joint torque command (N m) in the joints' order (left leg from the hip down, then the right)",
            &[
                ("stamp", number()),
                ("commanded", fixed(NJ, number())),
                ("feedforward", fixed(NJ, number())),
                ("feedback", fixed(NJ, number())),
                ("saturated", fixed(NJ, boolean())),
            ],
        )
    }
}

impl<const NJ: usize> LogRecord for TorqueRecord<NJ> {
    const TOPIC: &'static str = "/torques";
    fn stamp(&self) -> f64 {
        self.stamp
    }
}

/// `/contact_forces`: world-frame foot contact forces.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactRecord {
    /// Time (s).
    pub stamp: f64,
    /// Left foot (f_x, f_z) (N).
    pub left: [f64; 2],
    /// Right foot (f_x, f_z) (N).
    pub right: [f64; 2],
    /// Contact flags (left, right).
    pub in_contact: [bool; 2],
    /// "measured" (simulator) or "planned" (MPC).
    pub source: String,
}

impl JsonRecord for ContactRecord {
    const SCHEMA_NAME: &'static str = "amber.ContactForces";
    fn schema() -> Value {
        object(
            Self::SCHEMA_NAME,
            "World-frame foot contact forces (f_x, f_z) in N",
            &[
                ("stamp", number()),
                ("left", fixed(2, number())),
                ("right", fixed(2, number())),
                ("in_contact", fixed(2, boolean())),
                ("source", string()),
            ],
        )
    }
}

impl LogRecord for ContactRecord {
    const TOPIC: &'static str = "/contact_forces";
    fn stamp(&self) -> f64 {
        self.stamp
    }
}

/// `/mpc_stats`: one MPC solve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MpcStatsRecord {
    /// Time the solve was for (s).
    pub stamp: f64,
    /// Wall time of the solve (s).
    pub solve_time: f64,
    /// SQP iterations.
    pub sqp_iterations: u32,
    /// Cost of the solution.
    pub cost: f64,
    /// Largest constraint violation.
    pub constraint_violation: f64,
    /// Solver status.
    pub status: String,
}

impl JsonRecord for MpcStatsRecord {
    const SCHEMA_NAME: &'static str = "amber.MpcStats";
    fn schema() -> Value {
        object(
            Self::SCHEMA_NAME,
            "Statistics of one MPC solve",
            &[
                ("stamp", number()),
                ("solve_time", number()),
                ("sqp_iterations", integer()),
                ("cost", number()),
                ("constraint_violation", number()),
                ("status", string()),
            ],
        )
    }
}

impl LogRecord for MpcStatsRecord {
    const TOPIC: &'static str = "/mpc_stats";
    fn stamp(&self) -> f64 {
        self.stamp
    }
}

/// `/events`: something that happened (fault, mode change, push, deadline miss).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EventRecord {
    /// Time (s).
    pub stamp: f64,
    /// "info", "warn" or "error".
    pub level: String,
    /// Short machine-readable kind, e.g. "fault", "estop", "comm_loss".
    pub kind: String,
    /// Human-readable text.
    pub text: String,
}

impl EventRecord {
    /// An event.
    pub fn new(stamp: f64, level: &str, kind: &str, text: impl Into<String>) -> Self {
        EventRecord { stamp, level: level.into(), kind: kind.into(), text: text.into() }
    }
}

impl EventRecord {
    /// The SDK's log message of the event: `kind` its name, `text` its message.
    pub fn to_log(&self) -> Log {
        let level = match self.level.as_str() {
            "info" => log::Level::Info,
            "warn" => log::Level::Warning,
            "error" => log::Level::Error,
            _ => log::Level::Unknown,
        };
        Log {
            timestamp: Some(timestamp(self.stamp)),
            level: level as i32,
            message: self.text.clone(),
            name: self.kind.clone(),
            file: String::new(),
            line: 0,
        }
    }
}

/// `foxglove.Log` (Foxglove's Log panel lists it, by level).
impl Encode for EventRecord {
    type Error = <Log as Encode>::Error;
    fn get_schema() -> Option<Schema> {
        Log::get_schema()
    }
    fn get_message_encoding() -> String {
        Log::get_message_encoding()
    }
    fn encode(&self, buf: &mut impl BufMut) -> Result<(), Self::Error> {
        self.to_log().encode(buf)
    }
}

/// Robot time (s) as the SDK's time stamp (the time since the robot clock's 0; negative and
/// non-finite times become 0).
pub fn timestamp(stamp: f64) -> Timestamp {
    let ns = super::stamp_to_ns(stamp);
    Timestamp::new((ns / 1_000_000_000).min(u32::MAX as u64) as u32, (ns % 1_000_000_000) as u32)
}

impl LogRecord for EventRecord {
    const TOPIC: &'static str = "/events";
    fn stamp(&self) -> f64 {
        self.stamp
    }
}

/// Schema of a channel added by [`super::LogHandle::log_json`] without a schema: any object.
pub fn generic_schema(topic: &str) -> Value {
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": topic,
        "type": "object",
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Checks a value against the subset of JSON Schema these schemas use.
    fn conforms(v: &Value, s: &Value) -> Result<(), String> {
        match s["type"].as_str() {
            Some("object") => {
                let o = v.as_object().ok_or("not an object")?;
                let props = s["properties"].as_object().ok_or("schema without properties")?;
                for k in s["required"].as_array().unwrap() {
                    if !o.contains_key(k.as_str().unwrap()) {
                        return Err(format!("missing {k}"));
                    }
                }
                for (k, x) in o {
                    let ps = props.get(k).ok_or(format!("extra property {k}"))?;
                    conforms(x, ps).map_err(|e| format!("{k}: {e}"))?;
                }
                Ok(())
            }
            Some("array") => {
                let a = v.as_array().ok_or("not an array")?;
                if let Some(n) = s["minItems"].as_u64() {
                    if a.len() as u64 != n {
                        return Err(format!("{} items, expected {n}", a.len()));
                    }
                }
                a.iter().try_for_each(|x| conforms(x, &s["items"]))
            }
            Some("number") => v.as_f64().map(|_| ()).ok_or("not a number".into()),
            Some("integer") => v.as_u64().map(|_| ()).ok_or("not a non-negative integer".into()),
            Some("boolean") => v.as_bool().map(|_| ()).ok_or("not a boolean".into()),
            Some("string") => {
                let t = v.as_str().ok_or("not a string")?;
                match s["enum"].as_array() {
                    Some(e) if !e.iter().any(|x| x == t) => Err(format!("{t} not in {e:?}")),
                    _ => Ok(()),
                }
            }
            other => Err(format!("schema type {other:?}")),
        }
    }

    fn check<R: JsonRecord + LogRecord>(r: &R) {
        let v = serde_json::to_value(r).unwrap();
        conforms(&v, &R::schema()).unwrap_or_else(|e| panic!("{}: {e}", R::TOPIC));
        // Sanity of the checker itself: a record without a required field fails.
        let mut broken = v.as_object().unwrap().clone();
        broken.remove("stamp");
        assert!(conforms(&Value::Object(broken), &R::schema()).is_err());
    }

    #[test]
    fn records_conform_to_their_schemas() {
        let s = SensorSample {
            stamp: 0.5,
            joint_pos: [0.1; 4],
            joint_vel: [0.2; 4],
            torso_pitch: 0.01,
            torso_pitch_rate: -0.1,
        };
        check(&StateRecord::new(&s, RobotMode::Enabled, 0));
        check(&EstimateRecord { stamp: 1.0, q: [0.5; 7], qdot: [0.0; 7], stance: "left".into() });
        check(&PlanRecord {
            stamp: 1.0,
            t: vec![1.0, 1.01],
            q: vec![[0.0; 7]; 2],
            qdot: vec![[0.0; 7]; 2],
            tau: vec![[1.0; 4]],
        });
        check(&TorqueRecord {
            stamp: 1.0,
            commanded: [1.0; 4],
            feedforward: [0.5; 4],
            feedback: [0.5; 4],
            saturated: [false; 4],
        });
        check(&ContactRecord {
            stamp: 1.0,
            left: [0.0, 100.0],
            right: [0.0, 110.0],
            in_contact: [true, true],
            source: "measured".into(),
        });
        check(&MpcStatsRecord {
            stamp: 1.0,
            solve_time: 0.004,
            sqp_iterations: 2,
            cost: 3.5,
            constraint_violation: 1e-9,
            status: "converged".into(),
        });
    }

    #[test]
    fn records_of_another_joint_count_have_its_lengths_and_read_back() {
        let s = SensorSample::<6> {
            stamp: 0.5,
            joint_pos: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6],
            joint_vel: [0.2; 6],
            torso_pitch: 0.01,
            torso_pitch_rate: -0.1,
        };
        let state = StateRecord::new(&s, RobotMode::Enabled, 0);
        check(&state);
        check(&EstimateRecord::<9> { stamp: 1.0, q: [0.5; 9], qdot: [0.0; 9], stance: "left".into() });
        let plan = PlanRecord::<9, 6> {
            stamp: 1.0,
            t: vec![1.0, 1.01],
            q: vec![[0.0; 9]; 2],
            qdot: vec![[0.1; 9]; 2],
            tau: vec![[1.0; 6]],
        };
        check(&plan);
        let torques = TorqueRecord::<6> {
            stamp: 1.0,
            commanded: [1.0; 6],
            feedforward: [0.5; 6],
            feedback: [0.5; 6],
            saturated: [false, true, false, false, false, true],
        };
        check(&torques);
        // The schema gives the lengths: AMBER-3M's record is not a heron's.
        let v = serde_json::to_value(&state).unwrap();
        assert!(conforms(&v, &<StateRecord>::schema()).is_err(), "6 joints against a schema of 4");
        assert_eq!(<StateRecord<6>>::schema()["properties"]["joint_pos"]["maxItems"], 6);
        // What is written reads back, and a wrong length is refused by name.
        let back: StateRecord<6> = serde_json::from_value(v.clone()).unwrap();
        assert_eq!(back, state);
        let back: PlanRecord<9, 6> = serde_json::from_str(&serde_json::to_string(&plan).unwrap()).unwrap();
        assert_eq!(back, plan);
        let back: TorqueRecord<6> = serde_json::from_value(serde_json::to_value(&torques).unwrap()).unwrap();
        assert_eq!(back, torques);
        let e = serde_json::from_value::<StateRecord>(v).unwrap_err().to_string();
        assert!(e.contains("invalid length 6, expected an array of 4"), "{e}");
        // AMBER-3M's arrays are written as serde writes its own.
        let amber = TorqueRecord {
            stamp: 0.0,
            commanded: [1.5; 4],
            feedforward: [0.0; 4],
            feedback: [0.0; 4],
            saturated: [true; 4],
        };
        let text = serde_json::to_string(&amber).unwrap();
        assert!(
            text.contains(r#""commanded":[1.5,1.5,1.5,1.5]"#) && text.contains(r#""saturated":[true,true,true,true]"#),
            "{text}"
        );
    }

    #[test]
    fn events_are_the_sdks_log_messages() {
        use foxglove::Decode;
        let e = EventRecord::new(1.25, "warn", "comm_loss", "no state for 5 ms");
        let mut buf = Vec::new();
        e.encode(&mut buf).unwrap();
        let l = Log::decode(&buf[..]).unwrap();
        assert_eq!(
            (l.level, l.name.as_str(), l.message.as_str()),
            (log::Level::Warning as i32, "comm_loss", e.text.as_str())
        );
        assert_eq!(l.timestamp, Some(Timestamp::new(1, 250_000_000)));
        assert_eq!(EventRecord::get_schema().unwrap().name, "foxglove.Log");
        assert_eq!(EventRecord::new(0.0, "loud", "x", "y").to_log().level, log::Level::Unknown as i32);
    }
}
