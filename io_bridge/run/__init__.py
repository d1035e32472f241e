"""One run: ``launch`` assembles it (config, plant, log, controller process) and hands it to
``bridge``, the 1 ms loop; ``rig`` wires the plant's outputs and inputs to the I/O chain
and the wire messages; ``plant`` is the FMU through fmpy; ``commands`` gates commands."""
