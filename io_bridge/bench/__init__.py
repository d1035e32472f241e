"""The benchmarks of ``hil bench``: they print their figures; no test asserts on them.
``machine`` (the machine and its floor), ``fmu``, ``runtime``, ``controller``, ``design``, ``memory``,
``link`` (what authentication and access control cost per round trip), and ``inprocess``
(the in-process baseline link)."""
