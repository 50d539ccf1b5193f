"""Tracks: a centerline of any shape, open (a taxi route) or closed (a circuit).

The centerline is given by waypoints (WGS84) and a turn radius: every corner is rounded by a
circular fillet of that radius (clipped where the legs are too short for it), sampled in chords
of at most ``max_chord_deg`` of heading change, so the path has a tangent everywhere and a
curvature (1/r on a fillet, 0 on a leg). With ``turn_radius_m = 0`` corners stay sharp and the
heading jumps there, as the drawn path does.

Frame and signs are the runway's (geometry/runway.py), measured against the local tangent:

- ``along_m``: distance along the path from its start; on a closed track in [0, length).
- ``cte_m``: signed distance to the path, > 0 LEFT of it looking along it.
- ``he_rad``: tangent heading - vehicle heading, wrapped, > 0 nose left.
- ``curvature_1pm``: > 0 where the path turns left (counter-clockwise), 1/m.

Continuity: "the nearest point of the path" jumps across a hairpin when the vehicle drifts
toward the other branch, and between the two ends of a closed lap. A :class:`TrackCursor`
follows one vehicle through its fixes in time order: each projection starts from the previous
segment and walks along the path to the nearest *local* minimum of the distance, so it stays on
the branch it was on; only a first fix, or a local answer farther than ``reacquire_m`` (the
vehicle was moved, e.g. reset), searches the whole path. Its ``progress_m`` counts laps.

Positions go through a local ENU plane at the first waypoint (geometry/enu.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from geometry.enu import EnuFrame
from geometry.wgs84 import wrap_angle

_TWO_PI = 2.0 * math.pi


class GeometryError(ValueError):
    """A track that cannot be built (too few points, a zero-length path)."""


def _heading(de: float, dn: float) -> float:
    """Heading of the direction (de, dn), clockwise from north, in [0, 2 pi)."""
    return math.atan2(de, dn) % _TWO_PI


def _dedupe(pts: list[tuple[float, float]], closed: bool, tol: float = 1e-6):
    out: list[tuple[float, float]] = []
    for p in pts:
        if not out or math.hypot(p[0] - out[-1][0], p[1] - out[-1][1]) > tol:
            out.append(p)
    if (
        closed
        and len(out) > 1
        and math.hypot(out[0][0] - out[-1][0], out[0][1] - out[-1][1]) <= tol
    ):
        out.pop()
    return out


def _segments(
    pts: list[tuple[float, float]], closed: bool, radius: float, max_chord_rad: float
) -> list[tuple[float, float, float, float, float, float]]:
    """Rounded path as chords (e0, n0, e1, n1, heading at start, heading at end)."""
    m = len(pts)
    legs = m if closed else m - 1
    leg_len = []
    leg_hdg = []
    for i in range(legs):
        a, b = pts[i], pts[(i + 1) % m]
        leg_len.append(math.hypot(b[0] - a[0], b[1] - a[1]))
        leg_hdg.append(_heading(b[0] - a[0], b[1] - a[1]))
    # Fillet at every corner: corner i joins leg i-1 and leg i (closed: every vertex).
    corners = range(m) if closed else range(1, m - 1)
    fillet: dict[int, tuple[float, float]] = {}  # corner -> (tangent length T, turn dh)
    for i in corners:
        dh = math.remainder(leg_hdg[i] - leg_hdg[i - 1], _TWO_PI)  # > 0: right turn
        if abs(dh) < 1e-9 or radius <= 0.0:
            continue
        if abs(dh) > math.radians(179.0):
            raise GeometryError(
                f"track reverses direction at waypoint {i} (turn {math.degrees(dh):.1f} deg): "
                "add waypoints around the hairpin"
            )
        t = radius * math.tan(abs(dh) / 2.0)
        t = min(t, leg_len[i - 1] / 2.0, leg_len[i] / 2.0)
        fillet[i] = (t, dh)

    def unit(i):
        h = leg_hdg[i]
        return math.sin(h), math.cos(h)

    segs: list[tuple[float, float, float, float, float, float]] = []

    def corner_arc(i: int) -> None:
        t, dh = fillet[i]
        ue, un = unit(i - 1)
        ve, vn = unit(i)
        p = pts[i]
        a = (p[0] - t * ue, p[1] - t * un)
        r = t / math.tan(abs(dh) / 2.0)
        # Centre: to the right of the incoming leg for a right turn, to the left otherwise.
        side = 1.0 if dh > 0 else -1.0
        ce, cn = a[0] + side * r * un, a[1] - side * r * ue
        n_chords = max(1, math.ceil(abs(dh) / max_chord_rad))
        h0 = leg_hdg[i - 1]
        prev = a
        prev_h = h0
        for j in range(1, n_chords + 1):
            f = j / n_chords
            h = h0 + f * dh
            # The point on the circle whose tangent has heading h.
            pt = (ce - side * r * math.cos(h), cn + side * r * math.sin(h))
            if j == n_chords:
                pt = (p[0] + t * ve, p[1] + t * vn)  # exactly the tangent point
            segs.append((prev[0], prev[1], pt[0], pt[1], prev_h % _TWO_PI, h % _TWO_PI))
            prev, prev_h = pt, h

    for i in range(legs):
        a, b = pts[i], pts[(i + 1) % m]
        ue, un = unit(i)
        t0 = fillet[i][0] if i in fillet else 0.0
        j = (i + 1) % m
        t1 = fillet[j][0] if j in fillet else 0.0
        s = (a[0] + t0 * ue, a[1] + t0 * un)
        e = (b[0] - t1 * ue, b[1] - t1 * un)
        if math.hypot(e[0] - s[0], e[1] - s[1]) > 1e-9:
            segs.append((s[0], s[1], e[0], e[1], leg_hdg[i], leg_hdg[i]))
        if j in fillet and (closed or j < m - 1):
            corner_arc(j)
    return segs


class Track:
    """A centerline polyline with rounded corners (module docstring). Immutable.

    ``waypoints``: ((lat_deg, lon_deg), ...); a closed track's last waypoint may repeat the
    first. ``width_m``: the paved width (edges at +-width/2 of the centerline).
    """

    def __init__(
        self,
        name: str,
        waypoints: Sequence[tuple[float, float]],
        width_m: float,
        closed: bool = False,
        turn_radius_m: float = 0.0,
        elevation_m: float = 0.0,
        max_chord_deg: float = 1.0,
        reacquire_m: float | None = None,
    ) -> None:
        wps = [(float(a), float(b)) for a, b in waypoints]
        if len(wps) < 2:
            raise GeometryError(f"track {name!r}: expected at least 2 waypoints, found {len(wps)}")
        if not (width_m > 0 and math.isfinite(width_m)):
            raise GeometryError(f"track {name!r}: width_m {width_m}: expected > 0")
        if not (turn_radius_m >= 0 and math.isfinite(turn_radius_m)):
            raise GeometryError(f"track {name!r}: turn_radius_m {turn_radius_m}: expected >= 0")
        self.name = name
        self.max_chord_deg = float(max_chord_deg)
        self.width_m = float(width_m)
        self.closed = bool(closed)
        self.turn_radius_m = float(turn_radius_m)
        self.elevation_m = float(elevation_m)
        self.frame = EnuFrame(wps[0][0], wps[0][1], elevation_m)
        e, n = self.frame.to_enu(np.array([w[0] for w in wps]), np.array([w[1] for w in wps]))
        pts = _dedupe(list(zip(map(float, e), map(float, n), strict=True)), self.closed)
        if self.closed and len(pts) < 3:
            raise GeometryError(f"track {name!r}: a closed track needs 3 distinct waypoints")
        if len(pts) < 2:
            raise GeometryError(f"track {name!r}: its waypoints coincide")
        self.waypoints = tuple(wps)
        segs = _segments(pts, self.closed, self.turn_radius_m, math.radians(max_chord_deg))
        arr = np.array(segs, dtype=np.float64)
        self._p0e, self._p0n = arr[:, 0].copy(), arr[:, 1].copy()
        de, dn = arr[:, 2] - arr[:, 0], arr[:, 3] - arr[:, 1]
        self._len = np.hypot(de, dn)
        self._te, self._tn = de / self._len, dn / self._len
        self._h0 = arr[:, 4].copy()
        self._dh = np.remainder(arr[:, 5] - arr[:, 4] + math.pi, _TWO_PI) - math.pi
        self._s0 = np.r_[0.0, np.cumsum(self._len)[:-1]]
        self.length_m = float(np.sum(self._len))
        self.n_segments = len(segs)
        # Plain-float copies for the per-fix path (numpy scalar arithmetic is ~10x slower).
        self._l_p0e = self._p0e.tolist()
        self._l_p0n = self._p0n.tolist()
        self._l_te = self._te.tolist()
        self._l_tn = self._tn.tolist()
        self._l_len = self._len.tolist()
        self._l_s0 = self._s0.tolist()
        self._l_h0 = self._h0.tolist()
        self._l_dh = self._dh.tolist()
        self.reacquire_m = float(reacquire_m) if reacquire_m is not None else 2.0 * self.width_m

    def _key(self) -> tuple:
        return (
            self.name,
            self.waypoints,
            self.width_m,
            self.closed,
            self.turn_radius_m,
            self.elevation_m,
            self.max_chord_deg,
            self.reacquire_m,
        )

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Track) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        kind = "closed" if self.closed else "open"
        return (
            f"Track({self.name!r}, {kind}, {len(self.waypoints)} waypoints, "
            f"{self.length_m:.1f} m, width {self.width_m} m, turn radius {self.turn_radius_m} m)"
        )

    # -- the common centerline interface (Runway has the same) -----------------------------
    @property
    def reference_lat_lon(self) -> tuple[float, float]:
        """Where the sun is computed for the tracker (the first waypoint)."""
        return self.frame.lat0_deg, self.frame.lon0_deg

    def cursor(self) -> TrackCursor:
        """A projector for one vehicle's fixes in time order (module docstring)."""
        return TrackCursor(self)

    def to_path(self, lat_deg, lon_deg):
        """WGS84 positions, taken as ONE vehicle's fixes in time order -> (along_m, cte_m),
        arrays. Continuous along the path as :class:`TrackCursor` is."""
        lat = np.atleast_1d(np.asarray(lat_deg, dtype=float))
        lon = np.atleast_1d(np.asarray(lon_deg, dtype=float))
        e, n = self.frame.to_enu(lat, lon)
        k = np.full(1, -1, dtype=np.int64)
        along = np.empty(len(e))
        cte = np.empty(len(e))
        for i in range(len(e)):
            if not (math.isfinite(e[i]) and math.isfinite(n[i])):
                along[i] = cte[i] = math.nan
                continue
            k, a, c = self.project_enu(e[i : i + 1], n[i : i + 1], k)
            along[i], cte[i] = a[0], c[0]
        return along, cte

    def from_path(self, along_m, cte_m):
        """(along_m, cte_m) -> WGS84 (lat_deg, lon_deg): the inverse of the projection."""
        e, n = self.enu_at(along_m, cte_m)
        return self.frame.from_enu(e, n)

    def heading_at(self, along_m):
        """Tangent heading (clockwise from north, rad, [0, 2 pi)) at ``along_m``."""
        k, u = self._locate(along_m)
        frac = np.clip(u / self._len[k], 0.0, 1.0)
        return np.remainder(self._h0[k] + self._dh[k] * frac, _TWO_PI)

    def curvature_at(self, along_m):
        """Curvature (1/m, > 0 turning left) at ``along_m``."""
        k, _ = self._locate(along_m)
        return -self._dh[k] / self._len[k]

    def heading_error(self, heading_rad, along_m):
        """Vehicle true heading -> he_rad against the tangent at ``along_m`` (> 0 nose left)."""
        return wrap_angle(self.heading_at(along_m) - np.asarray(heading_rad))

    def heading_from_error(self, he_rad, along_m):
        """Inverse of :meth:`heading_error`: true heading in [0, 2 pi)."""
        return np.remainder(self.heading_at(along_m) - np.asarray(he_rad), _TWO_PI)

    # -- ENU-level helpers (the simulator steps vehicles in the ENU plane) -------------------
    def enu_at(self, along_m, cte_m):
        """(along_m, cte_m) -> (east_m, north_m) in :attr:`frame`."""
        k, u = self._locate(along_m)
        cte = np.asarray(cte_m, dtype=float)
        e = self._p0e[k] + u * self._te[k] - cte * self._tn[k]
        n = self._p0n[k] + u * self._tn[k] + cte * self._te[k]
        return e, n

    def _locate(self, along_m):
        """(segment index, distance into it) of ``along_m`` (wrapped on a closed track)."""
        s = np.asarray(along_m, dtype=float)
        if self.closed:
            s = np.remainder(s, self.length_m)
        k = np.clip(np.searchsorted(self._s0, s, side="right") - 1, 0, self.n_segments - 1)
        u = s - self._s0[k]
        if self.closed:
            u = np.minimum(u, self._len[k])
        return k, u

    def _dist2(self, k, e, n):
        """Squared distance from (e, n) to segment k, its signed perpendicular distance and its
        clamped distance along it (arrays). An open track's end segments extend to infinity."""
        dx, dy = e - self._p0e[k], n - self._p0n[k]
        u = dx * self._te[k] + dy * self._tn[k]
        perp = -self._tn[k] * dx + self._te[k] * dy
        lo = np.zeros_like(u)
        hi = self._len[k].copy()
        if not self.closed:
            lo = np.where(k == 0, -np.inf, lo)
            hi = np.where(k == self.n_segments - 1, np.inf, hi)
        uc = np.clip(u, lo, hi)
        return (u - uc) ** 2 + perp**2, perp, uc

    def nearest_segment(self, e, n):
        """Index of the globally nearest segment to each point (arrays, shape (P,))."""
        e = np.atleast_1d(np.asarray(e, dtype=float))
        n = np.atleast_1d(np.asarray(n, dtype=float))
        out = np.empty(len(e), dtype=np.int64)
        ks = np.arange(self.n_segments)
        step = max(1, 200_000 // self.n_segments)
        for i in range(0, len(e), step):
            ee, nn = e[i : i + step, None], n[i : i + step, None]
            d2, _, _ = self._dist2(ks[None, :], ee, nn)
            out[i : i + step] = np.argmin(d2, axis=1)
        return out

    def project_enu(self, e, n, k, tangent: bool = False):
        """Continuous projection of many vehicles at once (arrays of shape (P,)).

        ``k``: each vehicle's segment at its previous projection, -1 for none. Returns
        ``(k_new, along_m, cte_m)``, with ``tangent`` also the tangent heading (rad) and the
        curvature (1/m) there. Each vehicle walks from ``k`` to the nearest local minimum of
        its distance to the path (the same rule as :class:`TrackCursor`).
        """
        e = np.asarray(e, dtype=float)
        n = np.asarray(n, dtype=float)
        k = np.array(k, dtype=np.int64, copy=True)
        fresh = k < 0
        if np.any(fresh):
            k[fresh] = self.nearest_segment(e[fresh], n[fresh])
        nseg = self.n_segments
        d2, _, _ = self._dist2(k, e, n)
        for direction in (1, -1):
            active = np.ones(len(k), dtype=bool)
            for _ in range(nseg):
                nxt = k + direction
                if self.closed:
                    nxt %= nseg
                else:
                    active &= (nxt >= 0) & (nxt < nseg)
                    nxt = np.clip(nxt, 0, nseg - 1)
                dn2, _, _ = self._dist2(nxt, e, n)
                better = active & (dn2 < d2)
                if not np.any(better):
                    break
                k = np.where(better, nxt, k)
                d2 = np.where(better, dn2, d2)
                active = better
        far = d2 > self.reacquire_m**2
        if np.any(far):
            kg = self.nearest_segment(e[far], n[far])
            dg, _, _ = self._dist2(kg, e[far], n[far])
            kf = k[far]
            k[far] = np.where(dg < d2[far], kg, kf)
            d2 = self._dist2(k, e, n)[0]
        _, perp, uc = self._dist2(k, e, n)
        dist = np.sqrt(d2)
        cte = np.where(np.abs(perp) >= dist, perp, np.copysign(dist, perp))
        along = self._s0[k] + uc
        if self.closed:
            along = np.remainder(along, self.length_m)
        if not tangent:
            return k, along, cte
        frac = np.clip(uc / self._len[k], 0.0, 1.0)
        heading = np.remainder(self._h0[k] + self._dh[k] * frac, _TWO_PI)
        return k, along, cte, heading, -self._dh[k] / self._len[k]


class TrackCursor:
    """Projects one vehicle's fixes, in time order, continuously along a :class:`Track`.

    After :meth:`project`: ``heading_rad`` (tangent), ``sin_h``/``cos_h`` of it,
    ``curvature_1pm`` and ``progress_m`` (along the path, laps counted, so it does not jump at
    the end of a closed lap). Plain floats throughout: this runs per position fix.
    """

    __slots__ = ("track", "k", "heading_rad", "sin_h", "cos_h", "curvature_1pm", "progress_m")

    def __init__(self, track: Track) -> None:
        self.track = track
        self.k = -1
        self.heading_rad = math.nan
        self.sin_h = math.nan
        self.cos_h = math.nan
        self.curvature_1pm = math.nan
        self.progress_m = math.nan

    def reset(self) -> None:
        """Forget the vehicle's position (the next fix searches the whole path)."""
        self.k = -1
        self.progress_m = math.nan

    def project(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """WGS84 -> (along_m, cte_m) on the vehicle's branch of the path."""
        tr = self.track
        e, n = tr.frame.to_enu_scalar(lat_deg, lon_deg)
        if not (math.isfinite(e) and math.isfinite(n)):
            return math.nan, math.nan
        p0e, p0n, te, tn, ln = tr._l_p0e, tr._l_p0n, tr._l_te, tr._l_tn, tr._l_len
        nseg = tr.n_segments
        closed = tr.closed
        last = nseg - 1

        def dist2(j: int) -> float:
            dx = e - p0e[j]
            dy = n - p0n[j]
            u = dx * te[j] + dy * tn[j]
            perp = -tn[j] * dx + te[j] * dy
            if u < 0.0:
                if not closed and j == 0:
                    return perp * perp
                return u * u + perp * perp
            if u > ln[j]:
                if not closed and j == last:
                    return perp * perp
                v = u - ln[j]
                return v * v + perp * perp
            return perp * perp

        k = self.k
        if k < 0:
            k = int(tr.nearest_segment(e, n)[0])
            d = dist2(k)
        else:
            d = dist2(k)
            moved = False
            for step in (1, -1):
                for _ in range(nseg):
                    j = k + step
                    if closed:
                        j %= nseg
                    elif j < 0 or j > last:
                        break
                    dj = dist2(j)
                    if dj >= d:
                        break
                    k, d, moved = j, dj, True
                if moved:
                    break
            if d > tr.reacquire_m * tr.reacquire_m:
                kg = int(tr.nearest_segment(e, n)[0])
                dg = dist2(kg)
                if dg < d:
                    k, d = kg, dg
        dx = e - p0e[k]
        dy = n - p0n[k]
        u = dx * te[k] + dy * tn[k]
        perp = -tn[k] * dx + te[k] * dy
        lo = -math.inf if (not closed and k == 0) else 0.0
        hi = math.inf if (not closed and k == last) else ln[k]
        uc = lo if u < lo else (hi if u > hi else u)
        dist = math.sqrt(d)
        cte = perp if abs(perp) >= dist else math.copysign(dist, perp)
        along = tr._l_s0[k] + uc
        frac = 0.0 if uc <= 0.0 else (1.0 if uc >= ln[k] else uc / ln[k])
        h = (tr._l_h0[k] + tr._l_dh[k] * frac) % _TWO_PI
        self.heading_rad = h
        self.sin_h = math.sin(h)
        self.cos_h = math.cos(h)
        self.curvature_1pm = -tr._l_dh[k] / ln[k]
        if closed:
            length = tr.length_m
            along %= length
            prev = self.progress_m
            if prev != prev:  # NaN: first fix
                self.progress_m = along
            else:
                step = math.remainder(along - prev % length, length)
                self.progress_m = prev + step
        else:
            self.progress_m = along
        self.k = k
        return along, cte

    def heading_error(self, heading_rad: float) -> float:
        """he_rad of a true heading against the tangent at the last projection (NaN before
        the first)."""
        return (self.heading_rad - heading_rad + math.pi) % _TWO_PI - math.pi
