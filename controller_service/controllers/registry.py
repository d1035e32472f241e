"""Controllers by name: the registered plug-ins, or ``package.module:Class`` for a user's own."""

from __future__ import annotations

import importlib

from controller_service.controllers.arm_pd import ArmPD
from controller_service.controllers.arm_robust import ArmRobust
from controller_service.controllers.pid import PID
from controller_service.controllers.stewart_ct import StewartCT
from controller_service.controllers.stewart_openloop import StewartOpenLoop
from controller_service.controllers.stewart_pi import StewartPI

CONTROLLERS = {
    "stewart-pi": StewartPI,
    "stewart-ct": StewartCT,
    "stewart-openloop": StewartOpenLoop,
    "arm-pd": ArmPD,
    "arm-robust": ArmRobust,
    "pid": PID,
}


def resolve(name: str) -> type:
    """The controller class registered as ``name`` or importable as ``module:Class``."""
    if name in CONTROLLERS:
        return CONTROLLERS[name]
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            cls = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise ValueError(f"controller {name!r} cannot be imported: {exc}") from None
        for needed in ("kind", "reset", "step"):
            if not hasattr(cls, needed):
                raise ValueError(f"controller {name!r} has no {needed!r}: see controller_service/controllers/base.py")
        return cls
    raise ValueError(f"unknown controller {name!r}; registered: {', '.join(sorted(CONTROLLERS))}, "
                     "or give module:Class")
