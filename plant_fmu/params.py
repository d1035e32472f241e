"""Plant parameter sets, built from the single parameter tables of the FMUs.

The defaults live only in ``plant_fmu/stewart/model.toml`` and ``plant_fmu/arm/model.toml``
(``[[parameter]]`` entries).  The dataclasses below have exactly those names as fields, in the
table's units (SI, except ``theta_b``/``theta_t`` which are in degrees as in Vargas (2021),
Table 6.1; the ``*_rad`` properties give them in rad).  Sized parameters are tuples of floats.

    p = StewartParams.defaults()                  # the thesis' values
    p = StewartParams.defaults(payload_mass=50.0)  # with overrides (unknown names: ValueError)
    q = p.replace(friction_model=3)               # validated copy
"""

from __future__ import annotations

import dataclasses
import enum
import math
import warnings
from typing import Any, Mapping

from plant_fmu.variables import model_toml

__all__ = [
    "ArmParams",
    "FlowModel",
    "FrictionModel",
    "STEWART_ONE_TOLERANCE",
    "STEWART_REFERENCE",
    "STEWART_RK4",
    "Solver",
    "StewartParams",
]


class FlowModel(enum.IntEnum):
    """Flow-coefficient model of the valve (enumeration ``FlowModel`` of the toml)."""

    VARIABLE = 1  # velocity-dependent c_i (Vargas (2021), eqs. (6.11) .. (6.14))
    CONSTANT = 2  # least-squares constants (Vargas (2021), Table 6.5)


class FrictionModel(enum.IntEnum):
    """Rod friction model (enumeration ``FrictionModel`` of the toml)."""

    STRIBECK = 1  # asymmetric Stribeck, regularised with tanh(v / v_stick) (Vargas (2021), eq. (6.3))
    COULOMB = 2  # F_coulomb tanh(v / v_stick) (Vargas (2021), eq. (6.4))
    VISCOUS = 3  # b_viscous v


class Solver(enum.IntEnum):
    """Co-Simulation solver of the FMUs (enumeration ``Solver`` of the toml)."""

    RK4 = 1  # classical Runge-Kutta 4
    ROSENBROCK = 2  # linearly implicit W-method ROS34PW2, stiff terms implicit


_ENUMS: dict[str, type[enum.IntEnum]] = {"FlowModel": FlowModel, "FrictionModel": FrictionModel, "Solver": Solver}


def _coerce(entry: Mapping[str, Any], value: Any) -> Any:
    """Convert ``value`` to the type the table entry declares; raise ValueError if it cannot."""
    name = entry["name"]
    kind = entry.get("type", "Real")
    size = entry.get("size")
    if size is not None:
        try:
            seq = tuple(float(v) for v in value)
        except TypeError:
            raise ValueError(f"parameter {name!r} needs {size} values, got {value!r}") from None
        if len(seq) != int(size):
            raise ValueError(f"parameter {name!r} needs {size} values, got {len(seq)}")
        if not all(math.isfinite(v) for v in seq):
            raise ValueError(f"parameter {name!r} must be finite, got {seq!r}")
        return seq
    if kind == "Boolean":
        if isinstance(value, (bool, int)) and value in (0, 1):
            return bool(value)
        raise ValueError(f"parameter {name!r} is Boolean, got {value!r}")
    if kind == "Enumeration":
        cls = _ENUMS[entry["enum"]]
        try:
            if isinstance(value, str):  # an item name, as the FMU accepts it
                return cls[value.upper()]
            return cls(int(value))
        except (ValueError, TypeError, KeyError):
            allowed = ", ".join(f"{m.value}={m.name.lower()}" for m in cls)
            raise ValueError(f"parameter {name!r} must be one of {allowed}; got {value!r}") from None
    if kind == "Integer":
        return int(value)
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"parameter {name!r} must be a number, got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"parameter {name!r} must be finite, got {value!r}")
    return out


class _TableParams:
    """Shared construction from a model.toml table (mixin for the frozen dataclasses)."""

    _FOLDER: str  # plant_fmu/<folder>/model.toml holds the table

    @classmethod
    def _entries(cls) -> dict[str, dict[str, Any]]:
        """Table entries in field order.  A field missing from the table is an error; a table
        parameter the dataclass does not know is warned about and ignored (the tests insist
        on an exact match, so a drifting table fails CI without breaking a running service)."""
        entries = {e["name"]: e for e in model_toml(cls._FOLDER).get("parameter", [])}
        fields = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
        missing = [n for n in fields if n not in entries]
        if missing:
            raise RuntimeError(f"{cls.__name__}: parameters {missing} are not in plant_fmu/{cls._FOLDER}/model.toml")
        extra = [n for n in entries if n not in fields]
        if extra:
            warnings.warn(
                f"{cls.__name__}: plant_fmu/{cls._FOLDER}/model.toml has parameters {extra} the Python model ignores",
                RuntimeWarning,
                stacklevel=3,
            )
        return {n: entries[n] for n in fields}

    @classmethod
    def defaults(cls, **overrides: Any):
        """Parameters from the toml defaults, with ``overrides`` (unknown names: ValueError)."""
        entries = cls._entries()
        unknown = [k for k in overrides if k not in entries]
        if unknown:
            raise ValueError(
                f"unknown {cls.__name__} parameter {unknown[0]!r}"
                + (f" (and {unknown[1:]})" if len(unknown) > 1 else "")
            )
        values = {
            name: _coerce(e, overrides[name] if name in overrides else e["start"])
            for name, e in entries.items()
        }
        return cls(**values)  # type: ignore[call-arg]

    @classmethod
    def of_plant(cls, plant_parameters: Mapping[str, Any]):
        """The parameters a run's ``plant.parameters`` table gives the FMU, as this set sees
        them: the names it knows over the defaults; element names such as ``c_const[1]`` are
        left to the FMU."""
        names = cls._entries()
        return cls.defaults(**{k: v for k, v in plant_parameters.items() if k in names})

    def replace(self, **changes: Any):
        """A validated copy with ``changes`` applied (unknown names: ValueError)."""
        current = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}  # type: ignore[arg-type]
        unknown = [k for k in changes if k not in current]
        if unknown:
            raise ValueError(f"unknown {type(self).__name__} parameter {unknown[0]!r}")
        current.update(changes)
        return type(self).defaults(**current)


@dataclasses.dataclass(frozen=True)
class StewartParams(_TableParams):
    """Parameters of the hydraulic Stewart platform (docs/models/stewart-*.md), names as in model.toml."""

    _FOLDER = "stewart"

    # geometry (Vargas (2021), Table 6.1); theta_b, theta_t in degrees
    r_b: float
    r_t: float
    theta_b: float
    theta_t: float
    z_b: float
    z_t: float
    l_min: float
    l_max: float
    # rigid body (Vargas (2021), Table 6.2)
    m: float
    payload_mass: float
    payload_step_mass: float
    payload_step_time: float
    I_x: float
    I_y: float
    I_z: float
    g: float
    m_p: float
    # actuator (Vargas (2021), Tables 6.3 .. 6.5)
    A_1: float
    A_2: float
    V_10: float
    V_20: float
    P_s: float
    P_r: float
    beta_c: float
    dp_laminar: float
    leak_coefficient: float
    zmd: float
    zme: float
    md: float
    me: float
    flow_model: FlowModel
    c_const: tuple[float, float, float, float]
    c_slope: tuple[float, float, float, float]
    c_vsat: tuple[float, float, float, float]
    c_zero: tuple[float, float, float, float]
    valve_dynamics: bool
    omega_v: float
    xi_v: float
    # friction (Vargas (2021), eqs. (6.3), (6.4))
    friction_model: FrictionModel
    F_c_pos: float
    F_s_pos: float
    F_c_neg: float
    F_s_neg: float
    v_stribeck: float
    v_stick: float
    tau_friction: float
    F_coulomb: float
    b_viscous: float
    # end stops
    k_stop: float
    d_stop: float
    # initial state
    pose_start: tuple[float, float, float, float, float, float]
    P2_start: float
    # solver
    step_size: float
    solver: Solver
    tolerance: float
    stick_tolerance: float
    stick_band: float
    # single-actuator test bench (0: the platform)
    test_bench_leg: int

    @property
    def theta_b_rad(self) -> float:
        """theta_b in rad."""
        return math.radians(self.theta_b)

    @property
    def theta_t_rad(self) -> float:
        """theta_t in rad."""
        return math.radians(self.theta_t)

    @property
    def c(self) -> float:
        """Piston stroke c = l_max - l_min [m]."""
        return self.l_max - self.l_min

    stroke = c

    @property
    def m_total(self) -> float:
        """Translating mass of the top, m + payload_mass [kg] (payload: point mass at the origin)."""
        return self.m + self.payload_mass


@dataclasses.dataclass(frozen=True)
class ArmParams(_TableParams):
    """Parameters of the 2-DOF planar arm (Costa (2016), Table 1; docs/models/arm.md#dynamics),
    names as in model.toml."""

    _FOLDER = "arm"

    l1: float
    l2: float
    m1: float
    m2: float
    a_g: float
    c_coulomb: tuple[float, float]
    v_viscous: tuple[float, float]
    w_stick: float
    theta_start: tuple[float, float]
    step_size: float
    solver: Solver
    tolerance: float


# The Stewart FMU's Co-Simulation solver set otherwise than by default (ROS34PW2 with a
# tighter tolerance where a rod is at rest), as parameter overrides by FMU name; what the
# solver tests and ``hil bench fmu`` hold the default against:
#: classical Runge-Kutta 4 at a fixed 0.1 ms
STEWART_RK4 = {"solver": "rk4", "step_size": 1e-4}
#: the reference the solvers are held to: the same RK4 at 1e-5 s
STEWART_REFERENCE = {"solver": "rk4", "step_size": 1e-5}
#: ROS34PW2 with one tolerance for every state (``stick_tolerance`` = ``tolerance``): what the
#: tighter tolerance at rest changes
STEWART_ONE_TOLERANCE = {"stick_tolerance": StewartParams.defaults().tolerance}
