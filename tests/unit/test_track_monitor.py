"""The monitor on tracks: fusion and the episode tracker follow a curved, closed path
(continuous cte/he through a hairpin and across the lap's end), and the config's `track:`
section loads files and round-trips."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from companion.config import (
    FusionConfig,
    ScenarioConfig,
    TrackerConfig,
    config_from_dict,
    load_config,
    to_dict,
)
from companion.errors import ConfigError
from companion.fusion import Fusion, HeadingSource
from companion.tracker import EpisodeTracker, TrackerEvent
from geometry import Track
from geometry.enu import EnuFrame

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
FRAME = EnuFrame(47.25, -119.30, 0.0)
# A circuit with a 12 m-radius hairpin (tests/unit/test_geometry_track.py's shape).
PTS = [(0, 0), (300, 0), (300, 24), (60, 24), (60, 120), (-40, 120), (-40, 0)]


def _track():
    lat, lon = FRAME.from_enu(
        np.array([p[0] for p in PTS], float), np.array([p[1] for p in PTS], float)
    )
    return Track("circuit", list(zip(lat.tolist(), lon.tolist(), strict=True)), 10.0, True, 12.0)


def _drive(track, laps=1.3, speed=8.0, offset=1.5, hz=10.0):
    """(t_s, lat, lon, vn, ve, heading) of a car on a constant offset, heading along the path."""
    s = np.arange(0.0, laps * track.length_m, speed / hz)
    lat, lon = track.from_path(s, np.full_like(s, offset))
    h = track.heading_at(s)
    return s / speed, lat, lon, speed * np.cos(h), speed * np.sin(h), h


def test_fusion_on_a_circuit_keeps_cte_and_he_through_the_hairpin_and_the_lap_end():
    track = _track()
    f = Fusion(track, FusionConfig())
    tr = EpisodeTracker(track, TrackerConfig(), ScenarioConfig())
    events = []
    cte, he = [], []
    for t, la, lo, vn, ve, h in zip(*_drive(track), strict=True):
        t_ns = int(t * 1e9)
        f.on_position(t_ns, float(la), float(lo), float(vn), float(ve))
        f.on_heading(t_ns, float(h), HeadingSource.ATTITUDE)
        st = f.state_at(t_ns)
        ev = tr.update(st)
        if ev is not TrackerEvent.NONE:
            events.append((t, ev))
        if t > 2.0:
            cte.append(st.cte_m)
            he.append(math.degrees(st.he_rad))
    # One run, started at the beginning, never ended at the hairpin or the lap's end.
    assert [e for _, e in events] == [TrackerEvent.STARTED]
    # The filter's lag on the 12 m hairpin (0.67 rad/s at 8 m/s) stays below 0.3 m and 3 deg.
    assert np.max(np.abs(np.array(cte) - 1.5)) < 0.3
    assert np.max(np.abs(he)) < 3.0


def test_tracker_ends_a_circuit_run_only_when_the_car_leaves_the_track():
    track = _track()
    tr = EpisodeTracker(track, TrackerConfig(), ScenarioConfig())
    from companion.decisions import FusedState

    def st(t, along, cte):
        return FusedState(int(t * 1e9), True, along, cte, 0.0, 0.0, 0.0, 8.0, 0.01, 1e-4)

    assert tr.update(st(0.0, track.length_m - 1.0, 0.0)) is TrackerEvent.STARTED
    assert tr.update(st(1.0, 0.5, 0.0)) is TrackerEvent.NONE  # lap wrap: no end
    assert tr.update(st(2.0, 9.0, 4.9 + 5.0 + 0.2)) is TrackerEvent.ENDED


def test_config_track_section_loads_a_geojson_and_round_trips(tmp_path):
    cfg = load_config(CONFIGS / "ads.yaml")
    assert isinstance(cfg.runway, Track) and cfg.runway.closed
    again = config_from_dict(to_dict(cfg))
    assert again.runway == cfg.runway


@pytest.mark.parametrize(
    "track, match",
    [
        ({"waypoints": [[47.0, 8.0], [47.1, 8.0]]}, "width_m is required"),
        ({"waypoints": "x", "width_m": 5}, "expected a list of"),
        ({"file": "missing.geojson"}, "not found"),
        ({"file": "a.geojson", "speed": 3}, "unknown key"),
    ],
)
def test_bad_track_config_names_the_key(track, match):
    with pytest.raises(ConfigError, match=match):
        config_from_dict({"track": track})


def test_runway_and_track_together_are_refused():
    with pytest.raises(ConfigError, match="OR 'track'"):
        config_from_dict({"runway": "runway_kmwh.yaml", "track": {"waypoints": []}}, CONFIGS)
