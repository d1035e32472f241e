"""The io_bridge: the MicroLabBox stand-in that runs a plant FMU against a controller process,
logs every run to MCAP, and reviews and analyses the logs.

- ``run``: one run (``launch``: assembles it; ``bridge``: the 1 ms loop; ``rig``: the wiring
  of plant, I/O chain and wire messages; ``plant``: the FMU through fmpy; ``commands``: the
  gate for incoming commands; ``controller``: the controller process; ``inprocess``: the
  controller called in the bridge's process instead; ``ticks``: the tick clock and timing
  statistics; ``interrupts``: signals as a flag; ``machine``: the machine and its floor).
  The I/O chain itself is ``controller_service.microlabbox``.
- ``config``: the run configuration's schema, loading and checking, TOML output.
- ``log``: the MCAP log (writer, reader, 3D scene, a run's data read back).
- ``analysis``: metrics, review (rerun), report, compare.
- ``experiments``: identification and design drivers.
- ``campaign``: ``hil campaign``, many runs of a sweep on Ray.
- ``bench``: the benchmarks of ``hil bench``.
- ``cli``: the ``hil`` command, which parses and dispatches; ``errors``: what it reports.
"""
