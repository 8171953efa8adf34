"""What a real-time run counts and measures: commands on time, held, late, dropped packets, and
the period-start lateness and command latency as histograms of whole microseconds (exact
percentiles at 1 us, fixed memory whatever the duration)."""

from __future__ import annotations

import json

import numpy as np

HISTOGRAM_US = 100_000  # bins of 1 us; anything beyond lands in the last bin (the max is kept exactly)


class Histogram:
    """Counts of whole microseconds; :meth:`add` takes nanoseconds."""

    def __init__(self, bins: int = HISTOGRAM_US):
        self.counts = np.zeros(bins, dtype=np.int64)
        self.n = 0
        self.max_ns = 0

    def add(self, ns: int) -> None:
        if ns < 0:
            ns = 0
        us = ns // 1000
        self.counts[us if us < self.counts.shape[0] else self.counts.shape[0] - 1] += 1
        self.n += 1
        if ns > self.max_ns:
            self.max_ns = ns

    def percentile_us(self, q: float) -> float | None:
        """The smallest whole us at or below which a fraction q of the values lie; None when empty."""
        if self.n == 0:
            return None
        rank = max(1, int(np.ceil(q * self.n)))
        return float(np.searchsorted(np.cumsum(self.counts), rank))

    def figures(self, prefix: str) -> dict[str, float | None]:
        return {
            f"{prefix}_p50_us": self.percentile_us(0.50),
            f"{prefix}_p99_us": self.percentile_us(0.99),
            f"{prefix}_max_us": self.max_ns / 1000.0 if self.n else None,
        }


class ServerStats:
    """The counters of one served run."""

    DROP_REASONS = ("size", "magic", "sender", "period")

    def __init__(self, period_s: float, budget_s: float):
        self.period_s = period_s
        self.budget_s = budget_s
        self.periods = 0  # periods run
        self.on_time = 0  # periods whose own command came within the budget
        self.held = 0  # periods run on held voltages: their command was late or missing
        self.late_arrivals = 0  # commands that came after their period's budget
        self.dropped = dict.fromkeys(self.DROP_REASONS, 0)
        self.lateness = Histogram()
        self.latency = Histogram()
        self.cpu_s = 0.0
        self.wall_s = 0.0

    @property
    def dropped_packets(self) -> int:
        return sum(self.dropped.values())

    def as_dict(self) -> dict:
        periods = self.periods
        out = {
            "periods": periods,
            "period_us": self.period_s * 1e6,
            "budget_us": self.budget_s * 1e6,
            "commands_on_time": self.on_time,
            "late_or_missing": self.held,
            "late_arrivals": self.late_arrivals,
            "missing": self.held - self.late_arrivals,
            "late_fraction": self.held / periods if periods else 0.0,
            "dropped_packets": self.dropped_packets,
            "dropped": dict(self.dropped),
        }
        out.update(self.lateness.figures("lateness"))
        out.update(self.latency.figures("latency"))
        out["wall_s"] = self.wall_s
        out["cpu_s"] = self.cpu_s
        # CPU time of the whole server process (paced loop with its spin, output thread) per period, as a fraction of the period
        out["cpu_fraction"] = self.cpu_s / (periods * self.period_s) if periods else None
        return out

    def to_json(self) -> str:
        return json.dumps(self.as_dict(), indent=2) + "\n"

    def format(self) -> str:
        d = self.as_dict()

        def us(key: str) -> str:
            return "-" if d[key] is None else f"{d[key]:.0f}"

        rows = [
            ("periods", f"{d['periods']}"),
            ("late or missing commands", f"{d['late_or_missing']} ({d['late_arrivals']} late, {d['missing']} missing; {100 * d['late_fraction']:.3f} %)"),
            ("dropped packets", f"{d['dropped_packets']}" + (" (" + ", ".join(f"{k} {v}" for k, v in d["dropped"].items() if v) + ")" if d["dropped_packets"] else "")),
            ("period start lateness p50 / p99 / max", f"{us('lateness_p50_us')} / {us('lateness_p99_us')} / {us('lateness_max_us')} us"),
            ("command latency p50 / p99 / max", f"{us('latency_p50_us')} / {us('latency_p99_us')} / {us('latency_max_us')} us"),
            ("server CPU time per period", "-" if d["cpu_fraction"] is None else f"{100 * d['cpu_fraction']:.1f} % of the period"),
        ]
        width = max(len(k) for k, _ in rows)
        return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
