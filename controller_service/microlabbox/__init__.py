"""The MicroLabBox stand-in's I/O chains: ``signals`` (ADC, DAC, filters, velocity estimator,
noise), ``stewart`` and ``arm`` (each plant's chain), ``settings`` (their settings and
presets) and ``chain`` (a run's chain from its settings)."""
