"""``hil design arm``: the arm's robust LMI designs (Costa (2016), eqs. (84) .. (105);
docs/models/arm.md#polytopic and the sections after it) over the uncertainty
polytope of an identification, with their certificates; ``--json`` writes the result
(``--json -``: to standard output, the report then goes to standard error) and
``--write-overlay`` a partial config for ``arm-robust``."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from controller_service.robust import DesignInfeasible, design, eta_bounds, identified_masses
from io_bridge.config.toml import overlay_toml
from io_bridge.errors import ExperimentError
from io_bridge.experiments.identify_arm import arm_model


def main(args) -> int:
    """Design ``args.method`` over ``args.identification``; exit code 0 when certified."""
    try:
        masses = identified_masses(args.identification)
    except (OSError, ValueError, KeyError) as exc:
        raise ExperimentError(f"--identification {args.identification}: {exc}") from None
    t0 = time.perf_counter()
    bounds = eta_bounds(args.samples, args.seed, **masses)
    mc_time = time.perf_counter() - t0
    try:
        r = design(args.method, bounds.vertices, alpha=args.alpha, rho=args.rho, eps=args.eps,
                   gamma_factor=args.gamma_factor)
    except DesignInfeasible as exc:
        raise ExperimentError(str(exc)) from None
    out = sys.stderr if args.json == "-" else sys.stdout
    _print_design(r, bounds, mc_time, args.identification, out)
    if args.json:
        doc = r.as_dict()
        doc["eta_bounds"] = bounds.as_dict()
        doc["monte_carlo_time_s"] = mc_time
        if args.json == "-":
            print(json.dumps(doc, indent=2))
        else:
            Path(args.json).write_text(json.dumps(doc, indent=2))
            print(f"wrote {args.json}", file=out)
    if args.write_overlay:
        _write_overlay(args.write_overlay, args.identification, r)
        print(f"wrote {args.write_overlay}", file=out)
    return 0 if r.certificate["ok"] else 1


def _print_design(r, bounds, mc_time: float, identification, out) -> None:
    c = r.certificate
    with np.printoptions(precision=4, suppress=True):
        lines = [f"design arm --method {r.method}  (u = -K x, x = [e1, e2, e1_dot, e2_dot])",
                 f"masses m_hat = {bounds.m_hat}, sigma % = {bounds.sigma_percent} ({identification}), "
                 f"plant {bounds.m_true}",
                 f"eta bounds ({bounds.samples} samples, seed {bounds.seed}, {bounds.n_sigma:g} sigma, "
                 f"{len(bounds.vertices)} vertices, {mc_time:.3f} s):"]
        for name, b in (("lower", bounds.lower), ("upper", bounds.upper)):
            lines.append(f"  {name} [[{b[0, 0]:.4f}, {b[0, 1]:.4f}], [{b[1, 0]:.4f}, {b[1, 1]:.4f}]]")
        lines += [f"K =\n{r.K}",
                  "gamma = " + ("n/a" if r.gamma is None else f"{r.gamma:.6g} (gamma* = {r.gamma_star:.6g})"),
                  "weights: " + ", ".join(f"{k}={v:g}" for k, v in r.weights.items()),
                  f"solve time: {r.solve_time:.3f} s ({r.solver}: {', '.join(r.solver_status)}; the certificate "
                  f"below checks K and X without the solver)",
                  f"certificate ok = {c['ok']}: " + ", ".join(f"{k}={v}" for k, v in c["checks"].items()),
                  f"  X min eigenvalue {c['X_min_eigenvalue']:.4g}; max vertex-LMI eigenvalue "
                  f"{max(c['vertex_lmi_max_eigenvalue']):.4g}",
                  f"  spectral abscissa (max over vertices) {max(c['spectral_abscissa']):.4f} "
                  f"(bound {c['spectral_abscissa_bound']:g})",
                  f"  H-inf norm w -> z=[x; rho u] by frequency sweep (max over vertices) "
                  f"{max(c['hinf_norm_w_to_z']):.6g}"]
    print("\n".join(lines), file=out)


def _write_overlay(path, identification, r) -> None:
    """K and (from an identification file) the model for arm-robust, as a partial config for
    ``hil run CONFIG --overlay FILE``."""
    weights = " ".join(f"{k}={v:g}" for k, v in r.weights.items())
    comments = [f"hil design arm --method {r.method} ({weights}) over {identification}",
                "for arm-robust: hil run hil_configs/arm_*.toml --overlay THIS_FILE"]
    parameters = {"K": r.K.tolist()}
    if identification != "seed":
        parameters["model"] = arm_model(json.loads(Path(identification).read_text()))
    Path(path).write_text(overlay_toml(comments, {"controller": {"parameters": parameters}}))
