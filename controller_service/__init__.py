"""Controller service: controllers and the Python reference models of the two plants.

``controller_service.models`` holds the plants' physics written from SPEC sections 2 and 3
(used by controllers and by the tests that check the C FMUs); ``controller_service.trajectories``
holds the reference trajectories of SPEC 2.5.
"""
