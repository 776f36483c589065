"""comanip: cooperative transport of a rigid object by N nonholonomic mobile manipulators.

The centre of the package is the adaptive Virtual Decomposition Control (VDC) scheme of
Brahmi, Saad, Gauthier and Ghommam (Trans. CSME, 2013), corrected as documented in
``docs/deviations.md``; the simulated plant is an independent Pinocchio truth model.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]
