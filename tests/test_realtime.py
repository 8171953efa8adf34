"""hover-twin serve / drive: packets, bit identity with runs, holding and counting, garbage, faults, signals.

Timing is never asserted here (that is scripts/bench_realtime.py's job): the tests that count late
commands make them late by whole periods on purpose, with a budget far beyond any scheduling delay.
"""

from __future__ import annotations

import json
import math
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hover_twin.config import build_config
from hover_twin.core.sensor import encoder_counts, encoder_resolution, rebuild
from hover_twin.realtime import packets
from hover_twin.realtime.client import Client, Driver
from hover_twin.realtime.server import Server, StopFlag, open_socket
from hover_twin.result import COL_VOLTAGE, N_STATE_COLS, ExitStatus
from hover_twin.plant import cached_plant
from hover_twin.core.simulation import simulate

ROOT = Path(__file__).resolve().parent.parent
# the layout as the documentation (docs/realtime.md) gives it, written here from the text, not taken from the package
STATE_FORMAT, COMMAND_FORMAT = "<4sIdiiiI", "<4sIdddd"
NOISELESS = {"sensor": {"noise": 0.0}}
GENEROUS_S = 0.5  # budget: a command is late only when a test makes it so


def config_of(duration: float, **tables):
    return build_config({**NOISELESS, "scenario": {"duration": duration}, **tables})


# -- the packets ----------------------------------------------------------------------------------


def test_packets_have_the_documented_layout():
    assert struct.calcsize(STATE_FORMAT) == 32 and struct.calcsize(COMMAND_FORMAT) == 40
    assert packets.STATE.format == STATE_FORMAT and packets.COMMAND.format == COMMAND_FORMAT
    data = struct.pack(STATE_FORMAT, b"HTS1", 7, 0.014, -3, 5, 4096, 1)  # what the server packs into its buffer
    assert packets.unpack_state(data) == packets.State(7, 0.014, (-3, 5, 4096), 1)
    assert packets.unpack_state(data[:-1]) is None and packets.unpack_state(b"XXXX" + data[4:]) is None
    cmd = packets.pack_command(9, (1.0, 2.0, 3.0, 4.5))
    assert cmd == struct.pack(COMMAND_FORMAT, b"HTC1", 9, 1.0, 2.0, 3.0, 4.5)
    assert packets.COMMAND.unpack(cmd) == (b"HTC1", 9, 1.0, 2.0, 3.0, 4.5)  # what the server reads
    assert (packets.RUNNING, packets.COMPLETED, packets.FAULT, packets.INTERRUPTED) == (0, 1, 2, 3)


def test_counts_of_a_rebuilt_measurement_are_the_counts_over_the_tilt_range_and_every_yaw():
    res = encoder_resolution(8192)
    assert res == packets.RESOLUTION_RAD
    q, counts, ones = np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3, dtype=np.int64), np.ones(4)
    tilts = range(-860, 861, 43)  # +/- 37.8 deg
    for yaw in range(-4096, 4097):
        roll, pitch = tilts[yaw % len(tilts)], tilts[(yaw // len(tilts)) % len(tilts)]
        rebuild(roll * res, pitch * res, yaw * res, ones, q)
        encoder_counts(q, res, counts)
        assert tuple(counts) == (roll, pitch, yaw)


@pytest.mark.parametrize("text, expected", [("127.0.0.1:5", ("127.0.0.1", 5)), (":0", ("127.0.0.1", 0)), ("[::1]:7", ("::1", 7)), ("host", ("host", 18920))])
def test_addresses(text, expected):
    assert packets.parse_address(text, "--bind") == expected


@pytest.mark.parametrize("text", ["a:b", "h:70000", "[::1", "1:2:3", "", "   "])
def test_bad_addresses(text):
    with pytest.raises(ValueError, match="--bind"):
        packets.parse_address(text, "--bind")


# -- an in-process server (a thread) and clients ------------------------------------------------


class Capture:
    """A feed that keeps every chunk's rows and timing series."""

    error = None

    def __init__(self):
        self.rows, self.late = [], []

    def put(self, k0, raw, q_des, timing):
        self.rows.append(raw.copy())
        self.late.append(timing[2][: raw.shape[0]].copy())

    @property
    def raw(self):
        return np.concatenate(self.rows) if self.rows else np.zeros((0, N_STATE_COLS + 3))


class Served:
    def __init__(self, config, budget_s=GENEROUS_S):
        self.server = Server(config, cached_plant(config.plant, config.rates), open_socket("127.0.0.1", 0), budget_s=budget_s)
        self.port = self.server.address[1]
        self.feed, self.stop, self.result = Capture(), StopFlag(), None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        try:
            if self.server.wait_for_peer(self.stop):
                self.result = self.server.run(self.feed, self.stop)
                self.server.send_final(self.result[0])
        finally:
            self.server.close()

    def join(self, timeout=60.0):
        self.thread.join(timeout)
        if self.thread.is_alive():
            self.stop.signals.append(signal.SIGTERM)
            self.thread.join(5.0)
            raise AssertionError("the server did not end")


class RawClient:
    """A client from the packet layout alone."""

    def __init__(self, port):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(("127.0.0.1", port))
        self.sock.settimeout(10.0)

    def hello(self):
        self.send(0xFFFFFFFF, (0.0, 0.0, 0.0, 0.0))

    def send(self, k, volts):
        self.sock.send(struct.pack(COMMAND_FORMAT, b"HTC1", k, *volts))

    def state(self):
        data = self.sock.recv(100)
        assert len(data) == 32
        magic, k, t, roll, pitch, yaw, status = struct.unpack(STATE_FORMAT, data)
        assert magic == b"HTS1"
        return k, t, (roll, pitch, yaw), status

    def close(self):
        self.sock.close()


def volts_of(k):
    """Distinct voltages per period, inside [V_b, V_max]."""
    return (3.0 + 1e-3 * k, 3.1 + 1e-3 * k, 3.2 + 1e-3 * k, 3.3 + 1e-3 * k)


def play(port, answer, *, limit=10_000):
    """A raw client that calls answer(client, k, t, counts) for every running state; the final state."""
    client = RawClient(port)
    try:
        client.hello()
        for _ in range(limit):
            k, t, counts, status = client.state()
            if status != packets.RUNNING:
                return k, t, counts, status
            answer(client, k, t, counts)
        raise AssertionError("no final state")
    finally:
        client.close()


@pytest.mark.parametrize("controller", ["paper", "lqr"])
def test_drive_reproduces_the_run_bit_for_bit_when_no_command_is_late(controller):
    config = config_of(1.0, controller={"name": controller}, faults={"sensor_delay_periods": 2, "encoder_dropout_probability": 0.05})
    served = Served(config)
    with Client(("127.0.0.1", served.port)) as client:
        result = Driver(config).run(client)
    served.join()
    run = simulate(config)
    stats = served.server.stats
    assert served.result == (ExitStatus.COMPLETED, "") and result.final.status == packets.COMPLETED
    assert stats.held == 0 and stats.dropped_packets == 0 and stats.periods == run.n == result.answered == 500
    raw = served.feed.raw
    # the state, what was measured, the applied voltages, the flags: bit for bit
    np.testing.assert_array_equal(raw[:, :N_STATE_COLS], run.raw[:, :N_STATE_COLS])
    if controller == "lqr":  # a voltage controller's u is eq. (5) of its command on both sides
        np.testing.assert_array_equal(raw[:, N_STATE_COLS:], run.raw[:, N_STATE_COLS : N_STATE_COLS + 3])
    else:  # the paper's u is its own; the server's is eq. (5) of the voltages it got
        np.testing.assert_allclose(raw[:, N_STATE_COLS:], run.raw[:, N_STATE_COLS : N_STATE_COLS + 3], rtol=1e-9, atol=1e-9)


def test_with_noise_the_counts_carry_it_and_the_loop_still_closes():
    config = build_config({"scenario": {"duration": 0.2}})  # the default 10 % noise
    served = Served(config)
    with Client(("127.0.0.1", served.port)) as client:
        result = Driver(config).run(client)
    served.join()
    run = simulate(config)
    assert result.final.status == packets.COMPLETED and served.server.stats.held == 0
    raw = served.feed.raw
    np.testing.assert_array_equal(raw[0, :19], run.raw[0, :19])  # the server's first (noisy) measurement is the run's
    # the client's, rebuilt from the counts of that noisy measurement, is not the run's: another command from the start
    assert np.abs(raw[0, COL_VOLTAGE] - run.voltage_V[0]).max() > 0


def test_a_client_from_the_packet_layout_alone_closes_the_loop():
    config = config_of(0.4, scenario={"name": "custom", "duration": 0.4, "initial_euler_deg": [3.0, 0.0, 0.0], "track_axis": "none"})
    served = Served(config)
    sent, rolls = {}, []

    def level_roll(client, k, t, counts):  # a P law on the roll count: V4^2 - V2^2 pushes roll back
        roll = counts[0] * 2 * math.pi / 8192
        rolls.append(roll)
        du = -400.0 * roll
        v = (3.0, math.sqrt(9.0 + max(-du, 0.0)), 3.0, math.sqrt(9.0 + max(du, 0.0)))
        sent[k] = v
        client.send(k, v)

    final = play(served.port, level_roll)
    served.join()
    assert final[3] == packets.COMPLETED and final[0] == 200 and served.server.stats.on_time == 200
    np.testing.assert_array_equal(served.feed.raw[:, COL_VOLTAGE], np.array([sent[k] for k in range(200)]))
    assert abs(rolls[-1]) < abs(rolls[0]) / 2  # the loop closed: the roll came down


def test_the_example_of_a_users_own_controller_levels_the_frame():
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import hil_example
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    config = build_config({"scenario": {"name": "custom", "duration": 4.0, "track_axis": "none"}})  # 10 deg starts, 10 % noise
    served = Served(config)
    final = hil_example.run(f"127.0.0.1:{served.port}")
    served.join()
    assert final.status == packets.COMPLETED and served.server.stats.periods == 2000
    from hover_twin.quat import to_euler_array

    euler_deg = np.degrees(to_euler_array(served.feed.raw[:, 0:4]))
    assert np.abs(euler_deg[0]).min() > 9.0 and np.abs(euler_deg[-1]).max() < 2.0


def test_late_and_missing_commands_hold_the_previous_voltages_and_are_counted():
    served = Served(config_of(0.1), budget_s=1.0)  # three budgets run out here; an answered period does not use one up, even on a loaded machine

    def answer(client, k, t, counts):
        if k in (5, 10, 11):  # 5: never; 10: only after state 11 came (late, then held in 11); 11: never
            if k == 11:
                client.send(10, volts_of(10))
            return
        client.send(k, volts_of(k))

    final = play(served.port, answer)
    served.join()
    stats, v = served.server.stats, served.feed.raw[:, COL_VOLTAGE]
    assert final[3] == packets.COMPLETED and stats.periods == 50
    assert (stats.held, stats.late_arrivals, stats.held - stats.late_arrivals, stats.on_time) == (3, 1, 2, 47)
    assert stats.dropped_packets == 0
    np.testing.assert_array_equal(v[5], v[4])  # a DAC holds its output
    np.testing.assert_array_equal(v[10], v[9])
    np.testing.assert_array_equal(v[11], volts_of(10))  # the late command is the newest from its arrival on
    for k in set(range(50)) - {5, 10, 11}:
        np.testing.assert_array_equal(v[k], volts_of(k))
    np.testing.assert_array_equal(np.nonzero(np.concatenate(served.feed.late))[0], [5, 10, 11])


def test_a_command_of_1e300_v_is_limited_and_every_value_served_is_finite():
    """u of eq. (5) counts each voltage at most 1e5 V (every voltage a run applies is below): a client's
    1e300 V left the served rows (CSV, recording) with u2 = -inf, u3 = inf."""
    from hover_twin.core.actuator import MAX_SANE_VOLTAGE
    from hover_twin.result import COL_SAT_MASK, SimResult

    served = Served(config_of(0.05))
    states = []

    def answer(client, k, t, counts):
        states.append((k, t, counts))
        client.send(k, (3.0, 3.0, 1e300, 3.0) if k >= 5 else volts_of(k))

    final = play(served.port, answer)
    served.join()
    assert final[3] == packets.COMPLETED and served.result[0] is ExitStatus.COMPLETED
    raw = served.feed.raw
    assert raw.shape[0] == 25 and np.isfinite(raw).all()
    assert all(math.isfinite(t) for _, t, _ in states) and math.isfinite(final[1])
    np.testing.assert_array_equal(raw[5:, COL_VOLTAGE], [[3.0, 3.0, 24.0, 3.0]] * 20)  # limited to V_max, and flagged
    assert (raw[5:, COL_SAT_MASK] == 4).all() and (raw[:5, COL_SAT_MASK] == 0).all()
    result = SimResult(config=served.server.config, raw=raw, controller_signals=served.server.signal_names, quat_des_wxyz=np.zeros((25, 4)))
    np.testing.assert_array_equal(result.u[5:], [[0.0, MAX_SANE_VOLTAGE**2 - 9.0, MAX_SANE_VOLTAGE**2 - 9.0]] * 20)


def test_eq5_of_voltages_beyond_any_a_run_applies_is_finite_and_exact_below():
    from hover_twin.core.actuator import virtual_input

    v = np.array([[3.0, 1e300, -1e300, np.inf], [24.0, 2.0, 99_999.0, 7.0], [np.nan, 1.0, 1.0, 1.0]])
    u = virtual_input(v)
    assert np.isfinite(u[:2]).all() and np.isnan(u[2]).any()  # NaN stays NaN: the fault check sees it
    np.testing.assert_array_equal(u[1], [7.0**2 - 2.0**2, 99_999.0**2 - 24.0**2, 24.0**2 - 2.0**2 + 99_999.0**2 - 7.0**2])


def test_garbage_is_dropped_and_counted_and_the_run_goes_on():
    served = Served(config_of(0.1))
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    valid = struct.pack(COMMAND_FORMAT, b"HTC1", 0, 9.0, 9.0, 9.0, 9.0)

    def answer(client, k, t, counts):
        if k == 3:
            client.sock.send(valid[:39])  # size
            client.sock.send(valid + b"\0")  # size
            client.sock.send(b"\0" * 2000)  # size
            client.sock.send(b"HTS1" + valid[4:])  # magic
            client.send(k + 5, (9.0,) * 4)  # a period that has not come
            stranger.sendto(struct.pack(COMMAND_FORMAT, b"HTC1", k, 20.0, 20.0, 20.0, 20.0), ("127.0.0.1", served.port))  # sender
            for _ in range(500):  # a burst before the real command
                client.sock.send(b"garbage")
        client.send(k, volts_of(k))
        if k == 4:
            client.send(k, (9.0,) * 4)  # the same period again
            client.send(2, (9.0,) * 4)  # an older one

    try:
        final = play(served.port, answer)
    finally:
        stranger.close()
    served.join()
    stats = served.server.stats
    assert final[3] == packets.COMPLETED and stats.periods == 50 and stats.held == 0
    assert stats.dropped == {"size": 503, "magic": 1, "sender": 1, "period": 3}
    np.testing.assert_array_equal(served.feed.raw[:, COL_VOLTAGE], np.array([volts_of(k) for k in range(50)]))


# -- the command line -----------------------------------------------------------------------------


def cli(*args):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "hover_twin", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def wait_line(proc, text, timeout=90.0) -> str:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        ready, _, _ = select.select([proc.stderr], [], [], 0.5)
        if ready:
            line = proc.stderr.readline()
            if text in line:
                return line
            if line == "":
                break
    raise AssertionError(f"no line with {text!r} on stderr")


def finish(proc, timeout=120.0):
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def kill(*procs):
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait(10)


def write_config(tmp_path, text="[sensor]\nnoise = 0.0\n"):
    path = tmp_path / "rig.toml"
    path.write_text(text)
    return path


def test_serve_and_drive_on_the_command_line_reproduce_hover_twin_run(tmp_path):
    cfg = write_config(tmp_path)
    server = cli("serve", "--config", str(cfg), "--duration", "1", "--bind", "127.0.0.1:0", "--budget-ms", "500",
                 "--csv", str(tmp_path / "serve.csv"), "--stats", str(tmp_path / "stats.json"), "--rrd", str(tmp_path / "serve.rrd"))  # fmt: skip
    drive = None
    try:
        port = packets.announced_port(server, 90.0)
        drive = cli("drive", "--config", str(cfg), "--server", f"127.0.0.1:{port}")
        code, out, err = finish(drive)
        assert code == 0, err
        assert "500 states answered" in out and "completed" in out
        code, out, err = finish(server)
        assert code == 0, err
    finally:
        kill(server, *([drive] if drive else []))
    assert "late or missing commands" in out and "dropped packets" in out and "command latency p50 / p99 / max" in out
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["periods"] == 500 and stats["late_or_missing"] == 0 and stats["dropped_packets"] == 0
    for key in ("lateness_p50_us", "lateness_p99_us", "lateness_max_us", "latency_p50_us", "latency_p99_us", "latency_max_us", "cpu_fraction"):
        assert key in stats
    from hover_twin.cli import main

    assert main(["run", "--config", str(cfg), "--duration", "1", "--csv", str(tmp_path / "run.csv")]) == 0
    served = np.loadtxt(tmp_path / "serve.csv", delimiter=",", skiprows=1)
    ran = np.loadtxt(tmp_path / "run.csv", delimiter=",", skiprows=1)
    assert (tmp_path / "serve.csv").read_text().splitlines()[0] == (tmp_path / "run.csv").read_text().splitlines()[0]
    u = slice(15, 18)  # u1..u3: the paper's own against eq. (5) of the voltages the server got
    np.testing.assert_array_equal(np.delete(served, u, axis=1), np.delete(ran, u, axis=1))
    np.testing.assert_allclose(served[:, u], ran[:, u], rtol=1e-8, atol=1e-8)
    assert (tmp_path / "serve.rrd").read_bytes()[:3] == b"RRF"
    from rerun.chunk import RrdReader

    entities = {chunk.entity_path.lstrip("/") for chunk in RrdReader(tmp_path / "serve.rrd").stream().to_chunks()}
    assert {"timing/lateness_us", "timing/latency_us", "timing/late", "voltage/V"} <= entities


def test_nan_voltages_end_the_run_as_a_controller_fault(tmp_path):
    server = cli("serve", "--config", str(write_config(tmp_path)), "--duration", "1", "--bind", "127.0.0.1:0",
                 "--budget-ms", "500", "--csv", str(tmp_path / "serve.csv"))  # fmt: skip
    try:
        port = packets.announced_port(server, 90.0)

        def answer(client, k, t, counts):
            client.send(k, (math.nan, 3.0, 3.0, 3.0) if k == 7 else (3.0, 3.0, 3.0, 3.0))

        final = play(port, answer)
        code, out, err = finish(server)
    finally:
        kill(server)
    assert final[3] == packets.FAULT and final[0] == 7
    assert code == 3, err
    assert "controller fault" in out and "nan" in out
    assert len((tmp_path / "serve.csv").read_text().splitlines()) == 1 + 7


def test_sigterm_ends_server_and_drive_within_5_s_with_the_outputs_written(tmp_path):
    cfg = write_config(tmp_path)
    server = cli("serve", "--config", str(cfg), "--duration", "60", "--bind", "127.0.0.1:0", "--csv", str(tmp_path / "serve.csv"),
                 "--rrd", str(tmp_path / "serve.rrd"), "--stats", str(tmp_path / "stats.json"))  # fmt: skip
    drive = None
    try:
        port = packets.announced_port(server, 90.0)
        drive = cli("drive", "--config", str(cfg), "--server", f"127.0.0.1:{port}")
        wait_line(server, "running")
        time.sleep(1.0)  # a few hundred periods
        assert server.poll() is None and drive.poll() is None
        server.send_signal(signal.SIGTERM)
        t = time.monotonic()
        s_code, s_out, s_err = finish(server, timeout=10)
        d_code, d_out, d_err = finish(drive, timeout=10)
        assert time.monotonic() - t < 5.0
    finally:
        kill(server, *([drive] if drive else []))
    assert s_code == 130, s_err
    assert d_code == 130, d_err
    assert "interrupted" in s_out and "interrupted" in d_out
    rows = len((tmp_path / "serve.csv").read_text().splitlines()) - 1
    assert rows > 100
    assert json.loads((tmp_path / "stats.json").read_text())["periods"] == rows
    assert (tmp_path / "serve.rrd").read_bytes()[:3] == b"RRF"
    assert not list(tmp_path.glob("*.part"))


def test_sigterm_before_a_client_came(tmp_path):
    server = cli("serve", "--bind", "127.0.0.1:0", "--csv", str(tmp_path / "serve.csv"))
    try:
        packets.announced_port(server, 90.0)
        server.send_signal(signal.SIGTERM)
        code, out, err = finish(server, timeout=10)
    finally:
        kill(server)
    assert code == 130 and "interrupted before a client came" in out


@pytest.mark.parametrize(
    "args, flag",
    [
        (["serve", "--bind", "127.0.0.1:x"], "--bind"),
        (["serve", "--bind", "192.0.2.1:0"], "--bind"),  # an address of no interface here
        (["serve", "--budget-ms", "-1"], "--budget-ms"),
        (["serve", "--rt-priority", "100"], "--rt-priority"),
        (["drive", "--server", "127.0.0.1:1", "--timeout", "0.5"], "--server"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, flag, tmp_path):
    proc = cli(*args, "--csv", str(tmp_path / "x.csv")) if args[0] == "serve" else cli(*args)
    try:
        code, out, err = finish(proc, timeout=60)
    finally:
        kill(proc)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hover-twin: error:") and flag in lines[0], err
    assert not (tmp_path / "x.csv").exists()


def test_a_port_in_use_is_bad_input(tmp_path):
    taken = open_socket("127.0.0.1", 0)
    try:
        proc = cli("serve", "--bind", f"127.0.0.1:{taken.getsockname()[1]}")
        try:
            code, out, err = finish(proc, timeout=60)
        finally:
            kill(proc)
    finally:
        taken.close()
    assert code == 2 and "--bind" in err and "in use" in err


def test_an_output_that_cannot_be_written_is_one_line_and_exit_3(tmp_path):
    proc = cli("serve", "--bind", "127.0.0.1:0", "--csv", "/dev/full")
    try:
        code, out, err = finish(proc, timeout=60)
    finally:
        kill(proc)
    assert code == 3
    assert err.strip().splitlines()[-1] == "hover-twin: error: --csv /dev/full: No space left on device"


def test_hil_measurement_is_the_sensors_quaternion_of_the_counts():
    from hover_twin import hil
    from shims import GimbalSensor
    from hover_twin.params import SensorParams
    from hover_twin.quat import from_euler

    sensor, measurement = GimbalSensor(SensorParams(noise=0.0)), hil.Measurement()
    res = hil.RESOLUTION_RAD
    for counts in [(0, 0, 0), (114, -228, 4096), (-5, 7, -4095), (800, 800, 3000)]:
        q_true = from_euler(*(c * res for c in counts))
        expected = sensor.measure(*q_true, np.ones(4))
        np.testing.assert_array_equal(measurement.update(counts), expected)


def test_csv_to_standard_output_and_the_summary_to_standard_error(tmp_path):
    server = cli("serve", "--config", str(write_config(tmp_path)), "--duration", "0.1", "--bind", "127.0.0.1:0", "--budget-ms", "500", "--csv", "-")
    try:
        port = packets.announced_port(server, 90.0)
        final = play(port, lambda client, k, t, counts: client.send(k, volts_of(k)))
        code, out, err = finish(server)
    finally:
        kill(server)
    assert final[3] == packets.COMPLETED and code == 0, err
    lines = out.strip().splitlines()
    assert lines[0].startswith("time_s,roll_deg") and len(lines) == 1 + 50
    np.testing.assert_allclose(np.loadtxt(lines[1:], delimiter=",")[:, 11:15], np.array([volts_of(k) for k in range(50)]), rtol=1e-9)  # %.10g
    assert "late or missing commands" in err and "scenario" in err
