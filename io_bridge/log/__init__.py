"""The run's MCAP log: ``log.proto`` (the log-only messages), ``writer``, ``reader``, ``scene``
(the Foxglove 3D scene) and ``rundata`` (a run's per-tick arrays read back)."""
