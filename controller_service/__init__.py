"""Controller service: controller processes (``node``, ``python -m controller_service``), their
plug-ins (``controllers``), the wire protocol they speak (``protocol``), the MicroLabBox I/O
chain of each plant (``microlabbox``: the bridge runs it, and a model-based controller models
it), the scheduling of the loop's processes (``realtime``), the one rule set of typed settings
(``settings``), and the model-based work done on the controller's side (``trajectories``,
``identification``, ``robust`` design).  It builds on the plants' physics in ``plant_fmu``
and never imports the bridge (``io_bridge``)."""
