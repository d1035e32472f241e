"""One run: ``launch`` assembles it (config, plant, log, controller process) and hands it to
``bridge``, the 1 ms loop; ``hello`` is a controller's hello the bridge waits for (the run's
first controller's, a swap's); ``rig`` wires the plant's outputs and inputs to the I/O chain
and the wire messages; ``plant`` is the FMU through fmpy; ``commands`` gates commands;
``controller`` starts the controller's process and ``inprocess`` calls the controller in the
bridge's process instead; ``ticks`` is the per-stage tick clock and its timing statistics;
``interrupts`` takes SIGINT and SIGTERM as a flag; ``machine`` is the machine and its floor
(what it does to a loop with no work)."""
