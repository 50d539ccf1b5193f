"""What the monitor, the simulator and replay need from a path: a :class:`Runway` or a
:class:`~geometry.track.Track` (one interface, so the pipeline does not care which)."""

from __future__ import annotations

from typing import Protocol


class Cursor(Protocol):
    """Projects one vehicle's fixes, in time order, onto the path (per fix: plain floats).

    After :meth:`project`: ``heading_rad`` (the local tangent, clockwise from north),
    ``sin_h``/``cos_h`` of it, ``curvature_1pm`` (> 0 turning left) and ``progress_m``.
    """

    heading_rad: float
    sin_h: float
    cos_h: float
    curvature_1pm: float
    progress_m: float

    def project(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """WGS84 -> (along_m, cte_m), cte > 0 left of the path looking along it."""
        ...

    def heading_error(self, heading_rad: float) -> float:
        """True heading -> he_rad against the tangent at the last projection (> 0 nose left)."""
        ...

    def reset(self) -> None: ...


class Centerline(Protocol):
    """A path to follow: ``name``, ``width_m``, ``length_m``, ``closed``, the elevation of
    its surface, and the conversions (arrays; ``to_path`` takes one vehicle's fixes in time
    order)."""

    name: str
    width_m: float
    length_m: float
    closed: bool
    elevation_m: float

    @property
    def reference_lat_lon(self) -> tuple[float, float]: ...

    def cursor(self) -> Cursor: ...

    def to_path(self, lat_deg, lon_deg): ...

    def from_path(self, along_m, cte_m): ...

    def heading_at(self, along_m): ...

    def curvature_at(self, along_m): ...

    def heading_error(self, heading_rad, along_m=None): ...

    def heading_from_error(self, he_rad, along_m=None): ...
