"""Typed configuration: strict value kinds for pydantic models and the controllers' options.

Kept apart from :mod:`comanip.scenario` (which builds plants) and :mod:`comanip.control` (which
imports the controllers) so that both can use it and validating a file imports neither:

* :mod:`comanip.config.kinds` -- strict field kinds with ranges, the frozen :class:`Section`
  base, and the translation of pydantic errors into one-line :class:`~comanip.errors.ConfigError`
  messages;
* :mod:`comanip.config.controllers` -- one options model per controller.
"""
