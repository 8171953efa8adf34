"""Multiple shooting over a log: windows, their start states, the compiled replay, the residual.

After a lead-in (its voltages only set the actuator states), the log is cut into W windows of
L periods; window w starts at period k0 = lead-in + w L from its own attitude (roll, pitch, yaw)
and body rates omega_B, six numbers fitted with the plant (first guesses: a local cubic fit,
Savitzky-Golay, of the measured angles and its derivative). The rotors' speeds and the thrust
filter states at k0 are not free: they follow from the logged voltages before k0 through the
compiled model's own servo and filter constants (first-order responses to the held voltages,
from steady state at the first row, which the lead-in lets die out). The residual of a window is
the encoders' expected reading of the replayed attitude minus the measured angles at
t_k0 .. t_k0+L-1, per axis, yaw wrapped to [-180, 180), in degrees.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
from .. import _jit  # noqa: F401  (numba's cache folder, before any cached function)
import numba
import numpy as np
from scipy.signal import lfilter, savgol_filter

from .. import quat
from ..core import binding, entry, loop, open_loop
from ..core.mujoco_c import quiet_engine
from ..params import DisturbanceParams, FaultParams, PlantParams, RunConfig
from ..plant import DEFAULT_MODEL, Plant, build_plant, gimbal_state
from ..result import COL_QUAT
from ..logs import FlightLog

N_LOCAL = 6  # per window: roll, pitch, yaw (rad), omega_B (rad/s)
SMOOTHING_S = 0.1  # span of the Savitzky-Golay fit of the start-state guesses
SMOOTHING_ORDER = 3
PLANT_CACHE = 8


def euler_rates_to_body(euler: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """omega_B of Z-Y-X angle rates (rows of [roll, pitch, yaw] and their derivatives)."""
    r, p = euler[:, 0], euler[:, 1]
    dr, dp, dy = rates[:, 0], rates[:, 1], rates[:, 2]
    return np.column_stack(
        [dr - dy * np.sin(p), dp * np.cos(r) + dy * np.sin(r) * np.cos(p), -dp * np.sin(r) + dy * np.cos(r) * np.cos(p)]
    )


def expected_reading(quat_wxyz: np.ndarray, noise: float) -> np.ndarray:
    """Expected Z-Y-X angles the twin's sensor reads at attitudes quat_wxyz (..., 4), radians.

    The sensor multiplies each quaternion component by 1 + sigma n and normalises
    (:mod:`hover_twin.core.sensor`): the angles it reads are biased, about +sigma^2 of the angle
    (+1 % at the paper's sigma = 0.1, since E[1 / (1 + sigma n_w)] = 1 + sigma^2 + ...). The mean
    is taken to second order in sigma with the sigma points q_i (1 +/- sigma) of each component
    (exact for the sigma^2 term; 3 % of the bias off against a Monte Carlo mean at 10 deg).
    Without noise: the angles themselves (the encoders' rounding to a count has zero mean)."""
    q = np.asarray(quat_wxyz, dtype=float)
    f0 = quat.to_euler_array(q)
    if noise == 0.0:
        return f0
    acc = np.zeros_like(f0)
    for i in range(4):
        for sign in (1.0, -1.0):
            qs = q.copy()
            qs[..., i] *= 1.0 + sign * noise
            d = quat.to_euler_array(qs / np.linalg.norm(qs, axis=-1, keepdims=True)) - f0
            d[..., 2] = quat.wrap_angle(d[..., 2])
            acc += d
    return f0 + 0.5 * acc


class Windows:
    """The windows of one log and the replay of all of them for a given plant."""

    def __init__(
        self, log: FlightLog, config: RunConfig, length: int, model_path=DEFAULT_MODEL, lanes: int | None = None, lead_in: int = 0
    ):
        self.log = log
        # the replay applies the logged voltages: no injected faults and no disturbance torques of the base config
        self.config = dataclasses.replace(config, faults=FaultParams(), disturbance=DisturbanceParams())
        self.model_path = model_path
        self.length = int(length)
        self.lead_in = int(lead_in)  # periods before the first window: their voltages only set the actuator states
        self.count = max(log.n - self.lead_in, 0) // self.length
        self.starts = self.lead_in + np.arange(self.count, dtype=np.int64) * self.length
        self.n_periods = self.count * self.length  # in windows
        self.end = self.lead_in + self.n_periods
        self.voltage_V = np.ascontiguousarray(log.voltage_V[: self.end])
        meas = np.radians(log.angles_deg[self.lead_in : self.end])
        self.measured_rad = meas.reshape(self.count, self.length, 3)
        self.lanes = max(1, min(lanes or numba.get_num_threads(), self.count))
        self.run_state = np.zeros((self.lanes, loop.run_state_size(0)))
        self.rows = np.zeros((self.count, self.length, open_loop.ROW_WIDTH))
        self.faults = np.zeros((self.count, loop.N_FAULT))
        self.done = np.zeros(self.count, dtype=np.int64)
        self._plants: dict[PlantParams, tuple] = {}  # a few recent plants: finite differences alternate between them

    @property
    def residual_size(self) -> int:
        return self.n_periods * 3

    def initial_guess(self) -> np.ndarray:
        """(W, 6) start states from a local cubic fit of the measured angles (yaw unwrapped)."""
        angles = np.unwrap(np.radians(self.log.angles_deg), axis=0)
        dt = self.config.rates.control_dt
        span = max(SMOOTHING_ORDER + 2, round(SMOOTHING_S / dt))
        span += 1 - span % 2  # odd
        if span > self.log.n:
            span = self.log.n - 1 + self.log.n % 2
        if span <= SMOOTHING_ORDER:
            smooth, rates = angles, np.gradient(angles, dt, axis=0)
        else:
            smooth = savgol_filter(angles, span, SMOOTHING_ORDER, axis=0, mode="interp")
            rates = savgol_filter(angles, span, SMOOTHING_ORDER, deriv=1, delta=dt, axis=0, mode="interp")
        e, d = smooth[self.starts], rates[self.starts]
        return np.column_stack([e, euler_rates_to_body(e, d)])

    def _plant(self, params: PlantParams):
        """Compiled plant, its lanes' MjData and pointers, and the actuator states at each window start."""
        cached = self._plants.get(params)
        if cached is not None:
            return cached
        plant = build_plant(params, self.config.rates, self.model_path)
        datas = [plant.new_data() for _ in range(self.lanes)]
        replay_windows = entry.ReplayWindows(
            pointers=np.stack([open_loop.lane_pointers(plant, d) for d in datas]),
            sizes=binding.sizes(datas[0]),
            na=plant.model.na,
            run_params=binding.run_params(dataclasses.replace(self.config, plant=params)),  # the plant's thrust curve
            run_state=self.run_state,
            starts=self.starts,
            voltages=self.voltage_V,
            rows=self.rows,
            faults=self.faults,
            done=self.done,
        )
        cached = (plant, datas, replay_windows, self._actuator_states(plant))
        if len(self._plants) >= PLANT_CACHE:
            self._plants.pop(next(iter(self._plants)))
        self._plants[params] = cached
        return cached

    def _actuator_states(self, plant: Plant) -> tuple[np.ndarray, np.ndarray]:
        """Absolute rotor spin rates (W, n_rotors) and thrust filter states (W, na) at each window start.

        From the compiled model: spin servo i drives the rotor's absolute rate about z_B towards
        -gain/bias V_i with rate constant -bias / I_rotor (implicit in each physics step, as
        MuJoCo's implicitfast integrates it); a thrust actuator with filterexact dynamics moves its
        state towards V_i^2 by 1 - exp(-h / tau) per step. Both start in steady state at row 0.
        """
        m = plant.model
        h = m.opt.timestep
        substeps = self.config.rates.substeps
        # per physics step (ZOH), on the plant's thrust curve and slew-limited as the replay's apply has
        # them: the voltages an eq. (2) motor would need
        config = dataclasses.replace(self.config, plant=plant.params)
        w = np.zeros_like(self.voltage_V)
        loop.motor_history(self.voltage_V, binding.run_params(config), binding.initial_run_state(config, np.zeros(3)), w)
        v = np.repeat(w, substeps, axis=0)
        first = np.array(self.starts) * substeps  # physics step of each window start: state before it
        speed = np.zeros((self.count, len(plant.spin_actuators)))
        for j, a in enumerate(plant.spin_actuators):
            gain, bias = m.actuator_gainprm[a, 0], m.actuator_biasprm[a, 2]
            body = (
                m.jnt_bodyid[m.actuator_trnid[a, 0]]
                if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
                else m.site_bodyid[m.actuator_trnid[a, 0]]
            )
            rate = -bias * h / m.body_inertia[body, 2]
            alpha = 1.0 / (1.0 + rate)
            target = -gain / bias * v[:, j]
            y = lfilter([1.0 - alpha], [1.0, -alpha], target, zi=[alpha * target[0]])[0]
            speed[:, j] = np.where(first > 0, y[np.maximum(first - 1, 0)], target[0])
        act = np.zeros((self.count, m.na))
        for a in range(m.nu):
            if m.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_NONE:
                continue
            adr = m.actuator_actadr[a]
            alpha = math.exp(-h / m.actuator_dynprm[a, 0])
            target = v[:, plant.thrust_actuators.index(a)] ** 2
            y = lfilter([1.0 - alpha], [1.0, -alpha], target, zi=[alpha * target[0]])[0]
            act[:, adr] = np.where(first > 0, y[np.maximum(first - 1, 0)], target[0])
        return speed, act

    def start_states(self, plant: Plant, local: np.ndarray, speed: np.ndarray, act: np.ndarray):
        """qpos0 (W, nq), qvel0 (W, nv), act0 (W, max(na, 1)) of the windows' start states."""
        m = plant.model
        qpos = np.zeros((self.count, m.nq))
        qvel = np.zeros((self.count, m.nv))
        i, n = plant.pivot_qpos, plant.pivot_nq
        if plant.gimbal:
            qpos[:, i : i + n], qvel[:, plant.pivot_dof : plant.pivot_dof + 3] = gimbal_state(local[:, :3], local[:, 3:6])
        else:
            qpos[:, i : i + n] = quat.from_euler_array(local[:, :3])
            qvel[:, plant.pivot_dof : plant.pivot_dof + 3] = local[:, 3:6]
        for j, dof in enumerate(plant.spin_dof):  # hinge rate = absolute spin - the frame's omega_z
            qvel[:, dof] = speed[:, j] - local[:, 3 + 2]
        act0 = np.zeros((self.count, max(m.na, 1)))
        act0[:, : m.na] = act
        return qpos, qvel, act0

    def simulate(self, params: PlantParams, local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Replayed rows (W, L, ROW_WIDTH) and complete rows per window (W,)."""
        plant, datas, replay_windows, (speed, act) = self._plant(params)
        qpos0, qvel0, act0 = self.start_states(plant, np.asarray(local).reshape(self.count, N_LOCAL), speed, act)
        self.faults[:] = 0.0
        with quiet_engine():
            replay_windows(qpos0=qpos0, qvel0=qvel0, act0=act0)
        return self.rows, self.done

    def angles_rad(self, params: PlantParams, local: np.ndarray) -> np.ndarray:
        """(W, L, 3) the encoders' expected readings of the replayed attitude (Z-Y-X angles, see
        :func:`expected_reading`); NaN after a window that faulted."""
        rows, done = self.simulate(params, local)
        euler = expected_reading(rows[:, :, COL_QUAT], self.config.sensor.noise)
        for w in np.flatnonzero(done < self.length):
            euler[w, done[w] :] = np.nan
        return euler

    def residual_deg(self, params: PlantParams, local: np.ndarray) -> np.ndarray:
        """(W, L, 3) replayed minus measured angles in degrees, yaw wrapped."""
        diff = self.angles_rad(params, local) - self.measured_rad
        diff[..., 2] = quat.wrap_angle(diff[..., 2])
        return np.degrees(diff)
