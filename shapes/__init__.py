"""Plane geometry of the inputs, in pure Python: what makes a polygon a polygon.

It sits below every layer (``sim`` reads world files with it, ``service.schemas`` zones, and so the typed client),
so it imports nothing of the project and nothing outside the standard library.
"""

from .polygons import SelfCrossing, self_crossing

__all__ = ["SelfCrossing", "self_crossing"]
