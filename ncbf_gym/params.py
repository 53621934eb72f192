"""The paper's ACC parameters as one validated, frozen dataclass.

Defaults are the values of Section V of the paper (Yang et al., "Enhancing Safety in
Nonlinear Systems: Design and Stability Analysis of Adaptive Cruise Control").
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from ncbf_gym.errors import ConfigError

__all__ = ["ACCParams"]


def _check(name: str, value: float, ok: bool, expected: str) -> None:
    if not ok:
        raise ConfigError(f"ACCParams.{name}={value!r} is invalid: expected {expected}")


@dataclasses.dataclass(frozen=True)
class ACCParams:
    """Parameters of the ACC model, the barriers and the QP (paper, Section V).

    Attributes:
        M: Ego vehicle mass [kg].
        g: Gravitational acceleration [m/s^2].
        r0: Coulomb friction of the resistance ``Fr`` [N].
        r1: Viscous coefficient of ``Fr`` [N s/m].
        r2: Aerodynamic coefficient of ``Fr`` [N s^2/m^2].
        vf: Lead vehicle speed of the paper's scenario [m/s].
        z0: Initial gap of the paper's scenario [m].
        a0: Safe distance: the safety set is ``z >= a0`` [m].
        vmax: Upper speed limit [m/s].
        vmin: Lower speed limit [m/s].
        vT: Target speed of the CLF [m/s].
        dt: Control period (zero-order hold) [s].
        p: Weight of the CLF slack in the QP cost [-].
        cd: Maximum braking as a fraction of ``g`` [-].
        ca: Maximum acceleration as a fraction of ``g`` [-].
        chi3: CLF decay rate [1/s].
        Delta: NCBF margin ``Delta`` of eq. (7) [-].
        K: Gain of the NCBF class-K function ``alpha(Theta) = K Theta`` [1/s].
        r: NCBF offset ``r`` of eq. (7) [m].
        d: NCBF shift ``d = (d1, d2)`` of the state ``(v, z)`` [(m/s, m)].
    """

    M: float = 1650.0  # [kg]
    g: float = 9.81  # [m/s^2]
    r0: float = 0.1  # [N]
    r1: float = 5.0  # [N s/m]
    r2: float = 0.25  # [N s^2/m^2]
    vf: float = 13.89  # [m/s]
    z0: float = 100.0  # [m]
    a0: float = 10.0  # [m]
    vmax: float = 55.0  # [m/s]
    vmin: float = 0.0  # [m/s]
    vT: float = 24.0  # [m/s]
    dt: float = 0.1  # [s]
    p: float = 1.0  # [-]
    cd: float = 0.4  # [-]
    ca: float = 0.4  # [-]
    chi3: float = 10.0  # [1/s]
    Delta: float = 0.09  # [-]
    K: float = 0.2  # [1/s]
    r: float = 0.01  # [m]
    d: tuple[float, float] = (0.1, 0.1)  # [(m/s, m)]

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            if field.name == "d":
                continue
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(
                    f"ACCParams.{field.name}={value!r} is invalid: expected a real number"
                )
            _check(field.name, value, math.isfinite(value), "a finite number")
            object.__setattr__(self, field.name, float(value))
        d = self.d
        if (
            isinstance(d, (str, bytes))
            or not hasattr(d, "__len__")
            or len(d) != 2
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in d)
        ):
            raise ConfigError(f"ACCParams.d={d!r} is invalid: expected two real numbers (d1, d2)")
        _check("d", d, all(math.isfinite(x) for x in d), "two finite numbers")
        object.__setattr__(self, "d", (float(d[0]), float(d[1])))

        positive = {
            "M": "kg",
            "g": "m/s^2",
            "dt": "s",
            "p": "-",
            "cd": "-",
            "ca": "-",
            "chi3": "1/s",
            "Delta": "-",
            "K": "1/s",
            "r": "m",
            "z0": "m",
            "a0": "m",
        }
        for name, unit in positive.items():
            value = getattr(self, name)
            _check(name, value, value > 0, f"a value > 0 [{unit}]")
        for name in ("r0", "r1", "r2", "vf", "vmin"):
            value = getattr(self, name)
            _check(name, value, value >= 0, "a value >= 0")
        _check("vmax", self.vmax, self.vmax > self.vmin, f"vmax > vmin = {self.vmin} [m/s]")
        _check("vf", self.vf, self.vf <= self.vmax, f"0 <= vf <= vmax = {self.vmax} [m/s]")
        _check(
            "vT",
            self.vT,
            self.vmin <= self.vT <= self.vmax,
            f"vmin = {self.vmin} <= vT <= vmax = {self.vmax} [m/s]",
        )
        _check("dt", self.dt, self.dt <= 1.0, "0 < dt <= 1 [s]")
        _check("cd", self.cd, self.cd <= 2.0, "0 < cd <= 2 (braking as a fraction of g)")
        _check("ca", self.ca, self.ca <= 2.0, "0 < ca <= 2 (acceleration as a fraction of g)")
        # Assumption 2 of the paper: G_d = (v + d1)/M != 0 for every v >= 0.
        _check("d", self.d, self.d[0] > 0, "d1 > 0 so that G_d = (v + d1)/M != 0 (Assumption 2)")
        _check("d", self.d, self.d[1] >= 0, "d2 >= 0")

    # ----------------------------------------------------------------- derived limits
    @property
    def u_min(self) -> float:
        """Maximum braking force ``-cd M g`` [N]."""
        return -self.cd * self.M * self.g

    @property
    def u_max(self) -> float:
        """Maximum traction force ``ca M g`` [N]."""
        return self.ca * self.M * self.g

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | None = None) -> ACCParams:
        """Build parameters from a mapping of overrides of the defaults.

        Args:
            values: Field name -> value. Unknown keys are an error.

        Returns:
            The validated parameters.

        Raises:
            ConfigError: On an unknown key or an invalid value.
        """
        values = dict(values or {})
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise ConfigError(f"unknown ACCParams field(s) {unknown}; valid fields are {names}")
        if "d" in values and isinstance(values["d"], list):
            values["d"] = tuple(values["d"])
        return cls(**values)

    @classmethod
    def coerce(cls, params: ACCParams | Mapping[str, Any] | None) -> ACCParams:
        """Accept an ``ACCParams``, a mapping of overrides, or ``None`` (the defaults)."""
        if params is None:
            return cls()
        if isinstance(params, cls):
            return params
        if isinstance(params, Mapping):
            return cls.from_dict(params)
        raise ConfigError(
            f"params={params!r} is invalid: expected an ACCParams, a dict of overrides or None"
        )

    def replace(self, **changes: Any) -> ACCParams:
        """Return a copy with some fields changed (validated again)."""
        return self.from_dict({**dataclasses.asdict(self), **changes})

    def to_dict(self) -> dict[str, Any]:
        """All fields as plain Python values (``d`` as a list), e.g. for YAML or JSON."""
        out = dataclasses.asdict(self)
        out["d"] = list(self.d)
        return out
