"""The benchmarks of ``hil bench``, each printing its figures: ``fmu`` (a plant FMU's step),
``runtime`` and ``scheduling`` (the 1 kHz loop, lockstep and realtime), ``controller``
(stewart-ct's compute), ``io`` (the I/O chain's tick), ``log`` (the log's bytes and cost),
``link`` (what authentication and access control cost per round trip) and ``transport``
(the round trip under each way of receiving and publishing), both over ``pingpong``,
``design`` (the arm's LMI designs), ``memory`` (peak RSS) and ``campaign`` (runs per minute
on Ray).  The machine and its floor are ``io_bridge.run.machine``, the in-process controller
side ``io_bridge.run.inprocess``."""
