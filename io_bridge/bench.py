"""Benchmarks (``hil bench ...``): they print their figures; no test asserts on them."""

from __future__ import annotations

import platform
import subprocess
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np
from fmpy import read_model_description

from io_bridge.plant import PlantFMU
from plant_fmu import PACKAGE_DIR, fmu_path
from plant_fmu.build import fmi_headers_dir, platform_dir

FAST_STEWART = {"step_size": 5e-4, "v_stick": 0.005}  # a documented trade: see plant_fmu/README.md


def machine() -> str:
    load = Path("/proc/loadavg").read_text().split()[0] if Path("/proc/loadavg").exists() else "?"
    return f"{platform.processor() or platform.machine()}, {__import__('os').cpu_count()} cores, load {load}"


def _c_step_cost(model: str, steps: int, parameters: dict[str, float]) -> float:
    """ns per 1 ms fmi2DoStep of the FMU's own binary, timed in C."""
    md = read_model_description(str(fmu_path(model)))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inputs = ",".join(str(v.valueReference) for v in md.modelVariables if v.causality == "input")
    params = ",".join(f"{vr[k]}={v}" for k, v in parameters.items())
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with zipfile.ZipFile(fmu_path(model)) as z:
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
