"""ArduPilot logs: the real DataFlash flight of ../shared/data (row counts against pymavlink's own
reader, SI units, land state, vehicle facts) and MAVLink tlogs written with pymavlink's encoder;
both cut short and with bytes overwritten, each with its one warning and nothing lost silently."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pymavlink import DFReader
from typer.testing import CliRunner

from agpipe.cli.main import app
from agpipe.errors import LogError
from agpipe.logs import RunRecord, discover_logs, ingest_log, read_run
from tests.logs.dataflash_logs import write_dataflash
from tests.logs.mavlink_logs import TlogTruth, write_tlog

BIN = "arducopter_4s_flight_243s.bin"
# stream -> the DataFlash message it comes from in the ArduCopter 3.3 log
SOURCES = {"battery": "CURR", "pose": "EKF1", "imu": "IMU", "gnss": "GPS"}


def _ingest(path: Path, out: Path) -> RunRecord:
    (log,) = discover_logs([path]).logs
    return ingest_log(log, out)


def _pymavlink_counts(path: Path, types: list[str]) -> dict[str, int]:
    """Messages per type as pymavlink's own reader returns them (its recv_match loop)."""
    reader = DFReader.DFReader_binary(str(path))
    counts = dict.fromkeys(types, 0)
    while (msg := reader.recv_match(type=types)) is not None:
        counts[msg.get_type()] += 1
    return counts


@pytest.fixture(scope="module")
def bin_run(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, RunRecord]:
    out = tmp_path_factory.mktemp("arducopter")
    return out, _ingest(shared_data / "logs" / BIN, out)


def test_dataflash_every_stream_with_pymavlinks_counts(
    shared_data: Path, bin_run: tuple[Path, RunRecord]
) -> None:
    _, run = bin_run
    expected = _pymavlink_counts(shared_data / "logs" / BIN, list(SOURCES.values()))
    assert {s: run.counts[s] for s in SOURCES} == {s: expected[m] for s, m in SOURCES.items()}
    assert run.format == "dataflash" and run.profile == "ardupilot"
    assert run.topics["battery"] == ("CURR",) and run.topics["pose"] == ("EKF1",)
    assert run.time_is_utc and not run.simulated and not run.warnings
    assert run.duration_s == pytest.approx(242.6, abs=0.2)


def test_dataflash_values_in_si_units(bin_run: tuple[Path, RunRecord]) -> None:
    out, run = bin_run
    tables = read_run(out, run.run_id)
    battery = tables["battery"]
    # CURR logs centivolts and centiamps: 1654 cV is 16.54 V (MANIFEST: 14.9-16.5 V, 0.5-27.4 A)
    assert battery["voltage_v"].between(14.9, 16.6).all()
    assert battery["current_a"].min() == pytest.approx(0.52) and battery["current_a"].max() < 27.5
    assert any("CURR units (no FMTU" in n and "Volt cV" in n for n in run.notes)
    gnss = tables["gnss"].dropna()
    assert gnss["lat_deg"].between(-35.37, -35.36).all()  # Canberra, Australia
    assert gnss["lon_deg"].between(149.16, 149.17).all()
    imu, pose = tables["imu"], tables["pose"]
    on_ground = imu[imu["t_ns"] < imu["t_ns"].iloc[0] + 30e9]
    assert on_ground["az_mps2"].median() == pytest.approx(9.8, abs=0.3)  # FLU: z up
    assert np.abs(pose["roll_rad"]).median() < 0.2  # radians, not degrees
    # the log ends in the air: the EKF's height is up (ENU), a few metres above the start
    assert pose["z_m"].iloc[-1] > 1.0
    # 2023 firmware or 2015: the clock is UTC from the GPS week and milliseconds
    assert str(np.datetime64(int(battery["t_ns"].iloc[0]), "ns"))[:10] == "2015-11-21"


def test_dataflash_airborne_from_its_land_state_and_vehicle_facts(
    bin_run: tuple[Path, RunRecord],
) -> None:
    out, run = bin_run
    mode = read_run(out, run.run_id)["mode"]
    # EV NOT_LANDED at 82.8 s after boot, 71.4 s after the first message; no landing logged
    assert list(mode["mode"]) == ["drive", "fly"]
    assert (mode["t_ns"].iloc[1] - mode["t_ns"].iloc[0]) / 1e9 == pytest.approx(71.4, abs=0.1)
    assert any("land detector (EV" in n for n in run.notes)
    facts = next(json.loads(n[len("vehicle: ") :]) for n in run.notes if n.startswith("vehicle: "))
    assert facts["kind"] == "multirotor" and facts["rotors"] == 4
    assert facts["cells"] == 4 and facts["capacity_mah"] == 5200.0
    assert any("LOITER at 11.5 s" in n and "ACRO" in n for n in run.notes)


def test_dataflash_cut_short_keeps_what_was_read(shared_data: Path, tmp_path: Path) -> None:
    data = (shared_data / "logs" / BIN).read_bytes()
    cut = tmp_path / "cut.bin"
    cut.write_bytes(data[: len(data) // 2 + 7])
    run = _ingest(cut, tmp_path / "out")
    expected = _pymavlink_counts(cut, list(SOURCES.values()))
    assert {s: run.counts[s] for s in SOURCES} == {s: expected[m] for s, m in SOURCES.items()}
    (warning,) = run.warnings
    assert "cut.bin: the file ends inside the" in warning and "cut short" in warning
    assert "after boot, whatever was logged after is lost" in warning


def test_dataflash_damaged_bytes_are_counted(shared_data: Path, tmp_path: Path) -> None:
    data = bytearray((shared_data / "logs" / BIN).read_bytes())
    reader = DFReader.DFReader_binary(str(shared_data / "logs" / BIN))
    where = reader.offsets[reader.name_to_id["CURR"]][1000]
    data[where] = 0  # the header of one CURR message: that message is lost
    bad = tmp_path / "flipped.bin"
    bad.write_bytes(bytes(data))
    run = _ingest(bad, tmp_path / "out")
    assert run.counts["battery"] == 2383  # one fewer than the intact log
    (warning,) = run.warnings
    assert f"the first at byte {where}" in warning and "messages in them are lost" in warning


def test_dataflash_damaged_format_record_is_one_error(shared_data: Path, tmp_path: Path) -> None:
    data = bytearray((shared_data / "logs" / BIN).read_bytes())
    data[100] ^= 0xFF  # inside the FMT record of PARM: its format string
    bad = tmp_path / "fmt.bin"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogError, match=r"fmt.bin: not a readable DataFlash log"):
        _ingest(bad, tmp_path / "out")


@pytest.fixture(scope="module")
def tlog(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, TlogTruth]:
    path = tmp_path_factory.mktemp("tlog") / "flight.tlog"
    return path, write_tlog(path)


def test_tlog_streams_units_and_land_state(tlog: tuple[Path, TlogTruth], tmp_path: Path) -> None:
    path, truth = tlog
    run = _ingest(path, tmp_path / "out")
    assert run.format == "tlog" and run.profile == "ardupilot" and not run.warnings
    sources = {"battery": "SYS_STATUS", "pose": "LOCAL_POSITION_NED", "imu": "RAW_IMU"}
    assert {s: run.counts[s] for s in sources} == {s: truth.counts[m] for s, m in sources.items()}
    assert run.counts["gnss"] == truth.counts["GPS_RAW_INT"]
    tables = read_run(tmp_path / "out", run.run_id)
    battery = tables["battery"]
    assert battery["voltage_v"].to_numpy() == pytest.approx(truth.voltage_v)  # from mV
    assert battery["current_a"].max() == pytest.approx(truth.hover_current_a)  # from cA
    assert battery["soc"].to_numpy() == pytest.approx(0.8)  # from %
    assert tables["imu"]["az_mps2"].to_numpy() == pytest.approx(9.80665)  # 1000 mG, FLU
    assert tables["pose"]["z_m"].max() == pytest.approx(10.0)  # NED down -10 m is 10 m up
    assert tables["gnss"]["lat_deg"].to_numpy() == pytest.approx(-35.3632)  # from degE7
    mode = tables["mode"]
    assert list(mode["mode"]) == ["drive", "fly", "drive"]
    times = (mode["t_ns"] - run.start_ns).to_numpy() / 1e9
    assert times[1:] == pytest.approx([truth.takeoff_s, truth.landing_s], abs=1.0)
    facts = next(json.loads(n[len("vehicle: ") :]) for n in run.notes if n.startswith("vehicle: "))
    assert facts == {
        "capacity_mah": 5200.0,
        "cells": 4,
        "firmware": "ArduCopter V4.3.7 (abcdef12)",
        "frame": "QUAD/X FRAME_CLASS=1",
        "kind": "multirotor",
        "mav_type": 2,
        "rotors": 4,
    }
    assert "MAVLink vehicle: system 1, component 1" in run.notes  # not the GCS (255)


def test_tlog_mavlink1(tmp_path: Path) -> None:
    truth = write_tlog(tmp_path / "v1.tlog", seconds=12.0, mavlink2=False)
    run = _ingest(tmp_path / "v1.tlog", tmp_path / "out")
    assert run.counts["battery"] == truth.counts["SYS_STATUS"] and not run.warnings


def test_tlog_cut_short(tlog: tuple[Path, TlogTruth], tmp_path: Path) -> None:
    path, truth = tlog
    data = path.read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[: len(data) // 2 + 5])
    run = _ingest(cut, tmp_path / "out")
    assert 0 < run.counts["battery"] < truth.counts["SYS_STATUS"]
    (warning,) = run.warnings
    assert warning.startswith("cut.tlog: the file ends inside a ") and "cut short" in warning


def test_tlog_flipped_bytes_are_counted(tlog: tuple[Path, TlogTruth], tmp_path: Path) -> None:
    path, truth = tlog
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x55  # inside one packet: its CRC fails
    bad = tmp_path / "flipped.tlog"
    bad.write_bytes(bytes(data))
    run = _ingest(bad, tmp_path / "out")
    lost = sum(truth.counts[m] for m in ("SYS_STATUS", "LOCAL_POSITION_NED", "RAW_IMU"))
    kept = run.counts["battery"] + run.counts["pose"] + run.counts["imu"]
    assert any("failed their CRC" in w or "start no MAVLink packet" in w for w in run.warnings)
    assert lost - kept <= 1  # at most the one damaged packet, and it is said


def test_tlog_garbage_is_one_error(tmp_path: Path) -> None:
    bad = tmp_path / "noise.tlog"
    bad.write_bytes(b"\x00" * 8 + b"\xfe" + bytes(range(200)))
    with pytest.raises(LogError, match=r"noise.tlog: not a readable MAVLink telemetry log"):
        _ingest(bad, tmp_path / "out")


def test_cli_prints_one_warning_for_a_cut_tlog(
    tlog: tuple[Path, TlogTruth], tmp_path: Path
) -> None:
    path, _ = tlog
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(path.read_bytes()[:20_000])
    result = CliRunner().invoke(app, ["ingest", str(cut), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    lines = [line for line in result.output.splitlines() if line.strip().startswith("warning:")]
    assert len(lines) == 1 and "cut.tlog: the file ends inside" in lines[0], result.output


def test_dataflash_with_fmtu_units_and_two_packs(tmp_path: Path) -> None:
    """A log as ArduPilot 3.5 on writes it: units from FMTU (Curr in mA here), two battery
    instances, no GPS (boot time, said once)."""
    n = write_dataflash(tmp_path / "fmtu.bin")
    run = _ingest(tmp_path / "fmtu.bin", tmp_path / "out")
    assert run.counts == {"battery": n}  # pack 0 only
    battery = read_run(tmp_path / "out", run.run_id)["battery"]
    assert battery["voltage_v"].to_numpy() == pytest.approx(16.0)
    assert battery["current_a"].to_numpy() == pytest.approx(14.0)  # 14000 mA
    assert battery["temperature_c"].to_numpy() == pytest.approx(25.0)
    assert battery["soc"].to_numpy() == pytest.approx(0.8)
    assert "BAT units (FMTU): Volt V, Curr mA, RemPct %, Temp degC; converted to SI" in run.notes
    assert "BAT: 2 instances (Inst) logged; used Inst = 0" in run.notes
    (warning,) = run.warnings
    assert "no GPS time" in warning and not run.time_is_utc


def test_tlog_pose_from_global_position_without_a_local_one(tmp_path: Path) -> None:
    truth = write_tlog(tmp_path / "global.tlog", seconds=20.0, local_position=False)
    run = _ingest(tmp_path / "global.tlog", tmp_path / "out")
    assert run.topics["pose"] == ("GLOBAL_POSITION_INT", "ATTITUDE")
    assert run.counts["pose"] == truth.counts["GLOBAL_POSITION_INT"]
    pose = read_run(tmp_path / "out", run.run_id)["pose"]
    assert pose["z_m"].max() == pytest.approx(10.0, abs=0.05)  # relative_alt mm, up
    assert pose["vy_mps"].to_numpy() == pytest.approx(0.1)  # vx 10 cm/s north is ENU y
    assert pose["x_m"].isna().all()  # no local position: not made up from lat/lon
