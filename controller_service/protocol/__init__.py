"""The wire protocol between the bridge and a controller: all a controller author needs.

- ``wire.proto``: the messages (package ``hil.v1``), who publishes what, units, versioning.
  A controller in another language implements this file and ``keys.py``, and joins with
  the run's credentials as ``access.py`` says.
- ``keys.py``: the key space, ``hil/<run_id>/{sensors,command,hello,layout,status,bridge}``.
- ``layout.py``: the run's channel layout, which the bridge announces before tick 0 so that a
  controller binds its channels by name (and the log keeps), and :class:`~.layout.Binding`.
- ``session.py``: zenoh sessions, loopback only, multicast and gossip scouting off; the
  multi-host set-up (router, TLS).
- ``access.py``: who may join a run's link (per-run credentials, read from stdin) and what
  each side may publish on it (zenoh's access control).
- ``messages.py``: building, encoding and decoding the messages, and the schema check.
- ``measurement.py``: the controller's view of a sensors message (``StewartMeasurement``,
  ``ArmMeasurement``, ``ChannelMeasurement``) and what its ``step`` returns (``Command``).
- ``codegen.py``: compiles ``wire.proto`` into ``wire_pb2.py`` at install.

Two kinds of sensors and command messages travel: any plant's channel messages
(``ChannelSensors``, ``ChannelCommand``: every channel's value in the order of the run's
layout), which a user's FMU uses, and the built-in plants' own (``StewartSensors`` /
``StewartCommand``, ``ArmSensors`` / ``ArmCommand``), which stay: their model-based
controllers read named arrays and the platform's 36-number reference (pose, legs, their rates
and accelerations) that a flat list would hide, controllers written against ``hil.v1`` in
other languages keep working, and older logs keep reading.  Both kinds are announced in the
same layout (``ChannelLayout.sensors_message``), so tools name every plant's channels alike.

Nothing here imports ``wire_pb2`` at package import, so the build can run ``codegen``
before the module exists.
"""
