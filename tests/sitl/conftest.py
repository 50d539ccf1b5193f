"""Fixtures of the SITL tests: real ArduPilot (ardurover / arduplane), the companion as a user
runs it, and our ground station + learned component on serial0 (sim/sitl_session.py).

Reusable by other SITL tests (interface in sim/sitl_session.py and /work/notes/h11.md):

- ``sitl_speedup``: simulated seconds per wall second (``$COMPANION_SITL_SPEEDUP``, default 5:
  SITL needs ~2 % of a core per unit of speed-up, and its clock is synthetic, so a loaded
  machine slows it down instead of breaking it);
- ``rover_session`` / ``plane_session``: one SITL instance per test module (module scope: the
  EKF start-up, ~40 simulated s, is paid once), EKF using GPS, a free instance number;
- ``sitl_session_factory(vehicle)`` (function scope) and ``sitl_session_factory_module``: a
  fresh instance for tests that disturb it (reboot, freeze).

Skipped, with the reason, only when the binaries are absent (``sim.sitl.find_sitl_dir``:
``$COMPANION_SITL_DIR``, ``<repo>/../shared/sitl``, ``/work/shared/sitl``). Tests marked
``sitl_long`` run only when asked for by name (``pytest -m sitl_long tests/sitl``).
"""

from __future__ import annotations

import os

import pytest

from sim.sitl import sitl_missing_reason

_MISSING = sitl_missing_reason()


def pytest_collection_modifyitems(config, items):
    wanted = "sitl_long" in (config.option.markexpr or "")
    for item in items:
        if _MISSING is not None and item.get_closest_marker("sitl") is not None:
            item.add_marker(pytest.mark.skip(reason=_MISSING))
        elif item.get_closest_marker("sitl_long") is not None and not wanted:
            item.add_marker(
                pytest.mark.skip(reason="long SITL set: pytest -m sitl_long tests/sitl")
            )


@pytest.fixture(scope="session")
def sitl_speedup() -> float:
    return float(os.environ.get("COMPANION_SITL_SPEEDUP", "5"))


def _session(vehicle: str, speedup: float):
    from sim.sitl_session import SitlSession

    return SitlSession(vehicle, speedup=speedup).start()


@pytest.fixture(scope="module")
def rover_session(sitl_speedup):
    s = _session("rover", sitl_speedup)
    yield s
    s.close()


@pytest.fixture(scope="module")
def plane_session(sitl_speedup):
    s = _session("plane", sitl_speedup)
    yield s
    s.close()


def _factory(speedup):
    made = []

    def make(vehicle: str):
        s = _session(vehicle, speedup)
        made.append(s)
        return s

    return make, made


@pytest.fixture
def sitl_session_factory(sitl_speedup):
    make, made = _factory(sitl_speedup)
    yield make
    for s in made:
        s.close()


@pytest.fixture(scope="module")
def sitl_session_factory_module(sitl_speedup):
    """The same, module scope: instances for a module's fixtures, closed after its tests."""
    make, made = _factory(sitl_speedup)
    yield make
    for s in made:
        s.close()
