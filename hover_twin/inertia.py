"""How the moving mass splits into the frame body and its four rotors (the bodies :mod:`hover_twin.plant` builds).

A light module (NumPy loaded only by :func:`frame_central_inertia`): :class:`~hover_twin.params.PlantParams`
refuses on construction an inertia the split leaves unphysical, with the same functions the plant
is built from.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .param_checks import ParameterError

if TYPE_CHECKING:
    from .params import PlantParams

MOVING_MASS_KG = 2.85  # Quanser user manual; centred on the pivot (unless plant.com_offset says otherwise)
ROTOR_MASS_KG = 0.05  # rotating mass per rotor; only its share of the inertia about the pivot matters


def rotor_body_inertia(params: PlantParams) -> tuple[float, float, float]:
    """Principal inertia of one rotor about its own centre: a thin disc spinning about z.

    Args:
        params: the plant; its ``rotor_inertia`` J_r, kg m^2.

    Returns:
        (J_r / 2, J_r / 2, J_r), kg m^2 about the rotor's x, y, z.
    """
    jr = params.rotor_inertia
    return (jr / 2, jr / 2, jr)


def frame_inertia(params: PlantParams) -> tuple[float, float, float]:
    """Inertia of the frame body alone, so that the frame with its four rotors has ``params.inertia``.

    Two rotors on the x arm add m l^2 about y and z, two on the y arm about x and z, and each
    adds its own J_r / 2 about x and y. About z each rotor's own J_r takes part in the yaw
    motion only if its motor holds the speed relative to the frame (``rotor_reaction``): the
    default servos hold the rotor's absolute spin, so the frame itself carries that 4 J_r.

    Args:
        params: the plant (``inertia``, ``arm_length``, ``rotor_inertia``, ``rotor_reaction``).

    Returns:
        The frame's principal inertia about the pivot, kg m^2 about body x, y, z.

    Raises:
        ParameterError: ``plant.inertia``, if the rotors alone outweigh it on some axis.
    """
    m_l2 = ROTOR_MASS_KG * params.arm_length**2
    jp, _, jr = rotor_body_inertia(params)
    spin_share = 4 * jr if params.rotor_reaction else 0.0
    share = (4 * jp + 2 * m_l2, 4 * jp + 2 * m_l2, 4 * m_l2 + spin_share)
    frame = tuple(j - s for j, s in zip(params.inertia, share))
    fx, fy, fz = frame
    if min(frame) <= 0 or fx + fy < fz * (1 - 1e-9):
        raise ParameterError(
            "plant.inertia",
            f"{params.inertia} is too small for four rotors of {ROTOR_MASS_KG} kg at "
            f"l = {params.arm_length} m with J_r = {params.rotor_inertia}",
        )
    return frame  # type: ignore[return-value]


def frame_central_inertia(params: PlantParams):
    """The frame body's centre and its inertia about that centre, for ``params.com_offset``.

    The rotors sit symmetrically about the pivot, so the frame alone carries the whole moving
    mass's first moment; its inertia about the pivot stays :func:`frame_inertia`, so the
    parallel-axis term comes off about its own centre.

    Args:
        params: the plant (``com_offset`` and what :func:`frame_inertia` reads).

    Returns:
        (c, J): the centre, shape (3,), m in body axes, and the 3x3 inertia about it, kg m^2.

    Raises:
        ParameterError: ``plant.com_offset``, if it leaves the frame no physical inertia about its centre.
    """
    import numpy as np

    frame_mass = MOVING_MASS_KG - 4 * ROTOR_MASS_KG
    c = np.asarray(params.com_offset) * (MOVING_MASS_KG / frame_mass)
    about_centre = np.diag(frame_inertia(params)) - frame_mass * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
    lam = np.linalg.eigvalsh(about_centre)
    if lam[0] <= 0 or lam[0] + lam[1] < lam[2] * (1 + 1e-9):  # MuJoCo refuses A + B < C
        raise ParameterError(
            "plant.com_offset",
            f"{list(params.com_offset)} m leaves the frame no physical inertia about its centre "
            "(a flat frame: its z offset is limited by J_x + J_y - J_z)",
        )
    return c, about_centre


def mass_matrix_inertia(params: PlantParams) -> tuple[float, float, float]:
    """The pivot block of MuJoCo's mass matrix: ``params.inertia`` plus, with the default servos, the
    rotors' 4 J_r about z that the servos keep out of the yaw motion (see :func:`frame_inertia`).

    Args:
        params: the plant.

    Returns:
        The diagonal, kg m^2 about body x, y, z.
    """
    extra = 0.0 if params.rotor_reaction or not params.has_rotors else 4 * params.rotor_inertia
    return (params.inertia[0], params.inertia[1], params.inertia[2] + extra)
