"""``hil review``: a rerun recording (.rrd) of a run, from its MCAP log alone.

The timeline is ``sim_time``, the simulated time of each tick.  Every time series is sent
column-wise with ``rr.send_columns``: one row per logged tick up to :data:`MAX_ROWS` (a 20 s
run, 20,000 ticks, keeps them all; a longer one every n-th tick, so memory does not grow
with the run), and the metrics come from every tick.  The 3D scene is decimated to
:data:`SCENE_RATE` (50 Hz, every 20th tick at 1 ms, the rate of the log's own /tf channel).

Entities, Stewart platform (lengths in mm and angles in deg in the plots, as in the
Stewart seed's chapter 7; errors are desired - actual, as in the metrics):

- ``world/base``: base plate and joints B_i (static); ``world/top``: the top's pose as a
  Transform3D, with its plate and joints T_i (static, in the top frame) under it;
  ``world/legs``: six line strips base joint -> top joint in the world frame, coloured by
  hydraulic force (blue pulling, grey 0, red pushing); ``world/desired``: the reference pose,
  with a translucent ghost of the top plate under it.
- ``pose/<coord>``: [desired, actual]; ``legs/leg_<i>``: [desired, actual] leg length;
  ``errors/translation``, ``errors/rotation``, ``errors/joint``; ``valves/voltage`` (applied,
  after the DAC); ``hydraulics/p1``, ``hydraulics/p2`` [bar], ``hydraulics/force`` [N].

Arm: ``world/arm`` (links from forward kinematics of the true angles), ``world/reference``
(the same at the reference angles, pale), ``world/joints``; ``angles/theta_<i>`` and
``velocities/omega_<i>``: [desired, actual]; ``errors/joint``; ``torque``; ``commands/applied``
(the amplifier voltages as applied) and ``commands/not_applied`` (below).

``estimates/<field>``, when the controller sent estimates with its commands (stewart-ct's
observer and adaptation): each field the commands carry, in the units of its series names,
and where the plant has the same quantity the true one beside it: ``estimates/leg_velocity``
[mm/s] as [estimated, true] per leg, ``estimates/payload_mass`` [kg], ``estimates/friction_levels`` [N].

A user's FMU (no 3D scene): ``channels/<name>`` for every sensor channel, [reference, as the
controller saw it, the plant variable behind it] in its unit; ``commands/<name>`` for every
actuator, [the command as applied (V), the plant input it made (its unit)], and
``commands/<name>/not_applied``.

A controller swap: the commands answered but not applied, every one, beside the applied ones
(``valves/not_applied``, ``commands/not_applied``, ``commands/<name>/not_applied``): the new
controller's in its shadow, the old one's while the new one blends in (the log's
/shadow/command); the swap's steps are in the event log.

A run with faults: ``faults/<n>``, one series per fault named by what it does, 1 while it is
active and 0 before and after (its start and end are in the event log too).

Every plant: ``timing/*`` (controller compute, sensor-to-command latency, tick jitter, FMU step, in
us, from /timing), ``events`` (TextLog: /events records and /status changes), and
``run/summary`` (TextDocument: status, metrics table, timing, notes, config).  A truncated
log is reviewed as far as it goes and marked INCOMPLETE in the summary and the event log.

The live view of a running run (``hil run --view``, ``hil view``: ``io_bridge.live.view``)
logs the same entities with the same blueprint through :class:`Recording`, a chunk of its
frames at a time, and this summary once the run's log is whole.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from io_bridge.analysis import runinfo
from io_bridge.analysis.metrics import run_with_metrics
from io_bridge.config.faults import EVENT_END as FAULT_END, EVENT_START as FAULT_START
from io_bridge.config.toml import to_toml
from io_bridge.errors import HilError
from io_bridge.log import scene
from io_bridge.log.rundata import RunData

APP_ID = "hil_review"
TIMELINE = "sim_time"
SCENE_RATE = 50.0  # Hz of the 3D scene
MAX_ROWS = 50_000  # rows of each time series

LEG_COLORS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75)]
DESIRED = (110, 110, 110)
ACTUAL = (31, 119, 180)
GHOST = (60, 200, 90)
FAULT = (214, 39, 40)  # the faults' series, red as in hil report
#: StewartEstimates fields (wire.proto): (scale, unit, line names or the per-leg stem, the true /truth field)
ESTIMATES = {"leg_length": (1e3, "mm", "L", "leg_length"), "leg_velocity": (1e3, "mm/s", "v", "leg_velocity"),
             "p1": (1e-5, "bar", "p1 leg ", "p1"), "p2": (1e-5, "bar", "p2 leg ", "p2"),
             "payload_mass": (1.0, "kg", ["payload mass"], None),
             "friction_levels": (1.0, "N", ["F_c extending", "F_s extending", "F_c retracting", "F_s retracting"],
                                 None)}

def force_colors(forces: np.ndarray, scale: float) -> np.ndarray:
    """RGBA uint8 (..., 4) of forces on the scale the MCAP scene uses (scene.force_colors)."""
    return np.round(scene.force_colors(forces, scale) * 255).astype(np.uint8)


def nice_ceiling(x: float) -> float:
    """The smallest of 1, 2, 5 x 10^k that is >= x (x > 0), else 1."""
    if not np.isfinite(x) or x <= 0:
        return 1.0
    e = 10.0 ** np.floor(np.log10(x))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * e >= x * (1 - 1e-12):
            return float(m * e)
    return float(10 * e)


def _hexagon_mesh(points: np.ndarray):
    """Vertices and triangles of the (convex, ordered by angle) hexagon through six joints."""
    order = np.argsort(np.arctan2(points[:, 1], points[:, 0]))
    ring = points[order]
    centre = ring.mean(axis=0)
    vertices = np.vstack([centre, ring])
    triangles = np.array([[0, 1 + i, 1 + (i + 1) % 6] for i in range(6)], dtype=np.uint32)
    return vertices, triangles, np.vstack([ring, ring[:1]])


class Recording:
    """The entities of a run's recording (module docstring) in the recording stream ``rec``, as
    one plant ``run`` has them: :meth:`rows` logs a RunData's rows into them, a whole run at
    once (``hil review``) or a live run's chunks of view frames one after the other
    (``io_bridge.live.view``), :meth:`events` its events.  What is static (the plates and joints,
    each series' names and colours) goes with the first rows that need it; the legs' colour
    scale is the largest force seen so far (:func:`nice_ceiling`)."""

    def __init__(self, rec, run: RunData):
        import rerun as rr

        self.rr, self.rec, self.kind = rr, rec, run.kind
        self.params = runinfo.plant_params(run) if run.kind != "channels" else None
        self.force_scale = 0.0  # N, of the legs' colours
        self._styled: set[str] = set()  # entities whose static part is logged
        self.estimates: list[str] = []  # the estimates fields the commands carried so far
        self._index: tuple = (None, None)  # the last time array given to series() and its time column
        self._faults: dict[str, str] = {}  # a fault's description -> its entity, faults/<n>
        self._faults_active: dict[str, bool] = {}

    def _first(self, path: str) -> bool:
        """Whether ``path``'s static part is still to be logged (True once)."""
        if path in self._styled:
            return False
        self._styled.add(path)
        return True

    def series(self, path: str, time: np.ndarray, values: np.ndarray, names, colors=None) -> None:
        """One entity with k scalars per row (k lines), one row per time [s]."""
        rr = self.rr
        t = np.asarray(time, dtype=float)
        v = np.asarray(values, dtype=float).reshape(len(t), -1)
        k = v.shape[1]
        if self._first(path):
            colors = colors or [LEG_COLORS[i % len(LEG_COLORS)] for i in range(k)]
            self.rec.log(path, rr.SeriesLines(names=list(names), colors=list(colors)), static=True)
        if len(t) == 0:
            return
        if self._index[0] is not time:  # the series of one run share their time column
            self._index = (time, [_time_column(rr, t)])
        rr.send_columns(path, indexes=self._index[1],
                        columns=rr.Scalars.columns(scalars=v.reshape(-1)).partition([k] * len(t)),
                        recording=self.rec)

    def rows(self, run: RunData, notes: list[str] | None = None) -> None:
        """Log the rows of ``run`` (one plant's, as this recording's); ``notes`` gets how they were
        decimated and what the colours say."""
        notes = [] if notes is None else notes
        {"stewart": self._stewart, "arm": self._arm, "channels": self._channels}[self.kind](run, notes)
        self._timing(run)
        self.estimates += [name for name in run.estimates if name != "time" and name not in self.estimates]

    def legend(self) -> list[str]:
        """What the 3D scene's colours and ghosts say (the summary's notes)."""
        if self.kind == "stewart":
            return [f"Leg colour = hydraulic force on a diverging scale: blue = -{self.force_scale:g} N (pulling), "
                    f"grey = 0 N, red = +{self.force_scale:g} N (pushing), clipped beyond.",
                    "The translucent green hexagon (world/desired) is the top plate at the reference pose."]
        if self.kind == "arm":
            return ["world/arm: the links at the true angles (blue); world/reference: at the reference angles "
                    "(pale green ghost)."]
        return []

    def _stewart(self, run: RunData, notes: list[str]) -> None:
        from scipy.spatial.transform import Rotation

        from plant_fmu.stewart.kinematics import base_joints, leg_vectors, top_joints

        rr, rec, p = self.rr, self.rec, self.params
        B, T = np.asarray(base_joints(p)), np.asarray(top_joints(p))
        tr, ref, n = run.truth, run.reference, len(run.time)

        # ---- 3D
        if self._first("world"):
            rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
            v, tri, ring = _hexagon_mesh(B)
            rec.log("world/base/plate", rr.Mesh3D(vertex_positions=v, triangle_indices=tri,
                                                  albedo_factor=(150, 150, 150, 255)), static=True)
            rec.log("world/base/joints", rr.Points3D(B, radii=0.015, colors=(60, 60, 60),
                                                     labels=[f"B{i + 1}" for i in range(6)]), static=True)
            v, tri, ring = _hexagon_mesh(T)
            rec.log("world/top/plate", rr.Mesh3D(vertex_positions=v, triangle_indices=tri,
                                                 albedo_factor=(70, 110, 160, 255)), static=True)
            rec.log("world/top/joints", rr.Points3D(T, radii=0.015, colors=(30, 50, 90),
                                                    labels=[f"T{i + 1}" for i in range(6)]), static=True)
            rec.log("world/desired/ghost", rr.Mesh3D(vertex_positions=v, triangle_indices=tri,
                                                     albedo_factor=(*GHOST, 70)), static=True)
            rec.log("world/desired/outline", rr.LineStrips3D([ring], radii=0.004, colors=GHOST), static=True)

        every = _decimation(run)
        idx = np.arange(0, n, every)
        if n:
            self.force_scale = max(self.force_scale, nice_ceiling(float(np.nanmax(np.abs(tr["hydraulic_force"])))))
        if len(idx):
            t3 = run.time[idx]
            pose, pose_d = tr["pose"][idx], ref["pose"][idx]
            index = [_time_column(rr, t3)]
            for path, X in (("world/top", pose), ("world/desired", pose_d)):
                quat = Rotation.from_euler("XYZ", X[:, 3:]).as_quat()  # R = Rx Ry Rz (Vargas (2021), eq. (3.9))
                rr.send_columns(path, indexes=index,
                                columns=rr.Transform3D.columns(translation=X[:, :3], quaternion=quat), recording=rec)
            S, _ = leg_vectors(pose, p)  # (m, 6, 3) top joint - base joint
            strips = np.stack([np.broadcast_to(B, S.shape), B + S], axis=2).reshape(-1, 2, 3)
            colors = force_colors(tr["hydraulic_force"][idx], self.force_scale or 1.0).reshape(-1, 4)
            rr.send_columns("world/legs", indexes=index,
                            columns=rr.LineStrips3D.columns(strips=strips, colors=colors,
                                                            radii=np.full(len(strips), 0.012))
                            .partition([6] * len(idx)), recording=rec)
        if not _note_scene(notes, every, len(idx), n, run.stride):
            return
        notes += self.legend()

        # ---- time series
        t = run.time
        scale = np.array([1e3, 1e3, 1e3, *(3 * [np.degrees(1.0)])])
        units = ["mm"] * 3 + ["deg"] * 3
        for j, c in enumerate(runinfo.STEWART_COORDS):
            self.series(f"pose/{c}", t, np.stack([ref["pose"][:, j], tr["pose"][:, j]], axis=1) * scale[j],
                        [f"{c} desired [{units[j]}]", f"{c} actual [{units[j]}]"], [DESIRED, ACTUAL])
        for i in range(6):
            self.series(f"legs/leg_{i + 1}", t, np.stack([ref["leg"][:, i], tr["leg_length"][:, i]], axis=1) * 1e3,
                        [f"L{i + 1} desired [mm]", f"L{i + 1} actual [mm]"], [DESIRED, ACTUAL])
        err = (ref["pose"] - tr["pose"]) * scale
        self.series("errors/translation", t, err[:, :3], [f"e_{c} [mm]" for c in ("x", "y", "z")])
        self.series("errors/rotation", t, err[:, 3:], [f"e_{c} [deg]" for c in ("alpha", "beta", "gamma")])
        self.series("errors/joint", t, (ref["leg"] - tr["leg_length"]) * 1e3, [f"e_L{i + 1} [mm]" for i in range(6)])
        self.series("valves/voltage", t, tr["valve_voltage"], [f"u{i + 1} [V]" for i in range(6)])
        self._not_applied(run, "valves/not_applied", [f"u{i + 1} not applied [V]" for i in range(6)])
        self.series("hydraulics/p1", t, tr["p1"] / 1e5, [f"p1 leg {i + 1} [bar]" for i in range(6)])
        self.series("hydraulics/p2", t, tr["p2"] / 1e5, [f"p2 leg {i + 1} [bar]" for i in range(6)])
        self.series("hydraulics/force", t, tr["hydraulic_force"], [f"F{i + 1} [N]" for i in range(6)])
        self._estimates(run)

    def _estimates(self, run: RunData) -> None:
        """``estimates/<field>`` of every estimate the commands carried (module docstring); a per-leg
        quantity the plant has, as one entity per leg with [estimated, true] (the truth of the same
        tick: commands and truth are thinned alike, by seq)."""
        est = run.estimates
        if not est:
            return
        tick = np.searchsorted(run.time, est["time"])  # the kept truth rows of the estimates' ticks
        tick = np.minimum(tick, max(len(run.time) - 1, 0))
        for name, values in est.items():
            if name == "time" or name not in ESTIMATES:
                continue
            scale, unit, names, true = ESTIMATES[name]
            if true is None:
                self.series(f"estimates/{name}", est["time"], values * scale, [f"{n} [{unit}]" for n in names])
                continue
            for i in range(values.shape[1]):
                self.series(f"estimates/{name}/leg_{i + 1}", est["time"],
                            np.stack([values[:, i], run.truth[true][tick, i]], axis=1) * scale,
                            [f"{names}{i + 1} estimated [{unit}]", f"{names}{i + 1} true [{unit}]"], [ACTUAL, DESIRED])

    def _arm(self, run: RunData, notes: list[str]) -> None:
        from plant_fmu.arm.dynamics import tip_position

        rr, rec, p = self.rr, self.rec, self.params
        tr, ref, n = run.truth, run.reference, len(run.time)

        if self._first("world"):
            rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Y_UP, static=True)  # the arm's plane is x-y, gravity -y
            reach = p.l1 + p.l2
            a = np.linspace(0, 2 * np.pi, 73)
            circle = np.stack([reach * np.cos(a), reach * np.sin(a), 0 * a], axis=1)
            rec.log("world/workspace", rr.LineStrips3D([circle], radii=0.001, colors=(200, 200, 200)), static=True)
            rec.log("world/base", rr.Points3D([[0.0, 0.0, 0.0]], radii=0.02, colors=(60, 60, 60), labels=["base"]),
                    static=True)
        every = _decimation(run)
        idx = np.arange(0, n, every)
        if len(idx):
            index = [_time_column(rr, run.time[idx])]
            for path, theta, color, radius in (("world/reference", ref["theta"][idx], GHOST, 0.006),
                                               ("world/arm", tr["theta"][idx], ACTUAL, 0.012)):
                elbow = np.stack([p.l1 * np.cos(theta[:, 0]), p.l1 * np.sin(theta[:, 0])], axis=1)
                tip = tip_position(theta, p)
                pts = np.zeros((len(idx), 3, 3))
                pts[:, 1, :2], pts[:, 2, :2] = elbow, tip
                rr.send_columns(path, indexes=index,
                                columns=rr.LineStrips3D.columns(strips=pts,
                                                                colors=np.tile([*color, 255], (len(idx), 1)),
                                                                radii=np.full(len(idx), radius)), recording=rec)
                if path == "world/arm":
                    rr.send_columns("world/joints", indexes=index,
                                    columns=rr.Points3D.columns(positions=pts.reshape(-1, 3))
                                    .partition([3] * len(idx)), recording=rec)
        if not _note_scene(notes, every, len(idx), n, run.stride):
            return
        notes += self.legend()
        t = run.time
        for j in range(2):
            self.series(f"angles/theta_{j + 1}", t, np.stack([ref["theta"][:, j], tr["theta"][:, j]], axis=1),
                        [f"theta_{j + 1} reference [rad]", f"theta_{j + 1} actual [rad]"], [DESIRED, ACTUAL])
            self.series(f"velocities/omega_{j + 1}", t, np.stack([ref["omega"][:, j], tr["omega"][:, j]], axis=1),
                        [f"omega_{j + 1} reference [rad/s]", f"omega_{j + 1} actual [rad/s]"], [DESIRED, ACTUAL])
        self.series("errors/joint", t, ref["theta"] - tr["theta"], ["e_1 [rad]", "e_2 [rad]"])
        self.series("torque", t, tr["torque"], ["tau_1 [N m]", "tau_2 [N m]"])
        self.series("commands/applied", run.commands["time"], run.commands["values"], ["u_1 [V]", "u_2 [V]"])
        self._not_applied(run, "commands/not_applied", ["u_1 not applied [V]", "u_2 not applied [V]"])

    def _channels(self, run: RunData, notes: list[str]) -> None:
        """A user FMU's channels: one plot per sensor and per actuator channel (module docstring)."""
        n = len(run.time)
        if n == 0:
            notes.append("The log holds no complete tick: no time series.")
            return
        notes.append("No 3D scene (a user's FMU); " + (
            f"every time series has one row per logged tick ({n} rows)." if run.stride == 1 else
            f"the time series have every {run.stride}th tick ({n} rows); the metrics use every tick."))
        channels = run.channels
        for c in channels.sensors:
            lines, names, colors = [], [], []
            series = ((run.reference_of(c.name), "reference", DESIRED), (run.sensor(c.name), "sensor", ACTUAL),
                      (run.truth_of(c.name), "plant", GHOST))
            for values, label, color in series:
                if values is not None:
                    lines.append(values)
                    names.append(f"{c.name} {label} [{c.unit}]")
                    colors.append(color)
            self.series(f"channels/{c.name}", run.time, np.stack(lines, axis=1), names, colors)
        for a in channels.actuators:
            self.series(f"commands/{a.name}/applied", run.time, run.truth_of(a.name),
                        [f"{a.name} plant input [{a.unit}]"], [ACTUAL])
            self.series(f"commands/{a.name}/command", run.commands["time"], run.command(a.name),
                        [f"{a.name} command [V]"], [DESIRED])
        for j, a in enumerate(channels.actuators):
            self._not_applied(run, f"commands/{a.name}/not_applied", [f"{a.name} not applied [V]"], j)

    def _not_applied(self, run: RunData, path: str, names, column: int | None = None) -> None:
        """The commands a swap's controllers answered but were not applied (module docstring), at
        ``path`` once there are any: every actuator's, or ``column``'s."""
        values = run.not_applied.get("values")
        if values is None or len(values) == 0:
            return
        self.series(path, run.not_applied["time"], values if column is None else values[:, column], names)

    def _timing(self, run: RunData) -> None:
        timing = run.timing
        if len(timing["time"]) == 0:
            return
        for key, path, name in (("compute", "timing/controller_compute", "controller compute [us]"),
                                ("latency", "timing/latency", "sensor-to-command latency [us]"),
                                ("jitter", "timing/tick_jitter", "tick jitter [us]"),
                                ("step", "timing/fmu_step", "FMU step [us]")):
            values = timing[key]
            if np.isfinite(values).any():  # tick jitter is NaN throughout a lockstep run
                self.series(path, timing["time"], values * 1e6, [name], [ACTUAL])

    def events(self, run: RunData, status: runinfo.Status | None = None) -> None:
        """The run's events (and its status changes) into ``events``; an incomplete ``status``
        adds its headline at the last tick."""
        rr = self.rr
        errors = {"watchdog", "fmu_error", "fk_failure"}
        texts, levels, times = [], [], []
        for t, kind, detail in run.events:
            times.append(t)
            texts.append(f"{kind}: {detail}" if detail else kind)
            levels.append("ERROR" if kind in errors or kind.endswith(("ABORTED", "FAILED")) else
                          "INFO" if kind.startswith("status") else "WARN")
            if kind in (FAULT_START, FAULT_END):
                self._fault_edge(t, detail, kind == FAULT_START)
        if status is not None:  # the whole run: a fault still active at its end lasts to the end
            for detail in [d for d, on in self._faults_active.items() if on]:
                self.series(self._faults[detail], np.array([run.duration]), np.array([1.0]), [detail], [FAULT])
        if status is not None and status.incomplete:
            times.append(float(run.time[-1]) if len(run.time) else 0.0)
            texts.append(status.headline)
            levels.append("ERROR")
        if texts:
            order = np.argsort(np.asarray(times), kind="stable")
            rr.send_columns("events", indexes=[_time_column(rr, np.asarray(times)[order])],
                            columns=rr.TextLog.columns(text=[texts[i] for i in order],
                                                       level=[levels[i] for i in order]), recording=self.rec)

    def _fault_edge(self, t: float, detail: str, on: bool) -> None:
        """A fault's start (``on``) or end at ``t`` [s] on its ``faults/<n>`` series: 1 while it
        is active, 0 before and after, each edge two rows at ``t``."""
        path = self._faults.setdefault(detail, f"faults/{len(self._faults) + 1}")
        self._faults_active[detail] = on
        self.series(path, np.array([t, t]), np.array([0.0, 1.0] if on else [1.0, 0.0]), [detail], [FAULT])

    def summary(self, text: str) -> None:
        """The run/summary document (markdown); a later one replaces it."""
        self.rec.log("run/summary", self.rr.TextDocument(text, media_type=self.rr.MediaType.MARKDOWN), static=True)


def _time_column(rr, seconds):
    """The sim_time index in exact nanoseconds (as the MCAP log times: round(t * 1e9))."""
    ns = np.round(np.asarray(seconds, dtype=float) * 1e9).astype(np.int64)
    return rr.TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))


def _decimation(run: RunData) -> int:
    """Every how many kept rows a 3D frame is sent (SCENE_RATE, or every row when the series are
    thinned below it)."""
    return max(1, int(round(1.0 / (SCENE_RATE * run.period * run.stride))))


def _note_scene(notes: list[str], every: int, frames: int, rows: int, stride: int) -> bool:
    """Say how the scene was decimated; False (and say so) when no tick was logged."""
    if rows == 0:
        notes.append("The log holds no complete tick: no 3D frames and no time series.")
        return False
    notes.append(f"3D scene decimated to {SCENE_RATE:g} Hz (every {every}th row, {frames} frames); "
                 + (f"every time series has one row per logged tick ({rows} rows)." if stride == 1 else
                    f"the time series have every {stride}th tick ({rows} rows); the metrics use every tick."))
    return True


def summary_markdown(run: RunData, status: runinfo.Status, notes: list[str]) -> str:
    """The run/summary document: status, metrics, timing, notes and config."""
    lines = [f"# {run.path.stem}", ""]
    lines += [f"**{status.headline}**" if status.incomplete else f"**Status**: {status.headline}", ""]
    lines += runinfo.description_lines(run, status) + [""]
    lines += ["## Metrics", ""] + runinfo.metrics_lines(run, status)
    lines += ["## Timing (from /timing)", ""]
    lines += runinfo.timing_lines(run)
    lines += ["", "## This recording", "", f"- Timeline `{TIMELINE}` = simulated time.",
              "- Errors are desired - actual."]
    lines += [f"- {n}" for n in notes]
    if run.events_left_out:
        lines.append(f"- {run.events_left_out} more events are in the log than the {len(run.events)} shown.")
    lines += ["", "## Config", "", "```toml", to_toml(run.config), "```", ""]
    return "\n".join(lines)


def blueprint(kind: str, realtime: bool = False, estimates=(), channels=None, faults: bool = False):
    """The default layout: tabs overview (3D and key plots), pose/legs or velocities,
    errors, hydraulics, the controller's ``estimates`` (names of the fields it sent, if any),
    timing, run (summary document and event log); a user's FMU (``channels``, its channel
    map): its sensor channels, its actuators, timing, run.  A run with ``faults`` has their
    plot (1 while a fault is active) in its overview, or beside its sensor channels."""
    import rerun.blueprint as rrb

    def ts(origin, name):
        return rrb.TimeSeriesView(origin=origin, name=name)

    fault_view = [ts("faults", "faults (1: active)")] if faults else []

    timing = rrb.Vertical(ts("timing/controller_compute", "controller compute [us]"),
                          ts("timing/latency", "sensor-to-command latency [us]"),
                          *([ts("timing/tick_jitter", "tick jitter [us]")] if realtime else []),
                          ts("timing/fmu_step", "FMU step [us]"), name="timing")
    run_tab = rrb.Horizontal(rrb.TextDocumentView(origin="run/summary", name="summary"),
                             rrb.TextLogView(origin="events", name="events"), name="run")
    if kind == "channels":
        sensors = rrb.Grid(*[ts(f"channels/{c.name}", f"{c.name} [{c.unit}]") for c in channels.sensors],
                           *fault_view, name="sensors")
        actuators = rrb.Grid(*[ts(f"commands/{a.name}", f"{a.name} [V | {a.unit}]") for a in channels.actuators],
                             name="actuators")
        tabs = [sensors, actuators, timing, run_tab]
    elif kind == "stewart":
        units = ["mm"] * 3 + ["deg"] * 3
        pose = rrb.Grid(*[ts(f"pose/{c}", f"{c} [{u}]") for c, u in zip(runinfo.STEWART_COORDS, units)], name="pose")
        overview = rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="Stewart platform"),
            rrb.Vertical(ts("errors/translation", "translation error [mm]"),
                         ts("errors/joint", "joint error [mm]"), ts("valves/voltage", "valve voltage [V]"),
                         *fault_view),
            column_shares=[3, 2], name="overview")
        tabs = [overview, pose,
                rrb.Grid(*[ts(f"legs/leg_{i}", f"leg {i} [mm]") for i in range(1, 7)], name="legs"),
                rrb.Vertical(ts("errors/translation", "translation error [mm]"),
                             ts("errors/rotation", "rotation error [deg]"),
                             ts("errors/joint", "joint error [mm]"), name="errors"),
                rrb.Vertical(ts("valves/voltage", "valve voltage [V]"), ts("hydraulics/p1", "p1 [bar]"),
                             ts("hydraulics/p2", "p2 [bar]"), ts("hydraulics/force", "hydraulic force [N]"),
                             name="hydraulics"),
                *([rrb.Grid(*[ts(f"estimates/{name}", name) for name in estimates if name in ESTIMATES],
                            name="estimates")] if estimates else []),
                timing, run_tab]
    else:
        overview = rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="arm"),
            rrb.Vertical(ts("angles/theta_1", "theta_1 [rad]"), ts("angles/theta_2", "theta_2 [rad]"),
                         ts("errors/joint", "joint error [rad]"), ts("torque", "torque [N m]"),
                         ts("commands", "command [V]"), *fault_view),
            column_shares=[3, 2], name="overview")
        tabs = [overview, rrb.Grid(ts("velocities/omega_1", "omega_1 [rad/s]"),
                                   ts("velocities/omega_2", "omega_2 [rad/s]"), name="velocities"),
                timing, run_tab]
    return rrb.Blueprint(rrb.Tabs(*tabs), collapse_panels=False)


def record(run: RunData, rec) -> runinfo.Status:
    """Log the whole run into the recording stream ``rec``."""
    status = runinfo.status_of(run)
    notes: list[str] = []
    recording = Recording(rec, run)
    recording.rows(run, notes)
    recording.events(run, status)
    recording.summary(summary_markdown(run, status, notes))
    return status


def recording_blueprint(run: RunData, estimates=()):
    """:func:`blueprint` of ``run``'s plant and mode, with the tab of the ``estimates`` fields."""
    return blueprint(run.kind, run.config["run"]["mode"] == "realtime", estimates, run.channels,
                     bool(run.config.get("fault")))


def review(log_path: str | Path, rrd_path: str | Path | None = None, spawn: bool = False
           ) -> tuple[Path, runinfo.Status]:
    """Write the rerun recording of the run logged at ``log_path`` to ``rrd_path`` (default:
    the log path with .rrd); its path and the run's status.  ``spawn`` then opens it in the
    viewer."""
    import rerun as rr

    log_path = Path(log_path)
    out = Path(rrd_path) if rrd_path is not None else log_path.with_suffix(".rrd")
    if out.parent.exists() and not out.parent.is_dir():
        raise HilError(f"--rrd {out}: {out.parent} is a file, not a folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    run = run_with_metrics(log_path, max_rows=MAX_ROWS)
    recording_id = run.info.metadata.get("run", {}).get("run_id") or log_path.stem
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id, send_properties=True)
    rec.save(out, default_blueprint=recording_blueprint(run, [name for name in run.estimates if name != "time"]))
    rec.send_recording_name(log_path.stem)
    status = record(run, rec)
    rec.flush()
    rec.disconnect()
    if spawn:
        viewer = Path(sys.executable).with_name("rerun")
        exe = str(viewer) if viewer.exists() else shutil.which("rerun")
        if exe is None:
            raise HilError("no rerun viewer found (pip install rerun-sdk)")
        subprocess.Popen([exe, str(out)], stdin=subprocess.DEVNULL, start_new_session=True)
    return out, status
