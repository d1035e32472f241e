"""The run configuration: ``schema`` (every key), ``load`` (read, override, check, the
resolved ``RunConfig``), ``toml`` (TOML literals, tables and overlay files) and ``docs``
(the key tables of the configuration reference)."""
