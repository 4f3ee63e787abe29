"""Topic profiles: selection among candidate topics, auto-detection, and user profile TOML."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agpipe.errors import ConfigError, LogError
from agpipe.logs import (
    BUILTIN_PROFILES,
    LogFormat,
    LogPath,
    TopicInfo,
    builtin_profile,
    ingest_log,
    load_profile,
    profile_from_dict,
    read_run,
    resolve_profile,
)
from agpipe.logs.profiles import detect_profile, select_topics
from tests.logs.synthetic import (
    Truth,
    make_msg,
    px4_messages,
    px4_store,
    ros2_store,
    ros_messages,
    write_log,
)

ODOM = "nav_msgs/msg/Odometry"
STRING = "std_msgs/msg/String"


def test_preferred_name_wins_and_is_noted() -> None:
    topics = [
        TopicInfo("/wheel/odom", ODOM, 900),
        TopicInfo("/odometry/filtered", ODOM, 100),
        TopicInfo("/chatter", STRING, 5),
        TopicInfo("/agpipe/meta", STRING, 1),
    ]
    selection = select_topics(builtin_profile("ros"), topics)
    assert selection.chosen["pose"].topic == "/odometry/filtered"
    assert "mode" not in selection.chosen  # a String topic must be named like a mode topic
    assert selection.notes == ["pose: chose /odometry/filtered (preferred name) over /wheel/odom"]
    assert {t.topic for t in selection.unused} == {"/wheel/odom", "/chatter", "/agpipe/meta"}


def test_most_messages_wins_without_a_preferred_name() -> None:
    topics = [TopicInfo("/a/odom_slow", ODOM, 10), TopicInfo("/b/odom_fast", ODOM, 500)]
    selection = select_topics(builtin_profile("ros"), topics)
    assert selection.chosen["pose"].topic == "/b/odom_fast"
    assert "most messages" in selection.notes[0]
    mode = select_topics(builtin_profile("ros"), [TopicInfo("/robot7/mode", STRING, 3)])
    assert mode.chosen["mode"].topic == "/robot7/mode"


def test_detection() -> None:
    px4 = [TopicInfo("/fmu/out/battery_status", "px4_msgs/msg/BatteryStatus", 10)]
    ros = [TopicInfo("/odom", ODOM, 10), TopicInfo("/fix", "sensor_msgs/msg/NavSatFix", 1)]
    assert detect_profile(LogFormat.ROS1, px4).name == "px4-ros2"
    assert detect_profile(LogFormat.ROS1, ros).name == "ros"
    assert detect_profile(LogFormat.ROS1, []).name == "ros"
    assert detect_profile(LogFormat.ULOG, ros).name == "ulog"


def test_resolve_profile(tmp_path: Path) -> None:
    assert resolve_profile("auto") is None
    assert resolve_profile("px4-ros2") is BUILTIN_PROFILES["px4-ros2"]
    with pytest.raises(ConfigError, match=r"unknown profile 'rosx' \(built in: ros, px4-ros2"):
        resolve_profile("rosx")
    with pytest.raises(ConfigError, match=r"profile file .*nope\.toml does not exist"):
        resolve_profile(str(tmp_path / "nope.toml"))


RENAMED = """
name = "field-rover"
base = "ros"
only = true

[battery]
topic = "/robot/power"
current_sign = "discharge_negative"
soc_scale = "percent"

[pose]
topic = "/state_estimate"
type = "nav_msgs/msg/Odometry"

[mode]
topic = "/status/flight"
modes = { air = "fly", ground = "drive" }
"""


def _renamed_bag(path: Path, truth: Truth) -> Path:
    store = ros2_store()
    names = {"/battery": "/robot/power", "/odom": "/state_estimate", "/mode": "/status/flight"}
    labels = {"drive": "ground", "fly": "air"}
    out = []
    for topic, msgtype, t, msg in ros_messages(truth, store, percent=True):
        if topic == "/mode":
            msg = make_msg(store, STRING, data=labels[msg.data])
        out.append((names.get(topic, topic), msgtype, t, msg))
    return write_log(path, "ros2-sqlite3", out, store)


def test_user_profile_maps_other_topics(tmp_path: Path, truth: Truth) -> None:
    profile_path = tmp_path / "rover.toml"
    profile_path.write_text(RENAMED)
    profile = load_profile(profile_path)
    assert profile.name == "field-rover" and [s.name for s in profile.slots] == [
        "battery",
        "pose",
        "mode",
    ]
    bag = _renamed_bag(tmp_path / "renamed", truth)
    run = ingest_log(LogPath(bag, LogFormat.ROS2_SQLITE3), tmp_path / "out", profile)
    tables = read_run(tmp_path / "out", run.run_id)
    assert run.profile == "field-rover"
    assert set(tables) == {"battery", "pose", "mode"}  # only = true: /imu/data, /fix unused
    np.testing.assert_allclose(tables["battery"]["soc"], truth.soc, rtol=1e-6)
    np.testing.assert_allclose(tables["battery"]["current_a"], truth.current_a, rtol=1e-6)
    assert list(tables["mode"]["mode"]) == list(truth.modes)
    assert run.topics["pose"] == ("/state_estimate",)
    assert any(
        "topics not used by profile field-rover" in n and "/imu/data" in n for n in run.notes
    )
    # the built-in profile finds battery and pose by type, but not a mode topic of this name
    auto = ingest_log(LogPath(bag, LogFormat.ROS2_SQLITE3), tmp_path / "auto")
    assert auto.topics["battery"] == ("/robot/power",) and auto.mode_inferred


def test_field_paths_and_scales(tmp_path: Path) -> None:
    store = px4_store()
    profile = profile_from_dict(
        {
            "base": "px4-ros2",
            "battery": {"voltage_v": {"path": "voltage_v", "scale": 1000.0}, "unmeasured": -1},
            "gnss": {"alt_m": "latitude_deg"},
        },
        "px4.toml",
    )
    log = write_log(tmp_path / "px4", "ros2-mcap", px4_messages(store), store)
    run = ingest_log(LogPath(log, LogFormat.ROS2_MCAP), tmp_path / "out", profile)
    tables = read_run(tmp_path / "out", run.run_id)
    assert tables["battery"]["voltage_v"].eq(16000.0).all()
    assert tables["gnss"]["alt_m"].eq(47.0).all()


def test_profile_for_the_wrong_kind_of_log(tmp_path: Path, truth: Truth) -> None:
    store = ros2_store()
    log = write_log(tmp_path / "r", "ros2-sqlite3", ros_messages(truth, store), store)
    with pytest.raises(LogError, match=r"profile ulog reads ulog logs, not ros2-sqlite3"):
        ingest_log(LogPath(log, LogFormat.ROS2_SQLITE3), tmp_path / "out", builtin_profile("ulog"))


@pytest.mark.parametrize(
    ("document", "match"),
    [
        ({"bass": "ros"}, r"unknown key 'bass' for base ros"),
        ({"base": "ros2"}, r"base: unknown profile 'ros2'"),
        ({"battery": {"voltage": "v"}}, r"\[battery\]: unknown key 'voltage' \(valid keys: topic"),
        ({"battery": {"current_sign": "up"}}, r"current_sign = 'up': expected one of auto"),
        ({"battery": {"unmeasured": "x"}}, r"unmeasured = 'x': expected a number"),
        ({"battery": {"unmeasured": float("nan")}}, r"unmeasured = nan is not finite"),
        ({"battery": {"voltage_v": "a..b"}}, r"voltage_v = 'a\.\.b': not a field path"),
        ({"battery": {"voltage_v": {"path": "v", "unit": 1}}}, r"unknown key 'unit'"),
        ({"battery": {"voltage_v": 3}}, r"expected a field path or \{path, scale\}"),
        (
            {"battery": {"type": "BatteryState"}},
            r"type = 'BatteryState': expected package/msg/Name",
        ),
        ({"battery": {"topic": ""}}, r"topic: must not be empty"),
        ({"battery": "x"}, r"\[battery\] must be a table"),
        ({"pose": {"frame": "nwu"}}, r"frame = 'nwu': expected one of enu, ned$"),
        ({"imu": {"frame": "ned"}}, r"frame = 'ned': expected one of flu, frd$"),
        ({"mode": {"modes": {"up": "hover"}}}, r"modes\.up = 'hover': expected one of drive"),
        ({"time": "gps"}, r"time = 'gps': expected one of auto, header, log"),
        ({"max_stamp_skew_s": -1}, r"max_stamp_skew_s = -1\.0: must be positive"),
        ({"only": "yes"}, r"only = 'yes': expected true or false"),
        ({"only": True}, r"only = true but no slot table is given"),
        ({"base": "ulog", "battery": {"type": "x/msg/Y"}}, r"unknown key 'type'"),
        ({"base": "ulog", "odometry": {}}, r"unknown key 'odometry' for base ulog"),
    ],
)
def test_profile_errors_name_the_key(document: dict[str, Any], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        profile_from_dict(document, "p.toml")


def test_profile_file_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("base = ros\n")
    with pytest.raises(ConfigError, match=r"bad\.toml is not valid TOML"):
        load_profile(bad)
    bad.write_bytes(b"\xff\xfe")
    with pytest.raises(ConfigError, match=r"bad\.toml"):
        load_profile(bad)


_KEYS = st.sampled_from(
    [
        "name",
        "base",
        "time",
        "only",
        "max_stamp_skew_s",
        "battery",
        "pose",
        "imu",
        "gnss",
        "mode",
        "attitude",
        "topic",
        "type",
        "stamp",
        "voltage_v",
        "current_a",
        "soc",
        "modes",
        "current_sign",
        "soc_scale",
        "unmeasured",
        "frame",
        "velocity_frame",
        "path",
        "scale",
        "x_m",
        "qw",
        "frame_id",
    ]
) | st.text(max_size=8)
_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats()
    | st.text(max_size=12)
    | st.sampled_from(["ros", "ulog", "px4-ros2", "auto", "header", "enu", "ned", "percent"]),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(_KEYS, inner, max_size=4),
    max_leaves=12,
)


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(_KEYS, _VALUES, max_size=6))
def test_fuzz_profile_documents(document: dict[str, Any]) -> None:
    try:
        profile = profile_from_dict(document, "fuzz.toml")
    except ConfigError as err:
        assert str(err).startswith("fuzz.toml")
    else:
        assert profile.slots and profile.time in ("auto", "header", "log")


@settings(max_examples=200)
@given(st.text(max_size=80))
def test_fuzz_profile_text(text: str) -> None:
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return
    try:
        profile = profile_from_dict(document, "fuzz.toml")
    except ConfigError as err:
        assert str(err).startswith("fuzz.toml")
    else:
        assert profile.family.value in ("ros", "px4")


@given(st.text(min_size=1, max_size=10).filter(lambda k: k not in ("topic", "type", "stamp")))
def test_unknown_slot_keys_are_named(key: str) -> None:
    known = {*builtin_profile("ros").slot("gnss").values}  # type: ignore[union-attr]
    if key in known:
        return
    with pytest.raises(ConfigError) as caught:
        profile_from_dict({"gnss": {key: "x"}}, "k.toml")
    assert repr(key) in str(caught.value)
