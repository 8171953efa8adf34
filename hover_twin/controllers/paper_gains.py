"""The paper's sufficient gain condition (43) and Assumption 2 (22), analysed and tested.

Analysis (paper section 5):
- Lambda = B B_hat^-1 (eq. 33), diagonal.
- Eq. (43): lambda_min(Lambda^-1 k) lambda_min(alpha) / (lambda_max(k) + lambda_max(alpha)) > epsilon / 4,
  so the gains admit any epsilon < 4 x left side; Assumption 2 asks epsilon < 1 as well.
- Assumption 2, ||Delta(e)||_inf <= epsilon with Delta(e) = e_v^x + (e_s - 1) I (eqs. 15, 21): for an
  error of angle theta about the unit axis n, e_s = cos(theta/2), e_v = sin(theta/2) n, and the induced
  infinity norm (largest absolute row sum) is (1 - cos(theta/2)) + sin(theta/2) max_i (|n_j| + |n_k|).
  The row factor lies between 1 (n along a body axis) and sqrt(2) (n between two axes), which gives
  the region of attitude errors where the assumption holds for every axis and for a single-axis error.

The empirical side, the same closed loop with the true B scaled, is :mod:`hover_twin.sweep.scale`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence


from .. import quat
from ..params import PAPER_ANGLES, RunConfig
from .paper_params import input_gain_mismatch



@dataclass(frozen=True)
class GainAnalysis:
    lam: tuple[float, float, float]  # diagonal of Lambda
    lam_inv_k: tuple[float, float, float]  # eigenvalues of Lambda^-1 k
    lambda_min_lam_inv_k: float
    lambda_min_alpha: float
    lambda_max_k: float
    lambda_max_alpha: float
    lhs: float  # left side of (43)
    epsilon_max: float  # largest epsilon (43) admits (exclusive): 4 lhs
    epsilon_admitted: float  # min(4 lhs, 1): Assumption 2 needs epsilon < 1 too
    region_any_axis_deg: float  # Assumption 2 holds for every error angle below this, whatever the axis
    region_single_axis_deg: float  # ... for errors about one body axis
    epsilon_needed: float  # ||Delta(e)||_inf of the worst initial error of the paper's family
    epsilon_needed_from: str
    holds: bool  # (43) holds with epsilon_needed (and epsilon_needed < 1)


def delta_norm(e_wxyz: Sequence[float]) -> float:
    """||Delta(e)||_inf of eq. (21) for an error quaternion [e_s, e_v]."""
    es, e1, e2, e3 = (float(v) for v in e_wxyz)
    d = abs(es - 1.0)
    return max(d + abs(e3) + abs(e2), d + abs(e3) + abs(e1), d + abs(e2) + abs(e1))


def delta_norm_of_angle(theta_rad: float, row_factor: float) -> float:
    return (1.0 - math.cos(theta_rad / 2)) + math.sin(theta_rad / 2) * row_factor


def region_deg(epsilon: float, row_factor: float) -> float:
    """Largest error angle theta with (1 - cos(theta/2)) + row_factor sin(theta/2) <= epsilon (monotone on [0, pi])."""
    if epsilon <= 0:
        return 0.0
    if delta_norm_of_angle(math.pi, row_factor) <= epsilon:
        return 180.0
    lo, hi = 0.0, math.pi
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if delta_norm_of_angle(mid, row_factor) <= epsilon:
            lo = mid
        else:
            hi = mid
    return math.degrees(lo)


def analyse(config: RunConfig, worst_initial_deg: tuple[float, float, float] = (PAPER_ANGLES[-1],) * 3) -> GainAnalysis:
    lam = input_gain_mismatch(config)
    k, alpha = config.gains.k, config.gains.alpha
    lam_inv_k = tuple(ki / li for ki, li in zip(k, lam))
    lhs = min(lam_inv_k) * min(alpha) / (max(k) + max(alpha))
    eps_max = 4.0 * lhs
    eps_adm = min(eps_max, 1.0)
    # the worst initial error of the paper's family: q(0) from the initial angles, q_d(0) = identity
    # (both references of the simulation study start at 0)
    q0 = quat.from_euler(*(math.radians(a) for a in worst_initial_deg))
    needed = delta_norm(q0)
    return GainAnalysis(
        lam=tuple(lam),  # type: ignore[arg-type]
        lam_inv_k=lam_inv_k,  # type: ignore[arg-type]
        lambda_min_lam_inv_k=min(lam_inv_k),
        lambda_min_alpha=min(alpha),
        lambda_max_k=max(k),
        lambda_max_alpha=max(alpha),
        lhs=lhs,
        epsilon_max=eps_max,
        epsilon_admitted=eps_adm,
        region_any_axis_deg=region_deg(eps_adm, math.sqrt(2.0)),
        region_single_axis_deg=region_deg(eps_adm, 1.0),
        epsilon_needed=needed,
        epsilon_needed_from=f"initial ({', '.join(f'{a:g}' for a in worst_initial_deg)}) deg, q_d(0) = identity",
        holds=needed < 1.0 and lhs > needed / 4.0,
    )


def format_analysis(a: GainAnalysis) -> str:
    f3 = lambda v: ", ".join(f"{x:.5g}" for x in v)  # noqa: E731
    strict = " (strictly less)" if a.epsilon_max < 1 else " (Assumption 2's own limit; (43) alone allows {:.3g})".format(a.epsilon_max)
    rows = [
        ("Lambda = B B_hat^-1 (diagonal)", f3(a.lam)),
        ("eigenvalues of Lambda^-1 k", f3(a.lam_inv_k)),
        ("lambda_min(Lambda^-1 k)", f"{a.lambda_min_lam_inv_k:.5g}"),
        ("lambda_min(alpha)", f"{a.lambda_min_alpha:.5g}"),
        ("lambda_max(k) + lambda_max(alpha)", f"{a.lambda_max_k:.5g} + {a.lambda_max_alpha:.5g} = {a.lambda_max_k + a.lambda_max_alpha:.5g}"),
        ("left side of (43)", f"{a.lhs:.5g}"),
        ("largest epsilon admitted", f"{a.epsilon_admitted:.5g}{strict}"),
        ("Assumption 2 region, any error axis", f"error angle < {a.region_any_axis_deg:.2f} deg"),
        ("Assumption 2 region, one body axis", f"error angle < {a.region_single_axis_deg:.2f} deg"),
        ("epsilon needed by the paper's family", f"{a.epsilon_needed:.5g} ({a.epsilon_needed_from})"),
        ("(43) holds for that epsilon", "yes" if a.holds else "no"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def format_scale_sweep(s, config: RunConfig) -> str:
    """The table of a :class:`hover_twin.sweep.scale.ScaleSweep` with the paper's Lambda of each factor."""
    lam = input_gain_mismatch(config)
    lines = ["B scale factor   Lambda (roll/pitch, yaw)   converged   worst last-quarter error"]
    for f, ok, w in zip(s.factors, s.converged, s.worst_error_deg):
        lines.append(f"{f:>14.4g}   {lam[0] * f:>9.4g}, {lam[2] * f:<9.4g}      {'yes' if ok else 'no ':<9}   {w:.3f} deg")
    if math.isnan(s.smallest):
        lines.append("no factor tried converged on the whole family")
    else:
        lo = f" (fails at {s.bracket_low:.4g})" if not math.isnan(s.bracket_low) else " (no failure below the range tried)"
        hi = f" (fails at {s.bracket_high:.4g})" if not math.isnan(s.bracket_high) else " (no failure above the range tried)"
        lines.append(f"converges for B scale factors from {s.smallest:.4g}{lo} to {s.largest:.4g}{hi}; {s.runs} runs")
    return "\n".join(lines)
