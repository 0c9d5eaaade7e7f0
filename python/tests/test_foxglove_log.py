"""An `amber run` MCAP log read back with the `mcap` package, every channel decoded: the protobuf
channels with the file's own schema (mcap-protobuf-support's decoder) and again with Foxglove's
published schemas (foxglove-schemas-protobuf), the two decodings equal; the JSON channels validated
against their JSON Schemas (jsonschema). Then what the 3D view needs: the frame tree from `world`
through the torso to the feet, the robot's body on those frames, the plan's paths, the contact
arrows, the events as Foxglove log messages."""

import json
import math

import pytest
from google.protobuf.json_format import MessageToDict, ParseDict
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from conftest import ROOT, cli

jsonschema = pytest.importorskip("jsonschema")

import foxglove_schemas_protobuf.FrameTransforms_pb2 as FrameTransforms_pb2  # noqa: E402
import foxglove_schemas_protobuf.Log_pb2 as Log_pb2  # noqa: E402
import foxglove_schemas_protobuf.SceneUpdate_pb2 as SceneUpdate_pb2  # noqa: E402

# Foxglove's published classes of the SDK's schemas the log uses.
OFFICIAL = {
    "foxglove.FrameTransforms": FrameTransforms_pb2.FrameTransforms,
    "foxglove.SceneUpdate": SceneUpdate_pb2.SceneUpdate,
    "foxglove.Log": Log_pb2.Log,
}

# topic -> (schema name, schema encoding, message encoding)
CHANNELS = {
    "/state": ("amber.State", "jsonschema", "json"),
    "/estimate": ("amber.Estimate", "jsonschema", "json"),
    "/plan": ("amber.Plan", "jsonschema", "json"),
    "/torques": ("amber.Torques", "jsonschema", "json"),
    "/contact_forces": ("amber.ContactForces", "jsonschema", "json"),
    "/mpc_stats": ("amber.MpcStats", "jsonschema", "json"),
    "/events": ("foxglove.Log", "protobuf", "protobuf"),
    "/tf": ("foxglove.FrameTransforms", "protobuf", "protobuf"),
    "/scene/robot": ("foxglove.SceneUpdate", "protobuf", "protobuf"),
    "/scene/plan": ("foxglove.SceneUpdate", "protobuf", "protobuf"),
    "/scene/contact_forces": ("foxglove.SceneUpdate", "protobuf", "protobuf"),
}

FRAMES = ["torso", "left_thigh", "left_shin", "right_thigh", "right_shin", "left_foot", "right_foot"]


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    path = tmp_path_factory.mktemp("foxglove") / "run.mcap"
    cli("run", "--robot", "sim", "--duration", "2.5", "--speed", "0.5", "--log", str(path), "--log-every", "5")
    return path


def test_every_channel_decodes_with_the_sdks_schemas(log):
    with open(log, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == set(CHANNELS), set(topics) ^ set(CHANNELS)
        for topic, (name, schema_encoding, message_encoding) in CHANNELS.items():
            c = topics[topic]
            s = summary.schemas[c.schema_id]
            assert (s.name, s.encoding, c.message_encoding) == (name, schema_encoding, message_encoding), topic
        counts = {t: 0 for t in CHANNELS}
        validators = {}
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] += 1
            if channel.message_encoding == "json":
                v = validators.get(channel.topic)
                if v is None:
                    v = validators[channel.topic] = jsonschema.Draft202012Validator(json.loads(schema.data))
                v.validate(json.loads(message.data))
            else:
                # The official class parses the bytes with nothing left over: rebuilt from the
                # fields it knows, the message is as long as the bytes (unknown fields would be
                # lost in the rebuild).
                cls = OFFICIAL[schema.name]
                official = cls()
                official.ParseFromString(message.data)
                rebuilt = ParseDict(MessageToDict(official), cls())
                assert rebuilt.ByteSize() == len(message.data), channel.topic
    assert all(n > 0 for n in counts.values()), counts
    # Decoded again through the file's descriptors (mcap-protobuf-support).
    with open(log, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        n = 0
        for schema, channel, message, proto in reader.iter_decoded_messages(
            topics=[t for t, (_, _, e) in CHANNELS.items() if e == "protobuf"]
        ):
            official = OFFICIAL[schema.name]()
            official.ParseFromString(message.data)
            assert MessageToDict(proto) == MessageToDict(official), channel.topic
            n += 1
        assert n == sum(counts[t] for t, (_, _, e) in CHANNELS.items() if e == "protobuf")


def decoded(path, topic):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(m.log_time, p) for _, _, m, p in reader.iter_decoded_messages(topics=[topic])]


def quat_rotate(q, v):
    """Rotate 3-vector v by the unit quaternion q (x, y, z, w)."""
    x, y, z, w = q.x, q.y, q.z, q.w
    tx = 2 * (y * v[2] - z * v[1])
    ty = 2 * (z * v[0] - x * v[2])
    tz = 2 * (x * v[1] - y * v[0])
    return (
        v[0] + w * tx + (y * tz - z * ty),
        v[1] + w * ty + (z * tx - x * tz),
        v[2] + w * tz + (x * ty - y * tx),
    )


def test_the_frames_chain_from_the_world_to_the_feet_and_walk(log, model):
    tf = decoded(log, "/tf")
    # 100 Hz of robot time over the 2.5 s run and the safe stop.
    assert len(tf) >= 240
    first, last = tf[0][1], tf[-1][1]
    assert [t.child_frame_id for t in first.transforms] == FRAMES
    parents = {t.child_frame_id: t.parent_frame_id for t in first.transforms}
    assert parents["torso"] == "world"
    assert parents["left_foot"] == "left_shin" and parents["left_shin"] == "left_thigh"
    assert parents["left_thigh"] == "torso"

    def world(msg, frame):
        if frame == "world":
            return (0.0, 0.0, 0.0), None
        t = next(t for t in msg.transforms if t.child_frame_id == frame)
        p, rots = world(msg, t.parent_frame_id)
        v = (t.translation.x, t.translation.y, t.translation.z)
        for r in reversed(rots or []):
            v = quat_rotate(r, v)
        return tuple(a + b for a, b in zip(p, v)), (rots or []) + [t.rotation]

    # The feet as the frames put them are where the model's kinematics does (the estimate's q).
    estimates = {}
    with open(log, "rb") as f:
        for _, c, m in make_reader(f).iter_messages(topics=["/estimate"]):
            estimates[m.log_time] = json.loads(m.data)["q"]
    for t_ns, msg in [tf[0], tf[len(tf) // 2], tf[-1]]:
        q = estimates[t_ns]
        feet = model.feet(q)
        for i, foot in enumerate(["left_foot", "right_foot"]):
            p, _ = world(msg, foot)
            assert p[0] == pytest.approx(feet[i][0], abs=1e-9)
            assert p[1] == pytest.approx(0.0, abs=1e-12)
            assert p[2] == pytest.approx(feet[i][1], abs=1e-9)
    # The robot walked forward, hip up.
    x0 = first.transforms[0].translation.x
    x1 = last.transforms[0].translation.x
    assert x1 - x0 > 0.3
    assert last.transforms[0].translation.z > 0.6


def test_the_scene_draws_the_body_the_plan_and_the_forces(log):
    body = decoded(log, "/scene/robot")
    assert 3 <= len(body) <= 5  # 1 Hz of robot time
    entities = body[0][1].entities
    assert {e.frame_id for e in entities} == set(FRAMES)
    assert all(e.frame_locked for e in entities)
    assert sum(len(e.cylinders) for e in entities) == 4 and sum(len(e.cubes) for e in entities) == 1

    plans = decoded(log, "/scene/plan")
    assert len(plans) >= 200  # a plan every 10 ms
    lines = plans[-1][1].entities[0].lines
    assert len(lines) == 3 and all(len(l.points) > 5 for l in lines)
    # The hip path of a walking plan goes forward.
    hip = lines[2].points
    assert hip[-1].x > hip[0].x

    arrows = decoded(log, "/scene/contact_forces")
    ids = {e.id for _, u in arrows for e in u.entities}
    assert {"measured/left_foot", "measured/right_foot", "planned/left_foot", "planned/right_foot"} <= ids
    # While standing, the measured forces carry the weight, arrows pointing up.
    up = [e.arrows[0] for _, u in arrows[:50] for e in u.entities if e.id.startswith("measured")]
    assert up
    for a in up:
        d = quat_rotate(a.pose.orientation, (1.0, 0.0, 0.0))
        assert d[2] > 0.5
    total = sum(a.shaft_length for a in up[:2]) / 0.002
    assert 150 < total < 600
    # A foot in the air: its arrow is deleted.
    assert any(d.id.startswith("measured") for _, u in arrows for d in u.deletions)


def test_events_are_foxglove_log_messages(log):
    events = decoded(log, "/events")
    assert events
    assert all(e.name and e.message for _, e in events)
    assert {e.name for _, e in events} >= {"mode"}
    assert all(e.level in (2, 3, 4) for _, e in events)


def test_amber_log_info_reads_the_new_log(log):
    r = cli("log", "info", "--json", "--verify", str(log))
    info = json.loads(r.stdout)
    assert info["complete"] is True
    got = {c["topic"]: (c["schema"], c["schema_encoding"], c["message_encoding"]) for c in info["channels"]}
    assert got == CHANNELS
    layout = json.loads((ROOT / "foxglove" / "amber.json").read_text())
    # The layout's topics are the log's.
    three_d = layout["configById"]["3D!robot"]
    assert set(three_d["topics"]) <= set(CHANNELS)
    assert three_d["followTf"] in FRAMES
    for panel, config in layout["configById"].items():
        for p in config.get("paths", []):
            assert p["value"].split(".")[0] in CHANNELS, (panel, p["value"])
    assert not math.isnan(info["duration"])


def test_a_bad_live_address_is_refused_before_the_run():
    r = cli("run", "--robot", "sim", "--duration", "1", "--live", "nowhere", check=False)
    assert r.returncode != 0
    assert "--live nowhere: no port" in r.stderr
