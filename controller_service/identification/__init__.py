"""Identification of the plants' model parameters from measured run data
(docs/models/stewart-identification.md, docs/models/arm.md#identification)."""
