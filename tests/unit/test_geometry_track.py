"""Tracks (geometry/track.py) against an independent computation on real-world shapes.

The reference never touches the Track code: each shape is written down analytically in a
local ENU plane (straight legs and exact circular arcs), sampled every 1 cm, and a point's
cte, he and along are taken from its nearest sample by brute force (signed by the cross
product with the analytic tangent). Discretisation of the reference: <= 5 mm in along, far
less in cte; the track's 1-degree chords on a 30 m arc are within 1.2 mm of the circle
(sagitta r (1 - cos 0.5 deg)); the tolerances below are 2 cm and 0.3 deg.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from geometry import KMWH_04, Runway
from geometry.enu import EnuFrame
from geometry.files import TrackFileError, load_track
from geometry.track import GeometryError, Track

FRAME = EnuFrame(47.25, -119.30, 360.0)


def _ll(e, n):
    lat, lon = FRAME.from_enu(np.asarray(e, float), np.asarray(n, float))
    return np.atleast_1d(lat), np.atleast_1d(lon)


def _waypoints(pts):
    lat, lon = _ll([p[0] for p in pts], [p[1] for p in pts])
    return list(zip(lat.tolist(), lon.tolist(), strict=True))


class Reference:
    """A path as analytic pieces, densely sampled: points, tangent headings, arc length."""

    def __init__(self, pieces, closed, step=0.01):
        e, n, h = [], [], []
        for piece in pieces:
            pe, pn, ph = piece(step)
            e.append(pe[:-1])
            n.append(pn[:-1])
            h.append(ph[:-1])
        if not closed:
            e.append(pe[-1:])
            n.append(pn[-1:])
            h.append(ph[-1:])
        self.e, self.n, self.h = np.concatenate(e), np.concatenate(n), np.concatenate(h)
        seg = np.hypot(np.diff(self.e), np.diff(self.n))
        self.s = np.r_[0.0, np.cumsum(seg)]
        self.length = self.s[-1] + (
            math.hypot(self.e[0] - self.e[-1], self.n[0] - self.n[-1]) if closed else 0.0
        )

    def nearest(self, e, n, only=None):
        d2 = (self.e - e) ** 2 + (self.n - n) ** 2
        if only is not None:
            d2 = np.where(only, d2, np.inf)
        i = int(np.argmin(d2))
        te, tn = math.sin(self.h[i]), math.cos(self.h[i])
        cross = te * (n - self.n[i]) - tn * (e - self.e[i])  # > 0: left of the tangent
        return self.s[i], math.copysign(math.sqrt(d2[i]), cross), self.h[i]


def line(a, b):
    def f(step):
        length = math.hypot(b[0] - a[0], b[1] - a[1])
        t = np.linspace(0.0, 1.0, max(2, int(length / step) + 1))
        h = math.atan2(b[0] - a[0], b[1] - a[1]) % (2 * math.pi)
        return a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), np.full_like(t, h)

    return f


def arc(center, r, h0, h1):
    """Arc whose tangent heading goes from h0 to h1 (h1 > h0: a right turn)."""

    def f(step):
        m = max(2, int(abs(h1 - h0) * r / step) + 1)
        h = np.linspace(h0, h1, m)
        side = 1.0 if h1 > h0 else -1.0
        return (
            center[0] - side * r * np.cos(h),
            center[1] + side * r * np.sin(h),
            np.remainder(h, 2 * math.pi),
        )

    return f


# Taxi route apron -> runway: north 200 m, right 90 deg, east 150 m, left 90 deg, north
# 150 m, right 90 deg, east 250 m; corners rounded with 30 m fillets (taxiway centerline arcs).
R = 30.0
TAXI_PTS = [(0, 0), (0, 200), (150, 200), (150, 350), (400, 350)]
H90 = math.pi / 2
TAXI_REF = Reference(
    [
        line((0, 0), (0, 200 - R)),
        arc((R, 200 - R), R, 0.0, H90),
        line((R, 200), (150 - R, 200)),
        arc((150 - R, 200 + R), R, H90, 0.0),
        line((150, 200 + R), (150, 350 - R)),
        arc((150 + R, 350 - R), R, 0.0, H90),
        line((150 + R, 350), (400, 350)),
    ],
    closed=False,
)

# A circuit with a hairpin, driven counter-clockwise from (0, 0): east along y = 0, a 180 deg
# hairpin of radius 12 m at x = 300 onto a straight 24 m above (centerlines), west to x = 60,
# then north, west and south round the infield back to the start. Corners rounded at 12 m.
RH = 12.0
CIRCUIT_PTS = [(0, 0), (300, 0), (300, 24), (60, 24), (60, 120), (-40, 120), (-40, 0)]


def _circuit_track(**kw):
    # Waypoints on the corners; the fillets make the hairpin and sweeps.
    return Track("circuit", _waypoints(CIRCUIT_PTS), 10.0, True, RH, elevation_m=360.0, **kw)


def _brute_circuit_ref(track):
    """The circuit as analytic pieces, following the same corners with radius RH fillets."""
    pts = CIRCUIT_PTS
    m = len(pts)
    pieces = []
    hd = [
        math.atan2(pts[(i + 1) % m][0] - pts[i][0], pts[(i + 1) % m][1] - pts[i][1])
        for i in range(m)
    ]
    # Tangent lengths: RH * tan(|turn| / 2) clipped to half of each adjacent leg.
    legs = [
        math.hypot(pts[(i + 1) % m][0] - pts[i][0], pts[(i + 1) % m][1] - pts[i][1])
        for i in range(m)
    ]
    t = []
    turns = []
    for i in range(m):
        dh = math.remainder(hd[i] - hd[i - 1], 2 * math.pi)
        turns.append(dh)
        t.append(min(RH * math.tan(abs(dh) / 2), legs[i - 1] / 2, legs[i] / 2))
    for i in range(m):
        a, b = pts[i], pts[(i + 1) % m]
        ue, un = math.sin(hd[i]), math.cos(hd[i])
        start = (a[0] + t[i] * ue, a[1] + t[i] * un)
        j = (i + 1) % m
        end = (b[0] - t[j] * ue, b[1] - t[j] * un)
        pieces.append(line(start, end))
        dh = turns[j]
        if abs(dh) < 1e-9:
            continue
        r = t[j] / math.tan(abs(dh) / 2)
        side = 1.0 if dh > 0 else -1.0
        center = (end[0] + side * r * un, end[1] - side * r * ue)
        pieces.append(arc(center, r, hd[i], hd[i] + dh))
    return Reference(pieces, closed=True)


def _check_against(track, ref, pts, cursor_path=None, tol_m=0.02, tol_deg=0.3):
    """Compare a cursor's answers with the reference at ``pts`` (ENU), in the given order."""
    cur = track.cursor()
    for e, n in pts:
        lat, lon = _ll(e, n)
        along, cte = cur.project(float(lat[0]), float(lon[0]))
        s_ref, cte_ref, h_ref = ref.nearest(e, n)
        assert cte == pytest.approx(cte_ref, abs=tol_m), (e, n)
        he = math.degrees(math.remainder(cur.heading_rad - h_ref, 2 * math.pi))
        assert abs(he) < tol_deg, (e, n, he)
        ds = math.remainder(along - s_ref, ref.length) if track.closed else along - s_ref
        assert abs(ds) < 0.2, (e, n, along, s_ref)


def test_taxi_route_with_90_deg_turns_matches_brute_force_cte_he_and_along():
    track = Track("taxi", _waypoints(TAXI_PTS), 23.0, turn_radius_m=R, elevation_m=360.0)
    assert track.length_m == pytest.approx(TAXI_REF.s[-1], abs=0.01)
    rng = np.random.default_rng(0)
    # A vehicle driving the route with lateral offsets up to 9 m, fixes every ~2 m.
    s = np.arange(0.0, TAXI_REF.s[-1], 2.0)
    idx = np.searchsorted(TAXI_REF.s, s)
    off = rng.uniform(-9.0, 9.0, len(s))
    h = TAXI_REF.h[idx]
    pts = list(
        zip(
            TAXI_REF.e[idx] - off * np.cos(h),
            TAXI_REF.n[idx] + off * np.sin(h),
            strict=True,
        )
    )
    _check_against(track, TAXI_REF, pts)


def test_curvature_is_one_over_radius_on_the_fillets_and_zero_on_the_legs():
    track = Track("taxi", _waypoints(TAXI_PTS), 23.0, turn_radius_m=R, elevation_m=360.0)
    leg1 = 100.0
    first_turn = 170.0 + 0.5 * H90 * R  # the middle of the first (right) fillet
    second_turn = first_turn + 0.5 * H90 * R + 90.0 + 0.5 * H90 * R  # middle of the left one
    k = track.curvature_at(np.array([leg1, first_turn, second_turn]))
    assert k[0] == 0.0
    assert k[1] == pytest.approx(-1.0 / R, rel=1e-3)  # right turn: negative
    assert k[2] == pytest.approx(1.0 / R, rel=1e-3)
    assert math.degrees(float(track.heading_at(first_turn))) == pytest.approx(45.0, abs=0.5)


def test_hairpin_cursor_stays_on_its_branch_where_the_nearest_point_jumps():
    """A car on the hairpin's lower straight (y = 0) drifts 16 m toward the upper one (y = 24):
    the nearest path point jumps to the other branch at 12 m; the cursor's cte does not."""
    track = _circuit_track()
    ref = _brute_circuit_ref(track)
    lower = ref.n < 6.0  # the reference's samples of the lower straight only
    cur = track.cursor()
    prev = None
    jumped_globally = False
    for i, y in enumerate(np.linspace(0.0, 16.0, 81)):
        e, n = 80.0 + 2.0 * i, y  # moving east along the lower straight, drifting left
        lat, lon = _ll(e, n)
        _, cte = cur.project(float(lat[0]), float(lon[0]))
        _, cte_own, _ = ref.nearest(e, n, only=lower)
        _, cte_any, _ = ref.nearest(e, n)
        assert cte == pytest.approx(cte_own, abs=0.02)
        jumped_globally |= abs(cte_any - cte_own) > 1.0
        if prev is not None:
            assert abs(cte - prev) < 0.5  # 0.2 m drift per fix
        prev = cte
    assert jumped_globally  # the shape does test the hairpin


def test_circuit_matches_brute_force_all_the_way_round():
    track = _circuit_track()
    ref = _brute_circuit_ref(track)
    assert track.length_m == pytest.approx(ref.length, abs=0.02)
    rng = np.random.default_rng(1)
    s = np.arange(0.0, ref.length, 1.5)
    idx = np.minimum(np.searchsorted(ref.s, s), len(ref.s) - 1)
    off = rng.uniform(-5.0, 5.0, len(s))  # within the 12 m hairpin's own side
    h = ref.h[idx]
    pts = list(zip(ref.e[idx] - off * np.cos(h), ref.n[idx] + off * np.sin(h), strict=True))
    _check_against(track, ref, pts)


def test_closed_lap_wraps_along_but_progress_cte_and_he_stay_continuous():
    track = _circuit_track()
    cur = track.cursor()
    # Two laps on a constant 2 m offset, fixes every 1 m of path.
    s = np.arange(0.0, 2.0 * track.length_m, 1.0)
    lat, lon = track.from_path(s, np.full_like(s, 2.0))
    along, cte, prog, hdg = [], [], [], []
    for la, lo in zip(lat, lon, strict=True):
        a, c = cur.project(float(la), float(lo))
        along.append(a)
        cte.append(c)
        prog.append(cur.progress_m)
        hdg.append(cur.heading_rad)
    along, cte, prog = np.array(along), np.array(cte), np.array(prog)
    assert np.all((along >= 0) & (along < track.length_m))
    assert np.count_nonzero(np.diff(along) < 0) == 1  # one wrap, at the end of lap 1
    assert np.all(np.abs(np.diff(prog) - 1.0) < 0.05)  # progress never jumps
    assert prog[-1] == pytest.approx(s[-1], abs=0.05)
    # On the inside of a turn an offset point is nearer the next 1-degree chord by up to
    # c (1 - cos 1 deg) = 0.3 mm at c = 2 m.
    assert np.max(np.abs(cte - 2.0)) < 1e-3
    dh = np.abs(np.remainder(np.diff(hdg) + math.pi, 2 * math.pi) - math.pi)
    assert math.degrees(np.max(dh)) < 10.0  # 1 m steps on a 12 m radius: ~4.8 deg


def test_two_point_track_equals_the_runway():
    rw = KMWH_04
    far = rw.from_runway(rw.length_m, 0.0)
    track = Track(
        "rw",
        [(rw.threshold_lat_deg, rw.threshold_lon_deg), (float(far[0]), float(far[1]))],
        rw.width_m,
        elevation_m=rw.elevation_m,
    )
    lat, lon = rw.from_runway(np.linspace(-100, 3100, 30), np.linspace(-15, 15, 30))
    a_rw, c_rw = rw.to_runway(lat, lon)
    a_tr, c_tr = track.to_path(lat, lon)
    assert np.max(np.abs(a_tr - a_rw)) < 1e-3  # beyond both ends too: the ends extend
    assert np.max(np.abs(c_tr - c_rw)) < 1e-3
    assert float(track.heading_at(500.0)) == pytest.approx(rw.heading_rad, abs=1e-6)


def test_runway_cursor_is_the_runway_scalar_path_bit_for_bit():
    rw = Runway("alpine", 47.2, 8.5, 1.1, 3000.0, 45.0, 400.0)
    cur = rw.cursor()
    lat, lon = rw.from_runway(np.linspace(0, 3000, 50), np.linspace(-30, 30, 50))
    for la, lo in zip(lat.tolist(), lon.tolist(), strict=True):
        assert cur.project(la, lo) == rw.to_runway_scalar(la, lo)
    assert cur.heading_error(0.3) == rw.heading_error_scalar(0.3)
    assert (cur.sin_h, cur.cos_h) == (math.sin(1.1), math.cos(1.1))


def test_from_path_inverts_the_projection():
    track = _circuit_track()
    s = np.linspace(0.0, track.length_m, 200, endpoint=False)
    c = np.sin(s / 17.0) * 4.0
    lat, lon = track.from_path(s, c)
    a2, c2 = track.to_path(lat, lon)
    assert np.max(np.abs(np.remainder(a2 - s + 1.0, track.length_m) - 1.0)) < 1e-3
    assert np.max(np.abs(c2 - c)) < 1e-3


def test_batch_projection_agrees_with_the_cursor():
    track = _circuit_track()
    rng = np.random.default_rng(3)
    s = rng.uniform(0, track.length_m, 64)
    c = rng.uniform(-5, 5, 64)
    e, n = track.enu_at(s, c)
    k, along, cte = track.project_enu(e, n, np.full(64, -1))
    for i in range(64):
        cur = track.cursor()
        a1, c1 = cur.project(*map(float, track.frame.from_enu(e[i], n[i])))
        assert (a1, c1) == pytest.approx((along[i], cte[i]), abs=1e-6)
    # The next step, from the previous segments: the same answers as a fresh search.
    k2, a2, c2 = track.project_enu(e + 0.3, n - 0.2, k)
    _, a3, c3 = track.project_enu(e + 0.3, n - 0.2, np.full(64, -1))
    assert np.allclose(a2, a3, atol=1e-9) and np.allclose(c2, c3, atol=1e-9)


def test_a_reversing_corner_and_too_few_points_are_refused():
    with pytest.raises(GeometryError, match="reverses"):
        Track("bad", _waypoints([(0, 0), (0, 100), (0.01, 0)]), 10.0, turn_radius_m=5.0)
    with pytest.raises(GeometryError, match="at least 2"):
        Track("bad", _waypoints([(0, 0)]), 10.0)


# -- files ------------------------------------------------------------------------------------


def test_geojson_linestring_loads_as_the_same_track(tmp_path):
    wps = _waypoints(CIRCUIT_PTS)
    coords = [[lon, lat] for lat, lon in wps] + [[wps[0][1], wps[0][0]]]
    doc = {
        "type": "FeatureCollection",
        "features": [
            {"type": "Feature", "geometry": {"type": "Point", "coordinates": [0, 0]}},
            {
                "type": "Feature",
                "properties": {
                    "name": "circuit",
                    "width_m": 10.0,
                    "turn_radius_m": RH,
                    "elevation_m": 360.0,
                },
                "geometry": {"type": "LineString", "coordinates": coords},
            },
        ],
    }
    p = tmp_path / "c.geojson"
    p.write_text(json.dumps(doc))
    tr = load_track(p)
    ref = _circuit_track()
    assert tr.closed  # the line ends where it starts
    assert tr.length_m == pytest.approx(ref.length_m, abs=1e-6)
    assert tr.name == "circuit"


def test_qgc_wpl_file_loads_waypoints_skipping_home_and_do_jump_closes_it(tmp_path):
    wps = _waypoints(CIRCUIT_PTS)
    lines = ["QGC WPL 110", "0\t1\t0\t16\t0\t0\t0\t0\t47.0\t-119.0\t360.0\t1"]
    for i, (lat, lon) in enumerate(wps, start=1):
        lines.append(f"{i}\t0\t3\t16\t0\t0\t0\t0\t{lat:.10f}\t{lon:.10f}\t0.0\t1")
    lines.append(f"{len(wps) + 1}\t0\t0\t177\t1\t-1\t0\t0\t0\t0\t0\t1")
    p = tmp_path / "c.waypoints"
    p.write_text("\n".join(lines) + "\n")
    tr = load_track(p, width_m=10.0, turn_radius_m=RH, elevation_m=360.0)
    assert tr.closed and len(tr.waypoints) == len(wps)
    assert tr.length_m == pytest.approx(_circuit_track().length_m, abs=1e-3)
    open_route = tmp_path / "o.waypoints"
    open_route.write_text("\n".join(lines[:-1]) + "\n")
    assert not load_track(open_route, width_m=10.0).closed


@pytest.mark.parametrize(
    "content, match",
    [
        ("QGC WPL 110\n1\t0\t3\t16\t0\t0\n", "expected 12 fields"),
        ("QGC WPL 120\n", "expected header"),
        ('{"type": "Point", "coordinates": [1, 2]}', "expected a GeoJSON LineString"),
        ('{"type": "LineString", "coordinates": [[1, 95], [1, 2]]}', "not a WGS84"),
        ('{"type": "LineString", "coordinates": [[1, 2], [1, 3]]}', "no width_m"),
        ("not json", "neither GeoJSON nor a QGC WPL"),
    ],
)
def test_bad_track_files_name_the_problem(tmp_path, content, match):
    p = tmp_path / "t.geojson"
    p.write_text(content)
    with pytest.raises(TrackFileError, match=match):
        load_track(p)


def test_the_shipped_circuit_file_is_the_built_in_circuit():
    from pathlib import Path

    from geometry import LAKE_CIRCUIT

    path = Path(__file__).resolve().parents[2] / "configs" / "tracks" / "lake_circuit.geojson"
    assert load_track(path) == LAKE_CIRCUIT
