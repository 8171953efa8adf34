"""Many closed-loop runs advanced together: ``mujoco.batch.Batch`` for the physics, the paper's
controller, the sensor and eq. (6) vectorised over the runs with numpy.

Every run gives the same arrays as :func:`hover_twin.simulate.simulate` alone, bit for bit
(``tests/test_batch.py`` holds it to ``assert_array_equal``):

- ``Batch`` steps each simulation exactly as ``mj_step`` on its own ``MjData`` does;
- the per-period kernel performs the operations of :func:`hover_twin.kernel.fused_period` in the
  same order; numpy's ``+ - * /``, ``sqrt`` and ``floor`` are correctly rounded, so elementwise they
  equal Python's floats whatever the SIMD width;
- numpy's ``arctan2``/``arcsin``/``cos``/``sin`` are NOT (SIMD implementations: on this CPU they
  differ from ``math`` in the last bit for 4-9 % of 10^6 random arguments). With encoder tables (the
  default) the angles only choose an encoder count, so numpy's angles are used and the few whose
  count lies within ``NEAR_COUNT`` of a boundary (where a last-bit difference could change it) are
  recomputed with ``math``; the half-angle cosines and sines come from the kernel's own tables.
  Without tables (ideal or very fine encoders) every angle, cosine and sine is ``map(math.*, ...)``;
- sums over the four quaternion components are ``(4, nsim).sum(axis=0)``, which numpy adds row by
  row in the kernel's order;
- each run's reference and noise come from :func:`hover_twin.simulate.run_inputs` of its own config.

Runs whose plants differ in structure (rotors or not, motor lag or not, rotor reaction, tilt limit)
or in rates, duration or encoder resolution go to separate batches (:func:`group_key`); inside a
batch every run has its own compiled model (``Batch.set_models``), gains, estimates and limits.
A run that faults (non-finite command, MuJoCo reset or warning, |omega_B| beyond
``OMEGA_MAX_RAD_S``) stops there with the status and message the single run would give; the others
go on.
"""

from __future__ import annotations

import gc
import math
import mmap
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import mujoco
import mujoco.batch
import numpy as np

from .controller import make_controller
from .kernel import MAX_SANE_VOLTAGE_SUM, MAX_TABLE_COUNTS, _half_angle_tables
from .params import RunConfig
from .plant import Plant
from .result import COL_OMEGA, COL_SAT_MASK, N_STATE_COLS, ExitStatus, SimResult
from .sensor import encoder_resolution
from .simulate import OMEGA_MAX_RAD_S, cached_plant, initial_quat, run_inputs

NEAR_COUNT = 1e-9  # in counts: far beyond the few-ulp difference of numpy's and math's atan2/asin
N_TAIL = 25  # measured quat (4), V1..V4, saturation mask, 16 controller signals
DEFAULT_MAX_BATCH = 256  # runs per Batch; memory: n_periods x 40 x 8 bytes per run (3.2 MB for 20 s)
# Layout: raw is (run, period, column), so each run's table is one contiguous block (a SimResult
# without a copy, and metrics on contiguous columns); a period writes one row per run.

ProgressFn = Callable[[int], None]  # called with the number of periods just advanced


def group_key(config: RunConfig) -> tuple:
    """Runs with equal keys can share one Batch (same MjData layout, same loop shape)."""
    p = config.plant
    return (
        p.has_rotors,
        p.motor_time_constant > 0,
        p.rotor_reaction,
        p.tilt_limited,
        config.rates,
        config.n_periods,
        config.sensor.counts_per_rev,
    )


MADV_POPULATE_WRITE = getattr(mmap, "MADV_POPULATE_WRITE", 23)  # Linux >= 5.14


def _zeros_hugepages(shape: tuple[int, ...]) -> np.ndarray:
    """A zero float64 array whose memory is mapped up front.

    Fresh memory from np.zeros is mapped lazily, 4 KB at a time: the first write to each page
    faults, which cost about 1 s for the 400 MB of 125 runs x 20 s on this machine (as much as the
    whole controller). Mapping it in one go (MADV_POPULATE_WRITE, or MAP_POPULATE on older
    kernels) takes about 0.2 s.
    """
    nbytes = int(np.prod(shape)) * 8
    if nbytes < (8 << 20) or not hasattr(mmap, "MAP_ANONYMOUS"):
        return np.zeros(shape)
    flags = mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS
    try:
        buf = mmap.mmap(-1, nbytes, flags=flags)
        try:
            # no MADV_HUGEPAGE: with the usual defrag=madvise it makes the kernel compact memory
            # first, which took over 1 s here when memory was fragmented
            buf.madvise(MADV_POPULATE_WRITE)
        except OSError:  # an older kernel: let mmap populate the pages
            buf.close()
            buf = mmap.mmap(-1, nbytes, flags=flags | getattr(mmap, "MAP_POPULATE", 0))
    except (OSError, ValueError):
        return np.zeros(shape)
    return np.frombuffer(buf, dtype=np.float64).reshape(shape)  # anonymous memory reads as zeros


def _col(values) -> np.ndarray:
    return np.array(values, dtype=float)


@dataclass
class _RunState:
    rows: int = 0
    status: ExitStatus = ExitStatus.COMPLETED
    message: str = ""
    sat_seen: bool = False


class BatchRun:
    """A group of runs with equal :func:`group_key`, advanced together. Use once."""

    def __init__(self, configs: Sequence[RunConfig], plants: Sequence[Plant] | None = None, *, nthread: int = 1):
        if not configs:
            raise ValueError("no runs")
        keys = {group_key(c) for c in configs}
        if len(keys) != 1:
            raise ValueError("runs of different structure in one batch; group them with group_key")
        self.configs = list(configs)
        self.plants = list(plants) if plants is not None else [cached_plant(c.plant, c.rates) for c in configs]
        self.nsim = len(configs)
        c0, p0 = self.configs[0], self.plants[0]
        self.n = c0.n_periods
        self.rates = c0.rates
        self.with_spin = bool(p0.spin_actuators)
        self.nthread = nthread
        ctls = [make_controller(c.gains, c.estimates, c.rates.control_dt) for c in configs]
        self.names = tuple(ctls[0].signal_names)
        self.ncols = N_STATE_COLS + len(self.names)
        # per-run constants as (nsim,) arrays: an elementwise op on them equals the scalar op
        self.gain = [_col([c.law_gain[i] for c in ctls]) for i in range(3)]
        self.c = [_col([c.error_gain[i] for c in ctls]) for i in range(3)]
        self.zoh = [[_col([c.zoh[ax][j] for c in ctls]) for j in range(6)] for ax in range(3)]
        self.bumpless = np.array([c.bumpless for c in ctls])
        self.vb_sq = _col([float(c.actuator.bias_voltage) ** 2 for c in configs])
        self.vmax = _col([float(c.actuator.max_voltage) for c in configs])
        counts = c0.sensor.counts_per_rev
        self.res = encoder_resolution(counts)
        self.table = self.res != 0.0 and counts <= MAX_TABLE_COUNTS
        if self.table:
            cos_half, sin_half = _half_angle_tables(counts)
            self.cos_half, self.sin_half = np.array(cos_half), np.array(sin_half)
        # inputs, (n, 4, nsim), so that one period's values are contiguous
        # run_inputs depends on the scenario, the rates and the sensor only: runs that share them
        # (a grid with one seed) share one call's arrays
        inputs: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        for c in configs:
            key = (c.scenario, c.rates, c.sensor)
            if key not in inputs:
                inputs[key] = run_inputs(c)
        q_des, noise = zip(*(inputs[(c.scenario, c.rates, c.sensor)] for c in configs))
        self.q_des_runs = list(q_des)
        self.q_des = np.ascontiguousarray(np.stack(q_des, axis=2))  # (n, 4, nsim)
        self.noise = np.ascontiguousarray(np.stack(noise, axis=2))
        self._euler_des_cache: dict[int, np.ndarray] = {}
        self.states = [_RunState() for _ in configs]
        self.events: list[list[tuple[float, str]]] = [[] for _ in configs]
        self.raw = _zeros_hugepages((self.nsim, self.n, self.ncols))  # (run, period, column): each run's table contiguous

    # ------------------------------------------------------------------ the run

    def run(self, progress: ProgressFn | None = None, *, copy: bool = True) -> list[SimResult]:
        """One SimResult per run, in order. ``copy=False`` gives raw tables that are strided views
        into the batch's buffer (no copy; the buffer lives as long as any of them)."""
        start = time.perf_counter()
        gc_was_enabled = gc.isenabled()
        gc.disable()
        try:
            with np.errstate(all="ignore"):
                self._run(progress)
        finally:
            if gc_was_enabled:
                gc.enable()
        wall = (time.perf_counter() - start) / self.nsim
        return [self.result(i, wall, copy=copy) for i in range(self.nsim)]

    def result(self, i: int, wall_time_s: float = 0.0, *, copy: bool = True) -> SimResult:
        st = self.states[i]
        events = self.events[i]
        if st.message:
            events.append((st.rows * self.rates.control_dt, f"{st.status.value}: {st.message}"))
        q_des = self.q_des_runs[i]
        result = SimResult(
            config=self.configs[i],
            raw=self.raw[i, : st.rows].copy() if copy else self.raw[i, : st.rows],
            controller_signals=self.names,
            quat_des_wxyz=q_des if st.rows == len(q_des) else q_des[: st.rows],
            status=st.status,
            message=st.message,
            wall_time_s=wall_time_s,
            events=events,
        )
        if st.rows == len(q_des):
            # the desired Euler angles of runs that share one reference array: computed once
            # (the same function of the same array, so the same numbers as SimResult's own)
            cache = self._euler_des_cache
            if id(q_des) not in cache:
                cache[id(q_des)] = result.euler_des_deg
                result.euler_des_deg.flags.writeable = False  # shared from here on
            else:
                result.__dict__["euler_des_deg"] = cache[id(q_des)]
        return result

    def _make_batch(self) -> mujoco.batch.Batch:
        batch = mujoco.batch.Batch(self.plants[0].model, self.nsim, nthread=self.nthread)
        models = [p.model for p in self.plants]
        if any(m is not models[0] for m in models):
            batch.set_models(models)
        return batch

    def _run(self, progress: ProgressFn | None) -> None:
        nsim, n, raw = self.nsim, self.n, self.raw
        batch = self._make_batch()
        qpos, qvel, ctrl, tbind = batch.bind("qpos"), batch.bind("qvel"), batch.bind("ctrl"), batch.bind("time")
        pq = self.plants[0].pivot_qpos
        for i, c in enumerate(self.configs):
            qpos[i, pq : pq + 4] = initial_quat(c)
        batch.forward()
        warning = batch.warning  # (nsim, mjNWARNING, 2): [lastinfo, number], live
        warn_count = warning[:, :, 1]
        nq, nv = qpos.shape[1], qvel.shape[1]
        # columns of the state part: with rotors qpos (8) + qvel (7); without, the zero pads stay 0
        if self.with_spin:
            qpos_cols, qvel_cols = slice(0, nq), slice(nq, nq + nv)
        else:
            qpos_cols, qvel_cols = slice(0, 4), slice(8, 11)
        tail_cols = slice(15, 15 + N_TAIL)
        substeps = self.rates.substeps
        dt = self.rates.control_dt
        physics_dt = self.rates.physics_dt
        chunk = max(1, int(round(self.rates.control_hz)))
        omega_max_sq = OMEGA_MAX_RAD_S**2
        res, table = self.res, self.table
        quantised = res != 0.0
        # per-axis constants, (3, nsim): row i is axis i + 1 of the scalar kernel
        G = np.stack(self.gain)
        Cc = np.stack(self.c)
        A11, A12, A21, A22, B1, B2 = (np.stack([self.zoh[ax][j] for ax in range(3)]) for j in range(6))
        vb_sq, vmax, bumpless = self.vb_sq, self.vmax, self.bumpless
        atan2, asin, mcos, msin = math.atan2, math.asin, math.cos, math.sin
        where, sqrt, floor, minimum, maximum = np.where, np.sqrt, np.floor, np.minimum, np.maximum
        P = np.zeros((3, nsim))  # filter state p
        H = np.zeros((3, nsim))  # filter state eta
        Qprev = np.zeros((4, nsim))
        Qprev[0] = 1.0
        sign4 = np.array([1.0, -1.0, 1.0, -1.0])[:, None]
        bits4 = np.array([1.0, 2.0, 4.0, 8.0])[:, None]
        # CS rows: cr, cp, cy, sr, sp, sy. pairs: cy cp, sy sp, cy sp, sy cp
        pair_a, pair_b = [2, 5, 2, 5], [1, 4, 4, 1]
        # m = pairs[first_a] * CS[first_b] +/- pairs[second_a] * CS[second_b], as fused_period's
        # mw = cy cp cr + sy sp sr, mx = cy cp sr - sy sp cr, my = cy sp cr + sy cp sr, mz = sy cp cr - cy sp sr
        first_a, first_b = [0, 0, 2, 3], [0, 3, 0, 0]
        second_a, second_b = [1, 1, 3, 2], [3, 0, 3, 3]
        cyc_a, cyc_b = [1, 2, 0], [2, 0, 1]  # e_v cross terms: (qy dz - qz dy, qz dx - qx dz, qx dy - qy dx)
        if table:
            cos_half, sin_half = self.cos_half, self.sin_half
        active = np.ones(nsim, dtype=bool)
        ids = None  # None = every simulation
        states = self.states
        q_des_all, noise_all = self.q_des, self.noise
        dv_a = np.ascontiguousarray(q_des_all[:, 1:][:, cyc_a])  # e_v cross terms of the reference
        dv_b = np.ascontiguousarray(q_des_all[:, 1:][:, cyc_b])
        with_spin = self.with_spin
        CS = np.empty((6, nsim))
        num, den, ang = np.ones((3, nsim)), np.ones((3, nsim)), np.empty((3, nsim))  # row 1 unused in num/den

        def freeze():
            nonlocal ids
            ids = None if active.all() else np.nonzero(active)[0]

        k0 = 0
        while k0 < n and active.any():
            k1 = min(k0 + chunk, n)
            end = np.full(nsim, k1)  # first row not kept, per run, in this chunk
            end[~active] = k0
            chunk_active = active.copy()
            for k in range(k0, k1):
                row = raw[:, k]  # (nsim, ncols)
                qp = qpos.T  # (nq, nsim) views
                w, x, y, z = qp[pq], qp[pq + 1], qp[pq + 2], qp[pq + 3]
                # sensor, as fused_period: Z-Y-X angles, encoder counts, quaternion
                s_ = 2.0 * (w * y - z * x)
                s_ = minimum(maximum(s_, -1.0), 1.0)  # as the kernel's clamp, NaN passing through
                if table:
                    # only the encoder count of each angle is used: numpy's atan2/asin (within a few
                    # ulp of math's) give the same count unless the angle lies within 1e-9 counts of
                    # a count boundary; those few are recomputed with math's functions
                    yy = y * y
                    num[0] = 2.0 * (w * x + y * z)
                    num[2] = 2.0 * (w * z + x * y)
                    den[0] = 1.0 - 2.0 * (x * x + yy)
                    den[2] = 1.0 - 2.0 * (yy + z * z)
                    np.arctan2(num, den, out=ang)
                    np.arcsin(s_, out=ang[1])
                    t = ang / res + 0.5
                    fl = floor(t)
                    near = np.abs(t - fl - 0.5) > 0.5 - NEAR_COUNT  # within NEAR_COUNT of fl or fl + 1
                    if near.any():
                        for axis, i in zip(*np.nonzero(near)):
                            if axis == 1:
                                a_exact = asin(float(s_[i]))
                            else:
                                a_exact = atan2(float(num[axis, i]), float(den[axis, i]))
                            fl[axis, i] = math.floor(a_exact / res + 0.5)
                    counts = fl.astype(np.int64)
                    cos_half.take(counts, mode="wrap", out=CS[:3])
                    sin_half.take(counts, mode="wrap", out=CS[3:])
                else:
                    num_l = (2.0 * (w * x + y * z)).tolist() + (2.0 * (w * z + x * y)).tolist()
                    den_l = (1.0 - 2.0 * (x * x + y * y)).tolist() + (1.0 - 2.0 * (y * y + z * z)).tolist()
                    ry = list(map(atan2, num_l, den_l))
                    ang = np.array(ry[:nsim] + list(map(asin, s_.tolist())) + ry[nsim:]).reshape(3, nsim)
                    if quantised:
                        ang = res * floor(ang / res + 0.5)
                    half = (0.5 * ang).ravel().tolist()
                    CS[:3] = np.array(list(map(mcos, half))).reshape(3, nsim)
                    CS[3:] = np.array(list(map(msin, half))).reshape(3, nsim)
                pairs = CS[pair_a] * CS[pair_b]
                M = pairs[first_a] * CS[first_b] + (pairs[second_a] * CS[second_b]) * sign4
                M *= noise_all[k]
                # sums over axis 0 of a (4, nsim) array add row after row: ((a + b) + c) + d, the
                # kernel's order (numpy sums pairwise only along the contiguous axis)
                inv = 1.0 / sqrt((M * M).sum(axis=0))
                if k == 0:
                    inv = where(M[0] < 0.0, -inv, inv)
                else:
                    inv = where((M * Qprev).sum(axis=0) < 0.0, -inv, inv)
                Q = Qprev = M * inv
                # controller: error quaternion, filters by ZOH, law (30)
                Dq = q_des_all[k]
                qs, qv3 = Q[0], Q[1:]
                ds, dv = Dq[0], Dq[1:]
                es = (Q * Dq).sum(axis=0)
                E = (ds * qv3 - qs * dv) + (qv3[cyc_a] * dv_b[k] - qv3[cyc_b] * dv_a[k])
                if k == 0:
                    P = where(bumpless, Cc * E, P)
                F = P - Cc * E
                P, H, P_old, H_old = A11 * P + A12 * H + B1 * E, A21 * P + A22 * H + B2 * E, P, H
                U = G * F
                u1, u2, u3 = U
                # eq. (6) and the limit
                u_hat = 0.5 * (u1 - u2 + u3)
                a = where(u1 < 0.0, -u1, 0.0)
                b = where(u2 < 0.0, -u2, 0.0) - u_hat
                v2_sq = where(a > b, a, b) + vb_sq
                v1_sq = v2_sq + u_hat
                Vsq = np.stack((v1_sq, v2_sq, v1_sq + u2, v2_sq + u1))
                V = sqrt(where(Vsq < 0.0, 0.0, Vsq))
                sat = V > vmax
                V = where(sat, vmax, V)
                mask = (sat * bits4).sum(axis=0)
                bad = ~(V.sum(axis=0) < MAX_SANE_VOLTAGE_SUM)  # also True for NaN
                if bad.any():
                    for i in np.nonzero(bad & active)[0].tolist():
                        st = states[i]
                        st.status = ExitStatus.CONTROLLER_FAULT
                        st.message = f"non-finite or out-of-range command u = ({float(u1[i])!r}, {float(u2[i])!r}, {float(u3[i])!r})"
                        end[i] = k
                        active[i] = False
                    freeze()
                    if ids is not None and ids.size == 0:
                        break
                # row k: state at t_k, then the tail
                row[:, qpos_cols] = qpos
                row[:, qvel_cols] = qvel
                np.concatenate((Q, V, mask[None], U, E, es[None], P_old, H_old, F), out=row[:, tail_cols].T)
                ctrl[:, 0:4] = (V * V).T
                if with_spin:
                    ctrl[:, 4:8] = V.T
                failed: list[int] = []
                try:
                    batch.step(ids=ids, nstep=substeps)
                except mujoco.batch.SimulationError as exc:
                    failed = [int(i) for i in exc.ids]
                # MuJoCo warned inside this step (and may have reset the state): the run ends with row k
                if failed or (warn_count.any() and (warn_count.any(axis=1) & active).any()):
                    hit = set(failed) | set(np.nonzero(warn_count.any(axis=1) & active)[0].tolist())
                    for i in sorted(hit):
                        st = states[i]
                        st.status = ExitStatus.PHYSICS_FAULT
                        if i in failed:
                            st.message = f"MuJoCo error: {batch.error(i)}"
                        else:
                            st.message = f"MuJoCo warning: {', '.join(_warnings(warning[i])) or 'no warning counted'}"
                        end[i] = k + 1
                        active[i] = False
                    freeze()
                    if ids is not None and ids.size == 0:
                        break
            if progress is not None:
                progress(k1 - k0)
            # end of chunk: MuJoCo time, |omega_B| and the first saturation, per run (as ClosedLoop)
            for i in np.nonzero(chunk_active)[0].tolist():
                st = states[i]
                k = int(end[i])
                if st.status is ExitStatus.COMPLETED:
                    expected_time = k * dt
                    if abs(float(tbind[i]) - expected_time) > 0.5 * physics_dt:
                        st.status = ExitStatus.PHYSICS_FAULT
                        st.message = f"MuJoCo time {float(tbind[i]):.4f} s, expected {expected_time:.4f} s (a reset?)"
                        active[i] = False
                omega = raw[i, k0:k, COL_OMEGA]
                beyond = np.nonzero(np.einsum("ij,ij->i", omega, omega) > omega_max_sq)[0]
                if beyond.size:
                    k = k0 + int(beyond[0])
                    st.status = ExitStatus.DIVERGED
                    st.message = (
                        f"|omega_B| = {np.linalg.norm(raw[i, k, COL_OMEGA]):.1f} rad/s exceeds "
                        f"{OMEGA_MAX_RAD_S:g} rad/s at t = {k * dt:.3f} s"
                    )
                    active[i] = False
                st.rows = k
                if not st.sat_seen and k > k0:
                    sat_col = raw[i, k0:k, COL_SAT_MASK]
                    if sat_col.any():
                        st.sat_seen = True
                        first = k0 + int(np.argmax(sat_col != 0))
                        self.events[i].append((first * dt, f"a motor reached V_max = {self.configs[i].actuator.max_voltage:g} V"))
            freeze()
            k0 = k1


def _warnings(warning_row: np.ndarray) -> list[str]:
    """As simulate.physics_warnings: the named counters that rose, from a Batch's (mjNWARNING, 2) row."""
    return [f"{mujoco.mjtWarning(w).name} x{int(warning_row[w, 1])}" for w in range(warning_row.shape[0]) if warning_row[w, 1]]


def run_batch(
    configs: Sequence[RunConfig],
    *,
    nthread: int = 1,
    max_batch: int = DEFAULT_MAX_BATCH,
    plants: Sequence[Plant] | None = None,
    progress: ProgressFn | None = None,
) -> list[SimResult]:
    """Results of ``configs`` in their order, advanced in batches of at most ``max_batch`` runs
    of one :func:`group_key` each. ``plants`` (optional, one per config) replaces ``cached_plant``."""
    configs = list(configs)
    plants = list(plants) if plants is not None else None
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(configs):
        groups.setdefault(group_key(c), []).append(i)
    out: list[SimResult | None] = [None] * len(configs)
    for idx in groups.values():
        for j in range(0, len(idx), max_batch):
            part = idx[j : j + max_batch]
            sub_plants = [plants[i] for i in part] if plants is not None else None
            results = BatchRun([configs[i] for i in part], sub_plants, nthread=nthread).run(progress)
            for i, r in zip(part, results):
                out[i] = r
    return out  # type: ignore[return-value]
