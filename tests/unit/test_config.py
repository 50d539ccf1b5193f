"""Monitor config: YAML -> typed objects; every error names key, value and expectation."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from companion.config import (
    AutopilotProfile,
    ControlMode,
    StopAction,
    config_from_dict,
    default_config,
    load_config,
    load_runway,
    to_dict,
    to_yaml,
)
from companion.decisions import Requirement
from companion.errors import ConfigError
from companion.scenario import CloudCover, PeriodOfDay
from geometry import KMWH_04

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_shipped_monitor_yaml_loads_with_the_paper_defaults():
    cfg = load_config(CONFIGS / "monitor.yaml")
    assert cfg.runway.name == "KMWH 04"
    assert cfg.runway.heading_rad == pytest.approx(math.radians(53.7))
    assert cfg.runway.length_m == 2982.0 and cfg.runway.width_m == 20.0
    assert cfg.cte.threshold == 5.0 and cfg.he.threshold == 5.0
    assert (cfg.cte.model, cfg.he.model) == ("default:cte", "default:he")
    assert cfg.policy.quantile == 0.995
    assert cfg.action.profile is AutopilotProfile.ARDUPILOT_PLANE
    assert cfg.action.action is StopAction.MANUAL
    assert cfg.mavlink.component_id == 191
    assert cfg.mavlink.estimator.cte_name == "ACT_CTE"


def test_shipped_yaml_equals_the_built_in_defaults():
    loaded = to_dict(load_config(CONFIGS / "monitor.yaml"))
    assert loaded == to_dict(default_config())


def test_runway_yaml_matches_geometry_constant():
    rw = load_runway(CONFIGS / "runway_kmwh.yaml")
    assert rw.threshold_lat_deg == KMWH_04.threshold_lat_deg
    assert rw.heading_rad == pytest.approx(KMWH_04.heading_rad)
    assert rw.length_m == KMWH_04.length_m


def test_runway_from_far_end_gives_heading_and_length():
    lat, lon = KMWH_04.from_runway(2982.0, 0.0)
    cfg = config_from_dict(
        {
            "runway": {
                "threshold": {
                    "lat_deg": KMWH_04.threshold_lat_deg,
                    "lon_deg": KMWH_04.threshold_lon_deg,
                },
                "far_end": {"lat_deg": float(lat), "lon_deg": float(lon)},
                "width_m": 20.0,
                "elevation_m": 360.0,
            }
        }
    )
    assert math.degrees(cfg.runway.heading_rad) == pytest.approx(53.7, abs=1e-4)
    assert cfg.runway.length_m == pytest.approx(2982.0, abs=0.01)


def test_effective_config_round_trips_through_yaml():
    cfg = load_config(CONFIGS / "monitor.yaml")
    again = config_from_dict(yaml.safe_load(to_yaml(cfg)))
    assert to_dict(again) == to_dict(cfg)


def _err(data: dict) -> str:
    with pytest.raises(ConfigError) as exc:
        config_from_dict(data)
    return str(exc.value)


@pytest.mark.parametrize(
    ("data", "key", "value", "expected"),
    [
        ({"policy": {"quantile": 1.5}}, "policy.quantile", "1.5", "<= 1.0"),
        ({"policy": {"quantile": 0.975}}, None, None, None),
        ({"policy": {"quantile": 0.99}}, "policy.quantile", "0.99", "quantile levels [0.005,"),
        (
            {"requirements": {"he": {"policy": {"quantile": 0.9}}}},
            "requirements.he.policy.quantile",
            "0.9",
            "0.975, 0.995]",
        ),
        ({"policy": {"intervene_quantile": 0.9}}, "policy.intervene_quantile", "0.9", "levels"),
        ({"policy": {"debounce_cycles": 0}}, "policy.debounce_cycles", "0", "[1, 10000]"),
        ({"policy": {"cooldown_s": "ten"}}, "policy.cooldown_s", "'ten'", "finite number"),
        (
            {"requirements": {"cte": {"threshold_m": -1}}},
            "requirements.cte.threshold_m",
            "-1",
            "> 0.0",
        ),
        ({"mavlink": {"component_id": 1}}, "mavlink.component_id", "1", "191, 192, 193, 194"),
        (
            {"action": {"profile": "ardupilot-plane", "action": "hold"}},
            "action.action",
            "'hold'",
            "manual",
        ),
        ({"action": {"profile": "apm"}}, "action.profile", "'apm'", "ardupilot-rover"),
        ({"control": {"mode": "sometimes"}}, "control.mode", "'sometimes'", "fixed-rate"),
        ({"control": {"rate_hz": 0}}, "control.rate_hz", "0", ">= 0.1"),
        ({"scenario": {"cloud": "grey"}}, "scenario.cloud", "'grey'", "moderate"),
        (
            {
                "runway": {
                    "threshold": {"lat_deg": 95, "lon_deg": 0},
                    "heading_deg": 10,
                    "length_m": 100,
                    "width_m": 20,
                }
            },
            "runway.threshold.lat_deg",
            "95",
            "<= 90.0",
        ),
        (
            {"runway": {"threshold": {"lat_deg": 1, "lon_deg": 0}, "width_m": 20}},
            "runway",
            "far_end",
            "heading_deg",
        ),
        (
            {"requirements": {"he": {"model": "nope.pt"}}},
            "requirements.he.model",
            "'nope.pt'",
            "existing model file",
        ),
        (
            {"mavlink": {"estimator": {"cte_name": "WAY_TOO_LONG_NAME"}}},
            "mavlink.estimator",
            "WAY_TOO_LONG_NAME",
            "10",
        ),
        (
            {"requirements": {"he": {"action": "stop"}}},
            "requirements.he.action",
            "'stop'",
            "'warn'",
        ),
        (
            {"policy": {"intervene_quantile": 0.6}},
            "policy.intervene_quantile",
            "0.6",
            "0.975",
        ),
        (
            {"tracker": {"stop_speed_mps": 2.0}},
            "tracker.stop_speed_mps",
            "2.0",
            "< start_speed_mps",
        ),
    ],
)
def test_bad_value_error_names_key_value_and_expectation(data, key, value, expected):
    if key is None:  # a valid variant, to show the table is not vacuous
        assert config_from_dict(data).policy.quantile == 0.975
        return
    msg = _err(data)
    assert key in msg and value in msg and expected in msg, msg


def test_unknown_key_is_rejected_not_ignored():
    msg = _err({"policy": {"debounce": 3}})
    assert "policy.debounce" in msg and "unknown key" in msg and "debounce_cycles" in msg
    assert "unknown key" in _err({"polcy": {}})


def test_both_runway_forms_at_once_is_an_error():
    msg = _err(
        {
            "runway": {
                "threshold": {"lat_deg": 1, "lon_deg": 1},
                "far_end": {"lat_deg": 1.01, "lon_deg": 1},
                "heading_deg": 0,
                "length_m": 1000,
                "width_m": 20,
            }
        }
    )
    assert "far_end OR heading_deg+length_m" in msg


def test_disabling_both_requirements_is_an_error():
    msg = _err({"requirements": {"cte": {"enabled": False}, "he": {"enabled": False}}})
    assert "at least one enabled requirement" in msg


def test_values_are_typed_enums():
    cfg = config_from_dict(
        {
            "control": {"mode": "fixed-rate", "rate_hz": 5},
            "scenario": {"cloud": "high", "period": "night"},
            "action": {"profile": "ardupilot-rover", "action": "warn-only"},
        }
    )
    assert cfg.control.mode is ControlMode.FIXED_RATE and cfg.control.rate_hz == 5.0
    assert cfg.scenario.cloud is CloudCover.HIGH and cfg.scenario.period is PeriodOfDay.NIGHT
    assert cfg.action.action is StopAction.WARN_ONLY and not cfg.action.acts


def test_unreadable_file_and_bad_yaml_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("policy: [unclosed\n")
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_config(bad)


def test_relative_paths_resolve_against_the_config_file(tmp_path):
    (tmp_path / "rw.yaml").write_text((CONFIGS / "runway_kmwh.yaml").read_text())
    (tmp_path / "key.bin").write_bytes(b"k" * 32)
    (tmp_path / "m.yaml").write_text("runway: rw.yaml\nmavlink: {signing_key: key.bin}\n")
    cfg = load_config(tmp_path / "m.yaml")
    assert cfg.runway.name == "KMWH 04"
    assert cfg.mavlink.signing_key == tmp_path / "key.bin"


def test_requirement_action_warn_keeps_that_requirement_from_intervening():
    from companion.slots import RequirementSlot
    from companion.testing_forecaster import TrendForecaster

    cfg = config_from_dict({"requirements": {"he": {"action": "warn"}}})
    assert cfg.cte.intervene and not cfg.he.intervene
    assert RequirementSlot(Requirement.CTE, cfg, TrendForecaster("cte")).policy.act
    assert not RequirementSlot(Requirement.HE, cfg, TrendForecaster("he")).policy.act


def test_each_requirement_has_its_own_decision_quantile_and_policy():
    from companion.slots import RequirementSlot
    from companion.testing_forecaster import TrendForecaster

    data = {
        "policy": {"quantile": 0.975, "cooldown_s": 20.0},
        "requirements": {"he": {"policy": {"quantile": 0.95, "debounce_cycles": 3}}},
    }
    cfg = config_from_dict(data)
    cte, he = cfg.policy_for(Requirement.CTE), cfg.policy_for(Requirement.HE)
    # cte's own default keys (a debounce that does not hold the action) win; the others come
    # from the top-level policy
    assert (cte.quantile, cte.debounce_cycles, cte.cooldown_s) == (0.975, 2, 20.0)
    assert not cte.debounce_holds_action
    # he's own keys win; the others come from the top-level policy
    assert (he.quantile, he.debounce_cycles, he.cooldown_s) == (0.95, 3, 20.0)
    slot = RequirementSlot(Requirement.HE, cfg, TrendForecaster("he"))
    assert slot.q == 0.95 and slot.policy.cfg.debounce_cycles == 3
    assert config_from_dict(to_dict(cfg)) == cfg  # round trip keeps both policies


def test_a_bad_requirement_policy_value_names_its_key():
    data = {"requirements": {"cte": {"policy": {"quantile": 0.3}}}}
    with pytest.raises(ConfigError, match=r"requirements\.cte\.policy\.quantile"):
        config_from_dict(data)
    data = {"requirements": {"he": {"policy": {"no_such_key": 1}}}}
    with pytest.raises(ConfigError, match=r"requirements\.he\.policy\.no_such_key: unknown key"):
        config_from_dict(data)
