"""suction_gym: a simulated suction cup tilts a block about its edge on a table."""

from __future__ import annotations

__version__ = "0.1.0"
