"""A learned policy's file: a small multilayer perceptron and its scalings in one ``.npz`` (NumPy only, no torch).

``scripts/train_policy.py`` writes it; the ``policy`` controller (:mod:`.policy`) runs it in the
compiled core. Keys (every array float64 unless said):

- ``format``: the string :data:`FORMAT`;
- ``sizes`` (int): the layer widths [n_in, hidden..., n_out]; n_in = :data:`N_FEATURES`, n_out 3
  (``action = "virtual"``: u of eq. 5, V^2) or 4 (``"voltage"``: V1..V4);
- ``W0``, ``b0``, ``W1``, ``b1``, ...: layer i maps x (sizes[i]) to W_i x + b_i (W_i of shape
  (sizes[i+1], sizes[i]), PyTorch's layout); ``activation`` ("tanh" or "relu") after every layer
  but the last;
- ``obs_offset``, ``obs_scale`` (n_in): the network's input is (features - obs_offset) / obs_scale;
- ``action_offset``, ``action_scale`` (n_out): the command is action_offset + action_scale *
  clip(y, -1, 1), y the network's output (the mean action of the trained Gaussian policy);
- ``rate_cutoff_hz``, ``rate_damping``: the features' rate filter (see :mod:`.policy`);
- ``hold_periods`` (int, optional, default 1): the network runs every this many control periods
  (the first at t = 0) and its command is held in between, as it was trained; the features are
  updated every period;
- ``info`` (optional): a JSON string of how it was trained, kept for the record.

:func:`read_policy` refuses anything else with a :class:`~hover_twin.params.ParameterError` naming
``policy.weights`` (one line: the file and what is wrong).
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..param_checks import ParameterError

FORMAT = "hover_twin.policy/1"
N_FEATURES = 6  # e_v (3) and its filtered rate (3): see policy.py
ACTIVATIONS = ("tanh", "relu")  # the compiled core's codes 0, 1
ACTIONS = {"virtual": 3, "voltage": 4}  # action kind: outputs
MAX_LAYERS = 8
MAX_WIDTH = 256  # a policy is small; this keeps a malformed file from asking for a huge params array
MAX_HOLD = 1000
KEY = "policy.weights"


def _error(path, message: str) -> ParameterError:
    return ParameterError(KEY, f"{path}: {message}")


@dataclass(frozen=True, eq=False)
class PolicyFile:
    """A checked policy file: read-only arrays."""

    path: str
    sha256: str
    sizes: tuple[int, ...]
    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    activation: str
    obs_offset: np.ndarray
    obs_scale: np.ndarray
    action: str
    action_offset: np.ndarray
    action_scale: np.ndarray
    rate_cutoff_hz: float
    rate_damping: float
    hold_periods: int
    info: str

    def forward(self, x: np.ndarray) -> np.ndarray:
        """The command for raw features ``x`` (n_in, or a batch (n, n_in)) by NumPy: the reference the compiled control is tested against."""
        h = (np.asarray(x, dtype=np.float64) - self.obs_offset) / self.obs_scale
        act = np.tanh if self.activation == "tanh" else (lambda v: np.maximum(v, 0.0))
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ w.T + b
            if i < last:
                h = act(h)
        return self.action_offset + self.action_scale * np.clip(h, -1.0, 1.0)


def _string(data, path, key: str, choices=None) -> str:
    if key not in data.files:
        raise _error(path, f"no {key!r} in the file")
    value = data[key]
    if value.dtype.kind != "U" or value.shape != ():
        raise _error(path, f"{key!r} must be a string, got an array of {value.dtype} {value.shape}")
    text = str(value)
    if choices is not None and text not in choices:
        raise _error(path, f"{key} {text!r} is not one the compiled core knows ({', '.join(choices)})")
    return text


def _array(data, path, key: str, shape: tuple[int, ...], *, positive: bool = False) -> np.ndarray:
    if key not in data.files:
        raise _error(path, f"no {key!r} in the file")
    value = data[key]
    if value.dtype.kind not in "fiu":
        raise _error(path, f"{key!r} must hold numbers, got {value.dtype}")
    if value.shape != shape:
        raise _error(path, f"{key!r} has shape {value.shape}, the layer sizes want {shape}")
    value = value.astype(np.float64)
    if not np.all(np.isfinite(value)):
        raise _error(path, f"{key!r} holds a value that is not finite (NaN or inf)")
    if positive and not np.all(value > 0):
        raise _error(path, f"{key!r} must be > 0 everywhere")
    value.flags.writeable = False
    return value


def _scalar(data, path, key: str) -> float:
    value = _array(data, path, key, (), positive=True)
    return float(value)


@functools.lru_cache(maxsize=16)
def _read(resolved: str, mtime_ns: int, size: int, shown: str) -> PolicyFile:
    path = shown
    try:
        raw = Path(resolved).read_bytes()
    except OSError as exc:
        raise _error(path, f"cannot read it ({exc.strerror})") from None
    try:
        data = np.load(io.BytesIO(raw), allow_pickle=False)
    except (ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
        raise _error(path, f"not a policy .npz ({exc})") from None
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise _error(path, "not a policy .npz (a single array, not an archive)")
    try:
        with data:
            fmt = _string(data, path, "format")
            if fmt != FORMAT:
                raise _error(path, f"format {fmt!r}, expected {FORMAT!r}")
            if "sizes" not in data.files:
                raise _error(path, "no 'sizes' in the file")
            sizes_raw = data["sizes"]
            if sizes_raw.dtype.kind not in "iu" or sizes_raw.ndim != 1 or not 2 <= sizes_raw.size <= MAX_LAYERS + 1:
                raise _error(path, f"'sizes' must be 2..{MAX_LAYERS + 1} whole numbers, got {sizes_raw.dtype} {sizes_raw.shape}")
            sizes = tuple(int(v) for v in sizes_raw)
            action = _string(data, path, "action", tuple(ACTIONS))
            n_out = ACTIONS[action]
            if sizes[0] != N_FEATURES or sizes[-1] != n_out or min(sizes) < 1 or max(sizes) > MAX_WIDTH:
                raise _error(
                    path, f"layer sizes {list(sizes)}: the input must be {N_FEATURES} wide, the output {n_out} ({action}), "
                    f"every layer 1..{MAX_WIDTH}",
                )  # fmt: skip
            n_layers = len(sizes) - 1
            extra = sorted(k for k in data.files if k.startswith(("W", "b")) and k[1:].isdigit() and int(k[1:]) >= n_layers)
            if extra:
                raise _error(path, f"{extra[0]!r} beyond the {n_layers} layers 'sizes' names")
            weights = tuple(_array(data, path, f"W{i}", (sizes[i + 1], sizes[i])) for i in range(n_layers))
            biases = tuple(_array(data, path, f"b{i}", (sizes[i + 1],)) for i in range(n_layers))
            activation = _string(data, path, "activation", ACTIVATIONS)
            info = _string(data, path, "info") if "info" in data.files else ""
            hold = 1
            if "hold_periods" in data.files:
                raw_hold = data["hold_periods"]
                if raw_hold.dtype.kind not in "iu" or raw_hold.shape != () or not 1 <= int(raw_hold) <= MAX_HOLD:
                    raise _error(path, f"'hold_periods' must be a whole number in 1..{MAX_HOLD}, got {raw_hold!r}")
                hold = int(raw_hold)
            return PolicyFile(
                path=shown, sha256=hashlib.sha256(raw).hexdigest(), sizes=sizes, weights=weights, biases=biases, activation=activation,
                obs_offset=_array(data, path, "obs_offset", (sizes[0],)), obs_scale=_array(data, path, "obs_scale", (sizes[0],), positive=True),
                action=action, action_offset=_array(data, path, "action_offset", (n_out,)),
                action_scale=_array(data, path, "action_scale", (n_out,), positive=True),
                rate_cutoff_hz=_scalar(data, path, "rate_cutoff_hz"), rate_damping=_scalar(data, path, "rate_damping"), hold_periods=hold, info=info,
            )  # fmt: skip
    except (ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
        if getattr(exc, "key", None) == KEY:
            raise
        raise _error(path, f"not a policy .npz ({exc})") from None


def read_policy(path: str | os.PathLike) -> PolicyFile:
    """The checked policy file at ``path`` (relative paths from the working directory), read once per
    content: a file rewritten since is read again."""
    shown = os.fspath(path)
    try:
        st = os.stat(shown)
    except FileNotFoundError:
        raise _error(shown, "no such file") from None
    except OSError as exc:
        raise _error(shown, f"cannot read it ({exc.strerror})") from None
    if not os.path.isfile(shown):
        raise _error(shown, "not a file")
    return _read(os.path.realpath(shown), st.st_mtime_ns, st.st_size, shown)


def write_policy(path: str | os.PathLike, *, weights, biases, activation: str, obs_offset, obs_scale, action: str,
                 action_offset, action_scale, rate_cutoff_hz: float, rate_damping: float, hold_periods: int = 1,
                 info: dict | None = None) -> PolicyFile:
    """Write a policy file (float64 arrays) and read it back through :func:`read_policy`'s checks."""
    weights = [np.asarray(w, dtype=np.float64) for w in weights]
    sizes = np.array([weights[0].shape[1]] + [w.shape[0] for w in weights], dtype=np.int64)
    arrays = {f"W{i}": w for i, w in enumerate(weights)}
    arrays.update({f"b{i}": np.asarray(b, dtype=np.float64) for i, b in enumerate(biases)})
    with open(path, "wb") as f:
        np.savez(
            f, format=np.array(FORMAT), sizes=sizes, activation=np.array(activation), action=np.array(action),
            obs_offset=np.asarray(obs_offset, dtype=np.float64), obs_scale=np.asarray(obs_scale, dtype=np.float64),
            action_offset=np.asarray(action_offset, dtype=np.float64), action_scale=np.asarray(action_scale, dtype=np.float64),
            rate_cutoff_hz=np.float64(rate_cutoff_hz), rate_damping=np.float64(rate_damping), hold_periods=np.int64(hold_periods),
            info=np.array(json.dumps(info or {}, sort_keys=True)), **arrays,
        )  # fmt: skip
    return read_policy(path)
