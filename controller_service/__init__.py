"""Controller service: controller processes, their plug-ins, the wire protocol they speak, and
the model-based work done on the controller's side (reference trajectories, identification,
robust design).  It builds on the plants' physics in ``plant_fmu`` and never imports the
bridge (``io_bridge``)."""
