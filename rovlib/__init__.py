"""rovlib: stereo vision for vision-based control of inspection-class ROVs.

A reproduction and extension of S. Hożyń and B. Żak, "Stereo Vision System for Vision-Based Control
of Inspection-Class ROVs", Remote Sensing 13(24), 5075, 2021, https://doi.org/10.3390/rs13245075.
Subpackages by pipeline stage, one concept a module; docs/architecture.md is the map.
"""

from rovlib.core.errors import RovlibError

__version__ = "0.1.0"
__all__ = ["RovlibError", "__version__"]
