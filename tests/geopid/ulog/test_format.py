"""Topic layout as PX4 lays out its uORB structs, the format text, composers, and bad definitions."""

from __future__ import annotations

import math

import pytest

from geopid.ulog import topics as T
from geopid.ulog.errors import ULogError
from geopid.ulog.format import BOOL, CHAR, F32, I8, I32, U8, U64, Field, Topic


def test_vehicle_attitude_format_is_px4s():
    # PX4 v1.15 logs write exactly this for vehicle_attitude (size-sorted, 7 bytes of end padding).
    assert T.VEHICLE_ATTITUDE.format_text == (
        "vehicle_attitude:uint64_t timestamp;uint64_t timestamp_sample;float[4] q;float[4] delta_q_reset;"
        "uint8_t quat_reset_counter;uint8_t[7] _padding0;"
    )
    assert T.VEHICLE_ATTITUDE.size == 56
    assert T.VEHICLE_ATTITUDE.payload_size == 49  # the data message leaves the trailing padding out


def test_fields_are_size_sorted_stably():
    # VehicleRatesSetpoint.msg order: timestamp, roll, pitch, yaw, thrust_body[3], reset_integral.
    assert T.VEHICLE_RATES_SETPOINT.format_text == (
        "vehicle_rates_setpoint:uint64_t timestamp;float roll;float pitch;float yaw;float[3] thrust_body;"
        "bool reset_integral;uint8_t[7] _padding0;"
    )
    # vehicle_local_position: the .msg puts ref_timestamp/ref_lat/ref_lon late; PX4's layout hoists them.
    names = [f.name for f in T.VEHICLE_LOCAL_POSITION.fields]
    assert names[:5] == ["timestamp", "timestamp_sample", "ref_timestamp", "ref_lat", "ref_lon"]
    assert names[-1] == "_padding0"


@pytest.mark.parametrize("topic", T.ALL_TOPICS, ids=lambda t: t.name)
def test_every_topic_is_well_formed(topic):
    assert topic.fields[0].name == "timestamp" and topic.fields[0].type == U64
    assert topic.size % 8 == 0
    assert topic.struct.size == topic.payload_size
    assert topic.format_text.startswith(topic.name + ":")
    assert len(topic.defaults) == len(topic.value_names)
    topic.struct.pack(0, *topic.defaults)  # the zero sample packs


def test_groundtruth_topics_share_fields_under_px4_names():
    gt = T.VEHICLE_LOCAL_POSITION_GROUNDTRUTH
    assert gt.name == "vehicle_local_position_groundtruth"
    assert gt.format_text.split(":", 1)[1] == T.VEHICLE_LOCAL_POSITION.format_text.split(":", 1)[1]


def test_nested_format_padding_follows_px4():
    report = Topic("esc_report", [Field("timestamp", U64), Field("esc_rpm", I32), Field("esc_power", I8)], nested=True)
    status = Topic("esc_status", [Field("timestamp", U64), Field("esc_count", U8), Field("esc", report, 2)])
    assert report.format_text == "esc_report:uint64_t timestamp;int32_t esc_rpm;int8_t esc_power;uint8_t[3] _padding0;"
    assert (
        status.format_text == "esc_status:uint64_t timestamp;uint8_t esc_count;uint8_t[7] _padding0;esc_report[2] esc;"
    )
    assert status.size == 8 + 1 + 7 + 2 * 16 and status.payload_size == status.size
    assert status.value_names == (
        "esc_count",
        "esc[0].timestamp",
        "esc[0].esc_rpm",
        "esc[0].esc_power",
        "esc[1].timestamp",
        "esc[1].esc_rpm",
        "esc[1].esc_power",
    )
    assert status.nested_topics() == [report]


def test_composer_places_values_and_zeroes_the_rest():
    c = T.VEHICLE_LOCAL_POSITION.composer("z", "x", "delta_xy", "xy_valid")
    sample = c((3.0, 1.0, 0.5, 0.25, True))
    by_name = dict(zip(T.VEHICLE_LOCAL_POSITION.value_names, sample))
    assert by_name["x"] == 1.0 and by_name["z"] == 3.0 and by_name["y"] == 0.0
    assert by_name["delta_xy[0]"] == 0.5 and by_name["delta_xy[1]"] == 0.25
    assert by_name["xy_valid"] is True and by_name["z_valid"] is False
    assert by_name["ref_lat"] == 0.0 and by_name["ref_timestamp"] == 0
    with pytest.raises(ULogError, match="takes 5 values, got 4"):
        c((1.0, 2.0, 3.0, 4.0))


def test_composer_single_value_and_values_helper():
    one = Topic("one", [Field("timestamp", U64), Field("v", F32)])
    assert one.composer("v")((2.5,)) == (2.5,)
    assert one.composer()(()) == (0.0,)
    s = T.VEHICLE_ATTITUDE.values(q=(1.0, 0.0, 0.0, 0.0), quat_reset_counter=3)
    assert s == T.VEHICLE_ATTITUDE.composer("q", "quat_reset_counter")((1.0, 0.0, 0.0, 0.0, 3))
    with pytest.raises(ULogError, match="no value field 'timestamp'"):
        T.VEHICLE_ATTITUDE.composer("timestamp")
    with pytest.raises(ULogError, match="no value field 'nope'"):
        T.VEHICLE_ATTITUDE.composer("nope")


def test_char_arrays_are_one_bytes_value():
    t = Topic("named", [Field("timestamp", U64), Field("label", CHAR, 6), Field("ok", BOOL)])
    assert t.value_names == ("label", "ok")
    assert t.names == ("timestamp", "label[0]", "label[1]", "label[2]", "label[3]", "label[4]", "label[5]", "ok")
    assert t.struct.pack(1, b"abc", True)[8:] == b"abc\0\0\0\x01"


@pytest.mark.parametrize(
    ("name", "fields", "match"),
    [
        ("bad name", [Field("timestamp", U64)], "invalid ULog message name"),
        ("float", [Field("timestamp", U64)], "invalid ULog message name"),
        ("t", [Field("x", F32)], "first field must be 'uint64_t timestamp'"),
        ("t", [Field("timestamp", F32)], "first field must be 'uint64_t timestamp'"),
        ("t", [Field("timestamp", U64), Field("x-y", F32)], "invalid field name"),
        ("t", [Field("timestamp", U64), Field("_padding0", U8)], "are the layout's"),
        ("t", [Field("timestamp", U64), Field("x", F32), Field("x", F32)], "defined twice"),
        ("t", [Field("timestamp", U64), Field("x", "float32")], "unknown type"),
        ("t", [Field("timestamp", U64), Field("x", F32, 20000)], "do not fit a ULog message"),
        ("t", [], "has no fields"),
    ],
)
def test_bad_definitions_raise(name, fields, match):
    with pytest.raises(ULogError, match=match):
        Topic(name, fields)


def test_a_topic_is_a_cheap_identity_key():
    a = T.VEHICLE_ATTITUDE
    assert {a: 1}[a] == 1
    assert a.renamed("vehicle_attitude") is not a
    assert math.isfinite(a.defaults[0])
