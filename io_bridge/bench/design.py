"""``hil bench design``: seconds for the Monte Carlo of eta and for each LMI design of the arm."""

from __future__ import annotations

import time

from controller_service.robust import design, eta_bounds, identified_masses
from controller_service.robust.lmi import METHODS
from hil_configs import ARM_IDENTIFICATION
from io_bridge.run.machine import machine


def bench_design(samples: int = 100_000, repeats: int = 3) -> dict:
    """Seconds for the Monte Carlo of eta with ``samples`` samples and for each LMI design
    (docs/models/arm.md), best of ``repeats``, over the bundled identification."""
    masses = identified_masses(ARM_IDENTIFICATION)
    mc = []
    for _ in range(repeats):
        began = time.perf_counter()
        bounds = eta_bounds(samples, seed=0, **masses)
        mc.append(time.perf_counter() - began)
    figures = {"monte_carlo_s": min(mc), "samples": samples}
    for method in METHODS:
        figures[f"{method}_s"] = min(design(method, bounds.vertices).solve_time for _ in range(repeats))
    print(f"Design benchmark, arm, {len(bounds.vertices)} vertices, best of {repeats} ({machine()})")
    print("| figure | seconds |\n|---|---|")
    print(f"| Monte Carlo of eta, {samples} samples | {figures['monte_carlo_s']:.4f} |")
    for method in METHODS:
        print(f"| design {method} (cvxpy, CLARABEL; both steps for H-infinity) | {figures[f'{method}_s']:.3f} |")
    return figures
