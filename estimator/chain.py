"""The input chain: transducer reading -> forces and moments at the contact centre, road axes.

Frames (docs/input-chain.md has the figures in words):

- S: the sensor's own axes and names, as decoded from the bus.
- T: the transducer's axes in the internal orientation (x forward, y left, z up) after the
  axis map; the origin is the transducer's measuring centre on the spin axis.
- W: the wheel axes (ISO 8855 C-axes, non-rotating): x forward along the wheel plane's
  intersection with the road, y along the spin axis to the left, z up in the wheel plane.
- R: road axes at the contact centre C (ISO 8855 W-axes): x = x_W, z normal to the road,
  y in the road plane to the left.

Step 1, the axis map q_T = sign_q * s[source_q] (estimator.axes.AxisMap.apply), is applied
once, where the values are decoded (daemon/inputs.py; docs/can-interface.md section 2): the
chain takes values in T. Steps of :meth:`InputChain.to_contact` (each one can be switched
off, :class:`ChainSteps`):

2. offsets   F_T -= F_0,  M_T -= M_0                          (static offsets, in T)
3. mounting  F_W = R_WT F_T,  M_W = R_WT M_T,  R_WT = Rx(roll) Ry(pitch) Rz(yaw): T is W
             turned by roll about x_W, then pitch about the once-turned y, then yaw about
             the twice-turned z (intrinsic x-y'-z''); :func:`mounting_matrix`.
4. transfer  M_C = M_T - r x F with r = C - T = (0, d, -r_l) in W:
                 Mx_C = Mx - d Fz - r_l Fy,  My_C = My + r_l Fx,  Mz_C = Mz + d Fx
             (the vertical lever leaves Mz alone; the spin-axis offset d puts d Fx into
             Mz); d = side_sign * outboard_offset (the wheel centre plane, seen from the
             transducer, is inboard); r_l from :class:`~estimator.calibration.LoadedRadius`
             at the radial load Fz_W.
5. camber    F_R = Rx(phi) F_W,  M_R = Rx(phi) M_C,  phi = side_sign * gamma
             Fy_R = cos(phi) Fy_W - sin(phi) Fz_W    (about 70 N per degree at 4 kN)
             Mz_R = sin(phi) My_W + cos(phi) Mz_W
             C is the same point in both frames (it lies in the wheel plane at r_l along
             -z_W); its lateral position in road axes, r_l sin(phi) from below the wheel
             centre, is contained in this rotation of the lever of step 4, not a step.

Forces are those of the road on the tyre (ISO 8855), the transducer reads them reduced to
its centre, and nothing acts between the contact patch and the transducer (wheel mass and
inertia are neglected). The rotations are exact (no small-angle approximation), so
:meth:`InputChain.to_sensor` inverts the chain to rounding error (back to T).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tiremu.estimator.calibration import Calibration, LoadedRadius, WheelCalibration, side_sign

FloatArray = NDArray[np.float64]
Vec = tuple[FloatArray, FloatArray, FloatArray]

FORCES: tuple[str, ...] = ("fx", "fy", "fz")
MOMENTS: tuple[str, ...] = ("mx", "my", "mz")
CHANNELS: tuple[str, ...] = FORCES + MOMENTS


def rot_x(angle: float) -> FloatArray:
    """Right-handed rotation by ``angle`` [rad] about x: columns are the turned axes."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> FloatArray:
    """Right-handed rotation by ``angle`` [rad] about y."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> FloatArray:
    """Right-handed rotation by ``angle`` [rad] about z."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def mounting_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    """R_WT = Rx(roll) Ry(pitch) Rz(yaw) [rad]: v_W = R_WT v_T (step 3).

    The columns of R_WT are the transducer's axes in wheel coordinates. Turning W by roll
    about x_W, then by pitch about the turned y, then by yaw about the twice-turned z
    (intrinsic rotations) composes by right-multiplication, hence this product.
    """
    return np.asarray(rot_x(roll) @ rot_y(pitch) @ rot_z(yaw))


def inclination(camber_deg: ArrayLike, wheel: str) -> FloatArray:
    """phi [rad], the right-handed angle about x from road to wheel axes (step 5).

    ISO 8855 camber gamma is positive with the top of the wheel outward on both sides.
    Rx(phi) turns z toward -y; outward is -y on a right wheel and +y on a left wheel, so
    phi = +gamma on the right and phi = -gamma on the left: the rotation is mirrored.
    """
    return np.asarray(side_sign(wheel) * np.deg2rad(np.asarray(camber_deg, dtype=np.float64)))


def rotate(matrix: FloatArray, v: Vec) -> Vec:
    """matrix @ v for a constant 3x3 matrix and component arrays (broadcast)."""
    m = matrix
    return (
        np.asarray(m[0, 0] * v[0] + m[0, 1] * v[1] + m[0, 2] * v[2]),
        np.asarray(m[1, 0] * v[0] + m[1, 1] * v[1] + m[1, 2] * v[2]),
        np.asarray(m[2, 0] * v[0] + m[2, 1] * v[1] + m[2, 2] * v[2]),
    )


def rotate_x(phi: FloatArray, v: Vec, *, inverse: bool = False) -> Vec:
    """Rx(phi) v (or Rx(phi)^T v), phi per sample: the camber rotation of step 5."""
    c, s = np.cos(phi), np.sin(phi)
    if inverse:
        s = -s
    return (
        np.asarray(v[0] + 0.0 * phi),
        np.asarray(c * v[1] - s * v[2]),
        np.asarray(s * v[1] + c * v[2]),
    )


def transfer_moment(force: Vec, moment: Vec, d: float, r_l: ArrayLike) -> Vec:
    """Moment about C from the moment about T: M_C = M_T - r x F, r = (0, d, -r_l) (step 4).

    r x F = (d Fz + r_l Fy, -r_l Fx, -d Fx), hence
        Mx_C = Mx_T - d Fz - r_l Fy,   My_C = My_T + r_l Fx,   Mz_C = Mz_T + d Fx.
    The inverse, M_T = M_C + r x F, is the same call with the moment's sign reversed
    (:func:`transfer_moment_back`).
    """
    fx, fy, fz = force
    h = np.asarray(r_l, dtype=np.float64)
    return (
        np.asarray(moment[0] - d * fz - h * fy),
        np.asarray(moment[1] + h * fx),
        np.asarray(moment[2] + d * fx),
    )


def transfer_moment_back(force: Vec, moment: Vec, d: float, r_l: ArrayLike) -> Vec:
    """Moment about T from the moment about C: M_T = M_C + r x F (inverse of step 4)."""
    fx, fy, fz = force
    h = np.asarray(r_l, dtype=np.float64)
    return (
        np.asarray(moment[0] + d * fz + h * fy),
        np.asarray(moment[1] - h * fx),
        np.asarray(moment[2] - d * fx),
    )


@dataclass(frozen=True)
class ChainSteps:
    """Which steps run; a step that is off is the identity (for chain-on/off studies)."""

    offsets: bool = True
    mounting: bool = True
    transfer: bool = True
    camber: bool = True

    @classmethod
    def none(cls) -> ChainSteps:
        """Every step off: the chain passes the channels through by name."""
        return cls(False, False, False, False)


@dataclass(frozen=True)
class InputChain:
    """The chain for one wheel, precomputed; apply it per tick to arrays of samples."""

    wheel: str
    offsets: FloatArray  # (fx, fy, fz, mx, my, mz) in T [N, Nm]
    mounting: FloatArray  # R_WT
    spin_offset_m: float  # d: y of the wheel centre plane seen from the transducer, in W
    radius: LoadedRadius
    camber_deg: float  # static camber, ISO 8855 sign
    steps: ChainSteps = field(default_factory=ChainSteps)

    def __post_init__(self) -> None:
        side_sign(self.wheel)
        if self.offsets.shape != (6,) or self.mounting.shape != (3, 3):
            raise ValueError("input chain: offsets must have 6 entries, mounting be 3x3")
        if not np.allclose(self.mounting @ self.mounting.T, np.eye(3), atol=1e-12):
            raise ValueError("input chain: the mounting matrix is not a rotation")

    @classmethod
    def from_calibration(
        cls,
        cal: Calibration | WheelCalibration,
        wheel: str,
        *,
        steps: ChainSteps | None = None,
    ) -> InputChain:
        """The chain of ``wheel``, all steps on unless ``steps`` says otherwise."""
        wc = cal.wheel(wheel) if isinstance(cal, Calibration) else cal
        m = wc.mounting
        return cls(
            wheel=wheel,
            offsets=wc.offsets.as_array(),
            mounting=mounting_matrix(
                np.deg2rad(m.roll_deg), np.deg2rad(m.pitch_deg), np.deg2rad(m.yaw_deg)
            ),
            spin_offset_m=side_sign(wheel) * wc.outboard_offset_m,
            radius=wc.radius,
            camber_deg=wc.camber_deg,
            steps=steps or ChainSteps(),
        )

    def with_steps(self, **switches: bool) -> InputChain:
        """The same chain with some steps switched, e.g. ``chain.with_steps(camber=False)``."""
        return replace(self, steps=replace(self.steps, **switches))

    def inclination(self, camber_deg: ArrayLike | None = None) -> FloatArray:
        """phi [rad] of step 5: the camber signal if given (it overrides), else the static one."""
        if not self.steps.camber:
            return np.zeros(np.shape(camber_deg) if camber_deg is not None else ())
        return inclination(self.camber_deg if camber_deg is None else camber_deg, self.wheel)

    def _mapped(self, sensor: Mapping[str, ArrayLike]) -> tuple[Vec, Vec]:
        missing = [s for s in CHANNELS if s not in sensor]
        if missing:
            raise KeyError(f"input chain {self.wheel}: channels missing: {missing}")
        q = {k: np.asarray(sensor[k], dtype=np.float64) for k in CHANNELS}
        arrays = np.broadcast_arrays(*(q[k] for k in CHANNELS))
        f = (arrays[0], arrays[1], arrays[2])
        m = (arrays[3], arrays[4], arrays[5])
        return f, m

    def to_contact(
        self, sensor: Mapping[str, ArrayLike], camber_deg: ArrayLike | None = None
    ) -> dict[str, FloatArray]:
        """Forces [N] and moments [Nm] at the contact centre in road axes (steps 2-5).

        ``sensor`` holds the transducer's channels in T, after the axis map (other keys
        are ignored); ``camber_deg`` is an optional per-sample camber signal [deg, ISO].
        """
        f, m = self._mapped(sensor)
        if self.steps.offsets:
            o = self.offsets
            f = (f[0] - o[0], f[1] - o[1], f[2] - o[2])
            m = (m[0] - o[3], m[1] - o[4], m[2] - o[5])
        if self.steps.mounting:
            f, m = rotate(self.mounting, f), rotate(self.mounting, m)
        if self.steps.transfer:
            m = transfer_moment(f, m, self.spin_offset_m, self.radius.at_load(f[2]))
        phi = self.inclination(camber_deg)
        if self.steps.camber:
            f, m = rotate_x(phi, f), rotate_x(phi, m)
        return _as_dict(f, m)

    def to_sensor(
        self, contact: Mapping[str, ArrayLike], camber_deg: ArrayLike | None = None
    ) -> dict[str, FloatArray]:
        """The exact inverse of :meth:`to_contact`: what the transducer reads in T (before
        the inverse axis map, ``AxisMap.inverse().apply``) for a contact load."""
        arrays = np.broadcast_arrays(*(np.asarray(contact[k], dtype=np.float64) for k in CHANNELS))
        f: Vec = (arrays[0], arrays[1], arrays[2])
        m: Vec = (arrays[3], arrays[4], arrays[5])
        if self.steps.camber:
            phi = self.inclination(camber_deg)
            f, m = rotate_x(phi, f, inverse=True), rotate_x(phi, m, inverse=True)
        if self.steps.transfer:
            m = transfer_moment_back(f, m, self.spin_offset_m, self.radius.at_load(f[2]))
        if self.steps.mounting:
            back = self.mounting.T
            f, m = rotate(back, f), rotate(back, m)
        if self.steps.offsets:
            o = self.offsets
            f = (f[0] + o[0], f[1] + o[1], f[2] + o[2])
            m = (m[0] + o[3], m[1] + o[4], m[2] + o[5])
        return _as_dict(f, m)


def _as_dict(f: Vec, m: Vec) -> dict[str, FloatArray]:
    values = np.broadcast_arrays(*f, *m)
    return {k: np.asarray(v, dtype=np.float64) for k, v in zip(CHANNELS, values, strict=True)}
