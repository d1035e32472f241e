"""The CT controller's tick compiled: ``ct.c`` with plant_fmu/stewart/platform.c and
friction.c (the FMU's own geometry, J, inertia and Stribeck curve), built at install into
``build/`` (``build.py``) and loaded with ctypes (``ctwork.py``)."""
