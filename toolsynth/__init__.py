"""toolsynth: task-driven 3D tool synthesis with a robot-in-the-loop check.

This package holds the console script and the demo that glue the four top-level packages
(``models``, ``sim``, ``learning``, ``validate``) together.
"""

from toolsynth.version import code_version

__all__ = ["code_version"]
