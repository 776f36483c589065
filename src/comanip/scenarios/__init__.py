"""Built-in scenario files (package data): ``comanip list`` shows them, ``comanip run NAME``
runs one. Each is a TOML file in the format of ``docs/scenario_format.md``."""
