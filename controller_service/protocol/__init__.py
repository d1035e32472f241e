"""The wire protocol between the bridge and a controller: all a controller author needs.

- ``wire.proto``: the messages (package ``hil.v1``), who publishes what, units, versioning.
  A controller in another language implements this file and ``keys.py``, and joins with
  the run's credentials as ``access.py`` says.
- ``keys.py``: the key space, ``hil/<run_id>/{sensors,command,hello,status,bridge}``.
- ``session.py``: zenoh sessions, loopback only, multicast and gossip scouting off; the
  multi-host set-up (router, TLS).
- ``access.py``: who may join a run's link (per-run credentials, read from stdin) and what
  each side may publish on it (zenoh's access control).
- ``messages.py``: building, encoding and decoding the messages, and the schema check.
- ``measurement.py``: the controller's view of a sensors message (``StewartMeasurement``,
  ``ArmMeasurement``) and what its ``step`` returns (``Command``).
- ``codegen.py``: compiles ``wire.proto`` into ``wire_pb2.py`` at install.

Nothing here imports ``wire_pb2`` at package import, so the build can run ``codegen``
before the module exists.
"""
