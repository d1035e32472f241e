"""``hil bench fmu``: the cost of one 1 ms communication step of each plant FMU, the C
compute alone (plant_fmu/bench/step_bench.c) and through fmpy."""

from __future__ import annotations

import subprocess
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np
from fmpy import read_model_description

from io_bridge.bench.machine import machine
from io_bridge.run.plant import PlantFMU
from plant_fmu import plant
from plant_fmu.build import fmi_headers_dir, platform_dir
from plant_fmu.variables import PACKAGE_DIR

FAST_STEWART = {"step_size": 5e-4, "v_stick": 0.005}  # a documented trade: see plant_fmu/README.md


def _c_step_cost(model: str, steps: int, parameters: dict[str, float]) -> float:
    """ns per 1 ms fmi2DoStep of the FMU's own binary, timed in C."""
    fmu = plant(model).fmu()
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inputs = ",".join(str(v.valueReference) for v in md.modelVariables if v.causality == "input")
    params = ",".join(f"{vr[k]}={v}" for k, v in parameters.items())
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with zipfile.ZipFile(fmu) as z:
            lib = z.extract(f"binaries/{platform_dir()}/{model}.so", tmp)
        exe = tmp / "step_bench"
        subprocess.run(["cc", "-std=c99", "-O2", f"-I{fmi_headers_dir()}", str(PACKAGE_DIR / "bench" / "step_bench.c"),
                        "-o", str(exe), "-ldl", "-lm"], check=True)
        out = subprocess.run([str(exe), lib, md.guid, str(steps), "0.001", inputs, params],
                             check=True, capture_output=True, text=True)
    return float(out.stdout.strip())


def _fmpy_step_cost(model: str, steps: int, parameters: dict[str, float]) -> float:
    """ns per 1 ms step through fmpy: set inputs, doStep, read every output."""
    with PlantFMU(model) as plant:
        plant.set_parameters(parameters)
        plant.initialize()
        name = plant.input_names[0]
        n_in = len(plant.array_refs(name))
        u = 1.5 * np.sin(3.1 * 1e-3 * np.arange(steps)[:, None] + np.arange(n_in))
        began = time.perf_counter()
        for k in range(steps):
            plant.set_input(name, u[k])
            plant.step(k * 1e-3, 1e-3)
            plant.outputs()
        return 1e9 * (time.perf_counter() - began) / steps


def bench_fmu(steps: int = 5000) -> list[dict]:
    """Cost of one 1 ms communication step of each FMU, C alone and through fmpy."""
    cases = [("StewartHydraulic", "default", {}), ("StewartHydraulic", "fast", FAST_STEWART),
             ("PlanarArm2DOF", "default", {})]
    rows = []
    print(f"FMU step cost per 1 ms communication step ({machine()}), {steps} steps each")
    print("| FMU | parameters | C compute [us] | through fmpy [us] |\n|---|---|---|---|")
    for model, label, params in cases:
        c = _c_step_cost(model, steps, params) / 1e3
        py = _fmpy_step_cost(model, steps, params) / 1e3
        shown = ", ".join(f"{k}={v:g}" for k, v in params.items()) or "defaults"
        print(f"| {model} | {shown} | {c:.1f} | {py:.1f} |")
        rows.append({"model": model, "case": label, "parameters": params, "c_us": c, "fmpy_us": py})
    return rows
