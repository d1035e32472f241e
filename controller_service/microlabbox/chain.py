"""The I/O chain of a run's plant, built from its settings: :func:`make_io` (the compiled
chain; the numpy classes it is built on are the reference)."""

from __future__ import annotations

from typing import Any, Mapping

from controller_service.microlabbox.compiled import CompiledArmIO, CompiledStewartIO
from plant_fmu import plant


def _param(params, name: str, default: float) -> float:
    if params is None:
        return default
    if isinstance(params, Mapping):
        return float(params.get(name, default))
    return float(getattr(params, name, default))


def make_io(name: str, settings: Mapping[str, Any] | None = None, params=None, seed: int = 0,
            dt: float = 0.001) -> CompiledStewartIO | CompiledArmIO:
    """Build the compiled I/O chain of plant ``name`` (``"stewart"``/``"arm"`` or the FMU model name).

    ``settings``: optional ``"preset"`` (default ``"microlabbox"``) plus overrides of
    :data:`controller_service.microlabbox.settings.SETTINGS`; ``params``: mapping or object with ``l_min``, ``l_max`` (Stewart;
    defaults 0.534, 0.834 m); ``seed``: integer seed of all noise and offsets; ``dt``: loop
    period of the filters [s].
    """
    kind = plant(name).kind
    if kind == "stewart":
        return CompiledStewartIO(settings, l_min=_param(params, "l_min", 0.534),
                                 l_max=_param(params, "l_max", 0.834), dt=dt, seed=seed)
    return CompiledArmIO(settings, dt=dt, seed=seed)
