"""What a run draws: the reference, the sensor noise, the gust normals and the encoder dropouts.

Each from its own generator seeded from ``sensor.seed``: the noise from the seed itself (as it
always was), the gusts and the dropouts from the child streams ``SeedSequence(seed,
spawn_key=(0,))`` and ``(1,)``, so switching gusts or dropouts on leaves the sensor noise alone.
Drawn chunk by chunk, which gives the same numbers as one draw for the whole run.
"""

from __future__ import annotations

import numpy as np

from ..params import RunConfig
from ..reference import desired_quat
from .disturbance import initial_gust
from .sensor import noise_multipliers

GUST_STREAM, DROPOUT_STREAM = (0,), (1,)


class RunInputs:
    """The inputs of one run, chunk by chunk; call :meth:`chunk` with consecutive ranges from 0."""

    def __init__(self, config: RunConfig):
        self.config = config
        seed = config.sensor.seed
        self.rng = np.random.default_rng(seed)
        d = config.disturbance
        self.gust_rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=GUST_STREAM)) if d.has_gust else None
        self.gust0 = initial_gust(d, self.gust_rng) if self.gust_rng is not None else np.zeros(3)
        p = config.faults.encoder_dropout_probability
        self.dropout_rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=DROPOUT_STREAM)) if p > 0 else None

    def chunk(self, k0: int, k1: int) -> tuple[np.ndarray, np.ndarray]:
        """(k1-k0, 4) quat_des_wxyz and noise rows."""
        t = np.arange(k0, k1) * self.config.rates.control_dt
        return desired_quat(self.config.scenario, t), noise_multipliers(self.rng, k1 - k0, self.config.sensor.noise)

    def plant_chunk(self, k0: int, k1: int) -> tuple[np.ndarray, np.ndarray]:
        """Gust normals ((k1-k0) x substeps, 3) and dropout uniforms (k1-k0,); empty when off."""
        m = k1 - k0
        gust = self.gust_rng.standard_normal((m * self.config.rates.substeps, 3)) if self.gust_rng is not None else np.zeros((0, 3))
        dropout = self.dropout_rng.random(m) if self.dropout_rng is not None else np.zeros(0)
        return gust, dropout
