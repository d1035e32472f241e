"""The MicroLabBox stand-in's I/O chains: ``signals`` (ADC, DAC, filters, velocity estimator,
noise), ``stewart`` and ``arm`` (each plant's chain, in numpy: the reference), ``compiled``
(the same chains in C, ``io_chain.c``, built by ``build``), ``settings`` (their settings and
presets) and ``chain`` (a run's chain from its settings)."""
