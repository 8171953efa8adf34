"""A learned policy's parameter table, ``[policy]``.

A light module (standard library only until a weights file is named: then :mod:`.mlp` reads it):
reading a config imports it, :mod:`.policy` (the compiled network) takes its table from here.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..param_checks import ParameterError


@dataclass(frozen=True)
class PolicyParams:
    """A learned policy's file (``hover_twin.controllers.mlp``; ``scripts/train_policy.py`` writes one), config table ``[policy]``.

    Attributes:
        weights: path of the .npz; a relative path is taken from the working directory, as
            ``scenario.reference``. ``""``: none (the policy controller then cannot run).

    Raises:
        ParameterError: on construction, ``policy.weights``, if it is not a string or names a
            missing or malformed file (refused with the config, before any run).
    """

    weights: str = ""

    def __post_init__(self):
        if not isinstance(self.weights, str):
            raise ParameterError("policy.weights", f"expected a path, got {self.weights!r}")
        if self.weights:
            from .mlp import read_policy

            read_policy(self.weights)


TABLES = {"policy": PolicyParams}
