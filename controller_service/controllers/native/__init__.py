"""The CT controller's tick compiled: ``ct.c`` with plant_fmu/stewart/platform.c (the FMU's
own geometry, J and inertia), built at install into ``build/`` (``build.py``) and loaded with
ctypes (``ctwork.py``)."""
