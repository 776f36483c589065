"""Built-in study files (package data): ``comanip list`` shows them, ``comanip sweep NAME`` runs
one. Each is a TOML file in the format of ``docs/robustness.md``."""
