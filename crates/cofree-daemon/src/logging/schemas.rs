//! JSON schemas (draft 2020-12) of the records in [`crate::records`], one per topic, as
//! Foxglove and other `jsonschema` readers use them.
//!
//! Every float is `["number", "null"]`: `serde_json` writes NaN and infinities as `null`.
//! Objects list all their fields as required and allow no others, so that the tests catch a
//! record that changed without its schema.

use cofree_wire::{GATE_STATES, REASONS, gate_state_name, reason_name};
use serde_json::{Value, json};

use super::TopicSpec;
use crate::records::topics;

const DRAFT: &str = "https://json-schema.org/draft/2020-12/schema";

/// A float (or `null` for a non-finite value).
fn num(description: &str) -> Value {
    json!({"type": ["number", "null"], "description": description})
}

/// A non-negative integer.
fn uint(description: &str) -> Value {
    json!({"type": "integer", "minimum": 0, "description": description})
}

fn string(description: &str) -> Value {
    json!({"type": "string", "description": description})
}

fn boolean(description: &str) -> Value {
    json!({"type": "boolean", "description": description})
}

fn array(items: Value, description: &str) -> Value {
    json!({"type": "array", "items": items, "description": description})
}

fn fixed_array(items: Value, n: usize, description: &str) -> Value {
    json!({"type": "array", "items": items, "minItems": n, "maxItems": n, "description": description})
}

fn nullable(schema: Value) -> Value {
    json!({"anyOf": [schema, {"type": "null"}]})
}

fn one_of<S: AsRef<str>>(values: &[S], description: &str) -> Value {
    let values: Vec<&str> = values.iter().map(AsRef::as_ref).collect();
    json!({"type": "string", "enum": values, "description": description})
}

/// An object with exactly these fields, all required.
fn object(fields: &[(&str, Value)]) -> Value {
    let required: Vec<&str> = fields.iter().map(|(k, _)| *k).collect();
    let properties: serde_json::Map<String, Value> = fields
        .iter()
        .map(|(k, v)| ((*k).to_string(), v.clone()))
        .collect();
    json!({"type": "object", "properties": properties, "required": required, "additionalProperties": false})
}

fn top(title: &str, description: &str, mut schema: Value) -> Value {
    if let Some(m) = schema.as_object_mut() {
        m.insert("$schema".into(), json!(DRAFT));
        m.insert("title".into(), json!(title));
        m.insert("description".into(), json!(description));
    }
    schema
}

fn gate_state() -> Value {
    let names: Vec<String> = GATE_STATES.iter().map(|s| gate_state_name(*s)).collect();
    one_of(&names, "gate state")
}

fn reason() -> Value {
    let names: Vec<String> = REASONS.iter().map(|r| reason_name(*r)).collect();
    one_of(&names, "decision reason")
}

fn floats(description: &str) -> Value {
    array(num(""), description)
}

fn shape() -> Value {
    let xyz = fixed_array(num(""), 3, "");
    json!({"oneOf": [
        object(&[("kind", json!({"const": "box"})), ("size", fixed_array(num(""), 3, "full extents (m)"))]),
        object(&[("kind", json!({"const": "sphere"})), ("radius", num("m"))]),
        object(&[("kind", json!({"const": "cylinder"})), ("radius", num("m")), ("length", num("m"))]),
        object(&[("kind", json!({"const": "capsule"})), ("radius", num("m")), ("length", num("m"))]),
        object(&[("kind", json!({"const": "convex_hull"})), ("points", array(xyz, "points (m)"))]),
    ]})
}

fn attached_object() -> Value {
    object(&[
        ("shape", shape()),
        (
            "pose",
            object(&[
                (
                    "rotation",
                    fixed_array(num(""), 4, "unit quaternion [i, j, k, w]"),
                ),
                ("translation", fixed_array(num(""), 3, "m")),
            ]),
        ),
    ])
}

fn chunk() -> Value {
    object(&[
        ("seq", uint("sequence number")),
        ("stamp", num("time at which step 0 applies (s)")),
        ("task_id", uint("task id")),
        (
            "mode",
            one_of(&["cartesian", "joint"], "how the rows are read"),
        ),
        ("dt", num("time between steps (s)")),
        ("horizon", uint("steps per beam")),
        ("beams", uint("alternative chunks")),
        ("actions", floats("beams x horizon x width actions")),
        ("z", floats("visual embedding (f32)")),
    ])
}

/// Schema of [`crate::records::StepInputRecord`].
pub fn step_input() -> Value {
    top(
        "StepInputRecord",
        "Everything one control step consumed",
        object(&[
            ("cycle", uint("control cycle index")),
            (
                "input",
                object(&[
                    ("t", num("cycle time (s, monotonic)")),
                    ("q", floats("measured joint positions")),
                    ("chunk", nullable(chunk())),
                    (
                        "objects",
                        fixed_array(
                            nullable(attached_object()),
                            2,
                            "objects held by the left and right gripper",
                        ),
                    ),
                    ("hold", nullable(reason())),
                    ("contact", nullable(allowed_contact())),
                    (
                        "joined",
                        boolean(
                            "the two held objects are the two grasps of one object (absent: false)",
                        ),
                    ),
                ])
                .optional("joined"),
            ),
        ]),
    )
}

fn candidate() -> Value {
    let source = json!({"oneOf": [
        object(&[("kind", json!({"const": "nominal"}))]),
        object(&[("kind", json!({"const": "refined"}))]),
        object(&[("kind", json!({"const": "beam"})), ("index", uint("beam"))]),
        object(&[("kind", json!({"const": "jitter"})), ("index", uint("jitter variant"))]),
    ]});
    object(&[
        ("source", source),
        ("risk", num("estimated risk")),
        ("d_min_mm", num("predicted minimum distance (mm)")),
        ("ttc_s", num("predicted time to contact (s)")),
        ("geo_d_min_mm", num("geometric minimum distance (mm)")),
        ("feasible", boolean("limit-feasible")),
        ("contact", boolean("geometric contact")),
    ])
}

fn allowed_contact() -> Value {
    object(&[
        (
            "fingers_on_object",
            fixed_array(
                boolean(""),
                2,
                "per arm (left, right): its fingers may touch the object the other arm holds",
            ),
        ),
        (
            "objects_joined",
            boolean(
                "the pair of the two held objects is not checked (one object, two grasps; absent: false)",
            ),
        ),
    ])
    .optional("objects_joined")
}

/// Makes a field of an [`object`] schema optional.
trait Optional {
    fn optional(self, field: &str) -> Self;
}

impl Optional for Value {
    fn optional(mut self, field: &str) -> Value {
        if let Some(Value::Array(req)) = self.get_mut("required") {
            req.retain(|f| f != field);
        }
        self
    }
}

fn recovery() -> Value {
    object(&[
        ("proposal_risk", num("risk of the risk-gradient proposal")),
        ("barriers", uint("barrier constraints")),
        ("iterations", uint("solver iterations")),
        (
            "min_barrier_slack",
            num("smallest barrier slack (m/s); null without barriers or when the QP failed"),
        ),
        (
            "barrier_violation",
            num(
                "largest barrier violation the soft QP accepted (m/s); null without barriers or when the QP failed",
            ),
        ),
        ("qdot_norm", num("norm of the joint velocity (rad/s)")),
        ("error", nullable(string("solver error"))),
    ])
}

fn decision() -> Value {
    let mut schema = decision_fields();
    // `join` is present only while a sliding join holds
    if let Some(required) = schema.get_mut("required").and_then(Value::as_array_mut) {
        required.retain(|k| k != "join");
    }
    schema
}

fn decision_fields() -> Value {
    object(&[
        ("cycle", uint("pipeline cycle counter (1-based)")),
        ("t", num("cycle time (s)")),
        (
            "chunk_seq",
            nullable(uint("sequence number of the chunk in use")),
        ),
        ("chunk_step", uint("chunk step executed")),
        ("task_id", uint("task id")),
        ("state", gate_state()),
        ("reason", reason()),
        ("from", nullable(gate_state())),
        ("alpha", num("velocity scale")),
        ("chosen", nullable(uint("index of the chosen candidate"))),
        ("risk", num("risk of the chosen candidate")),
        ("clearance_m", num("signed clearance (m)")),
        ("candidates", array(candidate(), "every candidate")),
        ("recovery", nullable(recovery())),
        ("limited", boolean("the output limits changed the command")),
        (
            "rejected_chunk",
            nullable(string("why a new chunk was rejected")),
        ),
        ("stall_cause", nullable(reason())),
        ("contact", allowed_contact()),
        (
            "step_error",
            nullable(string("why a candidate evaluation failed")),
        ),
        ("join", nullable(join())),
    ])
}

fn join() -> Value {
    object(&[
        (
            "lateral_mm",
            num("distance of the two tips across the join's axis from where it was made (mm)"),
        ),
        (
            "tilt_deg",
            num("tilt of the two axes from where the join was made (degrees)"),
        ),
    ])
}

/// Schema of [`crate::records::DecisionRecord`].
pub fn decision_record() -> Value {
    top(
        "DecisionRecord",
        "The decision of one control cycle",
        object(&[
            ("cycle", uint("control cycle index")),
            ("decision", decision()),
            ("command", nullable(floats("joint command (null: hold)"))),
            ("step_us", num("wall time of Pipeline::step (us)")),
        ]),
    )
}

/// Schema of [`crate::records::CommandRecord`].
pub fn command_record() -> Value {
    top(
        "CommandRecord",
        "Joint command written to the CAN buses",
        object(&[
            ("cycle", uint("control cycle index")),
            ("q", floats("joint positions sent (rad; grippers m)")),
            ("hold", boolean("holds the last measured position")),
            ("latency_us", num("cycle start to last frame written (us)")),
        ]),
    )
}

/// Schema of [`crate::records::FeedbackRecord`].
pub fn feedback_record() -> Value {
    top(
        "FeedbackRecord",
        "Feedback of one arm",
        object(&[
            ("cycle", uint("control cycle index")),
            ("arm", one_of(&["left", "right"], "arm")),
            ("q", floats("joint positions (rad)")),
            ("gripper_m", num("gripper opening (m)")),
            ("effort_nm", floats("joint efforts (N m)")),
            ("age_s", num("age of the newest joint feedback (s)")),
            (
                "status",
                json!({"description": "decoded firmware status word (null before the first)"}),
            ),
            ("collision", boolean("collision protection raised")),
        ]),
    )
}

/// Schema of [`crate::records::ChunkRecord`].
pub fn chunk_record() -> Value {
    top(
        "ChunkRecord",
        "A chunk as received over IPC",
        object(&[
            ("cycle", uint("control cycle index")),
            ("seq", uint("publisher sequence number")),
            ("stamp", num("publisher timestamp (s)")),
            ("accepted", boolean("accepted")),
            ("reason", nullable(string("why it was rejected"))),
            ("rejected_total", uint("rejections so far")),
        ]),
    )
}

/// Schema of [`crate::records::StatusRecord`].
pub fn status_record() -> Value {
    top(
        "StatusRecord",
        "The status published to the VLA process",
        object(&[
            ("cycle", uint("control cycle index")),
            ("state", string("gate state")),
            ("reason", string("decision reason")),
            ("risk", num("risk of the chosen candidate")),
            ("clearance_m", num("clearance (m)")),
            ("alpha", num("velocity scale")),
            ("last_seq", nullable(uint("last chunk consumed"))),
            ("rejected_total", uint("chunks rejected so far")),
            ("overruns", uint("cycles that overran so far")),
            (
                "chunks",
                object(&[
                    ("received", uint("chunks taken from the subscriber so far")),
                    ("accepted", uint("chunks handed to the control step")),
                    ("superseded", uint("valid chunks superseded before use")),
                    ("rejected", uint("chunks rejected")),
                    ("lost", uint("gaps in the stream's sequence numbers")),
                    (
                        "dropped",
                        uint("chunks notified but never taken (subscriber buffer overflow)"),
                    ),
                    (
                        "rejected_by_reason",
                        json!({"type": "object", "additionalProperties": uint("rejections"), "description": "rejections per code"}),
                    ),
                    (
                        "records_suppressed",
                        uint("chunks without a ChunkRecord of their own"),
                    ),
                    ("session", uint("session id of the stream")),
                ]),
            ),
        ]),
    )
}

/// Schema of [`crate::records::EventRecord`].
pub fn event_record() -> Value {
    top(
        "EventRecord",
        "A daemon event",
        object(&[
            ("cycle", uint("control cycle index")),
            ("level", one_of(&["info", "warn", "error"], "level")),
            ("kind", string("machine-readable kind")),
            ("message", string("human-readable text")),
        ]),
    )
}

/// The schema name and schema of a `records` topic (`None` for another topic).
pub fn for_topic(topic: &str) -> Option<(&'static str, Value)> {
    Some(match topic {
        topics::STEP_INPUT => ("cofree.StepInputRecord", step_input()),
        topics::DECISION => ("cofree.DecisionRecord", decision_record()),
        topics::COMMAND => ("cofree.CommandRecord", command_record()),
        topics::FEEDBACK => ("cofree.FeedbackRecord", feedback_record()),
        topics::CHUNK => ("cofree.ChunkRecord", chunk_record()),
        topics::STATUS => ("cofree.StatusRecord", status_record()),
        topics::EVENT => ("cofree.EventRecord", event_record()),
        _ => return None,
    })
}

/// Every topic of [`topics::ALL`] with its schema, in registration order.
pub fn cofree_topics() -> Vec<TopicSpec> {
    topics::ALL
        .iter()
        .map(|t| match for_topic(t) {
            Some((name, schema)) => TopicSpec::new(t, name, &schema),
            None => TopicSpec::permissive(t),
        })
        .collect()
}

/// The topics of [`topics::FOXGLOVE`] with the published Foxglove schemas (protobuf).
pub fn foxglove_topics() -> Vec<TopicSpec> {
    use foxglove::schemas::{FrameTransforms, Log, SceneUpdate};
    vec![
        TopicSpec::foxglove::<SceneUpdate>(topics::SCENE),
        TopicSpec::foxglove::<FrameTransforms>(topics::TRANSFORMS),
        TopicSpec::foxglove::<Log>(topics::LOG),
    ]
}
