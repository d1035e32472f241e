"""Experiments that run the rig and fit or design from the result: ``identify_arm``,
``identify_stewart`` (identification through real runs) and ``design_arm`` (the LMI designs
of ``hil design arm``)."""
