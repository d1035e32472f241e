"""``hil bench fmu``: the cost of one 1 ms communication step of each plant FMU, the C
compute alone (plant_fmu/bench/step_bench.c) and through fmpy; the Stewart FMU's default solver
(ROS34PW2 with its stick tolerance) beside itself without the stick tolerance and beside
classical RK4 at a fixed 0.1 ms step (``STEWART_RK4``), measured in the same run."""

from __future__ import annotations

import subprocess
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np
from fmpy import read_model_description

from io_bridge.run.machine import machine
from io_bridge.run.plant import PlantFMU
from plant_fmu import plant
from plant_fmu.build import binary_dir, fmi_headers_dir
from plant_fmu.params import STEWART_ONE_TOLERANCE, STEWART_RK4
from plant_fmu.variables import PACKAGE_DIR


def _parameter_lists(md, parameters: dict) -> tuple[str, str]:
    """``"vr=value,..."`` of the Real and of the Integer/Enumeration parameters for step_bench;
    an Enumeration takes its item name."""
    variables = {v.name: v for v in md.modelVariables}
    reals, integers = [], []
    for name, value in parameters.items():
        v = variables[name]
        if v.type == "Real":
            reals.append(f"{v.valueReference}={value!r}")
        else:
            if isinstance(value, str):
                value = [item.name for item in v.declaredType.items].index(value) + 1
            integers.append(f"{v.valueReference}={int(value)}")
    return ",".join(reals), ",".join(integers)


def _c_step_cost(model: str, steps: int, parameters: dict) -> tuple[float, float]:
    """(p50, mean) ns per 1 ms fmi2DoStep of the FMU's own binary, timed in C."""
    fmu = plant(model).fmu()
    md = read_model_description(str(fmu))
    inputs = ",".join(str(v.valueReference) for v in md.modelVariables if v.causality == "input")
    reals, integers = _parameter_lists(md, parameters)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with zipfile.ZipFile(fmu) as z:
            lib = z.extract(f"binaries/{binary_dir(2)}/{model}.so", tmp)
        exe = tmp / "step_bench"
        subprocess.run(["cc", "-std=c99", "-O2", f"-I{fmi_headers_dir()}", str(PACKAGE_DIR / "bench" / "step_bench.c"),
                        "-o", str(exe), "-ldl", "-lm"], check=True)
        out = subprocess.run([str(exe), lib, md.guid, str(steps), "0.001", inputs, reals, integers],
                             check=True, capture_output=True, text=True)
    p50, mean = map(float, out.stdout.split())
    return p50, mean


def _fmpy_step_cost(model: str, steps: int, parameters: dict) -> tuple[float, float]:
    """(p50, mean) ns per 1 ms step through fmpy as the bridge calls it (``PlantFMU``: fmpy
    loads the FMU, the per-tick calls go to its C functions): set inputs, doStep, read every output."""
    with PlantFMU(model) as fmu:
        fmu.set_parameters(parameters)
        fmu.initialize()
        name = fmu.input_names[0]
        n_in = fmu.input_size(name)
        u = 1.5 * np.sin(3.1 * 1e-3 * np.arange(steps)[:, None] + np.arange(n_in))
        cost = np.empty(steps)
        for k in range(steps):
            began = time.perf_counter()
            fmu.set_input(name, u[k])
            fmu.step(k * 1e-3, 1e-3)
            fmu.outputs()
            cost[k] = time.perf_counter() - began
        return 1e9 * float(np.median(cost)), 1e9 * float(cost.mean())


def bench_fmu(steps: int = 5000) -> list[dict]:
    """Cost of one 1 ms communication step of each FMU, C alone and through fmpy, the
    Stewart FMU's default solver beside itself without the stick tolerance and beside
    classical RK4 at a fixed 0.1 ms step (case "old"), in the same run."""
    cases = [("StewartHydraulic", "default", {}), ("StewartHydraulic", "one tolerance", STEWART_ONE_TOLERANCE),
             ("StewartHydraulic", "old", STEWART_RK4),
             ("PlanarArm2DOF", "default", {}), ("PlanarArm2DOF", "rosenbrock", {"solver": "rosenbrock", "step_size": 1e-3})]
    rows = []
    print(f"FMU step cost per 1 ms communication step ({machine()}), {steps} steps each, p50 (mean)")
    print("| FMU | parameters | C compute [us] | through fmpy [us] |\n|---|---|---|---|")
    for model, label, params in cases:
        c = [x / 1e3 for x in _c_step_cost(model, steps, params)]
        py = [x / 1e3 for x in _fmpy_step_cost(model, steps, params)]
        shown = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in params.items())
        print(f"| {model} | {shown or 'defaults'} | {c[0]:.1f} ({c[1]:.1f}) | {py[0]:.1f} ({py[1]:.1f}) |")
        rows.append({"model": model, "case": label, "parameters": params, "c_us": c[0], "c_mean_us": c[1],
                     "fmpy_us": py[0], "fmpy_mean_us": py[1]})
    return rows
